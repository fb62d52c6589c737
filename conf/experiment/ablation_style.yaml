# @package _global_
# Ablation: the prior with the style as a second condition, or without it
# (model.prior.style_cond), on Bandai-Namco's styles (data.style_from=style; any data with
# a style tag too, e.g. data=synthetic data.style_from=tempo). One stage=prior job per
# setting over the same
# frozen VQ (vq_ckpt required; the jobs share its token cache):
#   python train.py -m experiment=ablation_style vq_ckpt=<vq run>/checkpoints/last.ckpt
# then each job's style accuracy (near chance without the condition):
#   python eval.py ckpt=<job>/checkpoints/last.ckpt evaluator=classifier evaluator.ckpt=<...> style_evaluator.ckpt=<style classifier>
defaults:
  - override /stage: prior
  - override /data: bandai_namco
run_name: ablation_style
data:
  style_from: style
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      model.prior.style_cond: true,false
