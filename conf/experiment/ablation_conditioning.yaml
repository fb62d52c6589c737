# @package _global_
# Ablation: how the prior is told the action and the length (model.prior.conditioning):
# token (one extra token), sum (added at every step) or concat (concatenated at every
# step and projected; the supplement's best). One stage=prior job per strategy, all over
# the same frozen VQ, so vq_ckpt (a stage=vq checkpoint of the same data) is required;
# the jobs share its token cache:
#   python train.py -m experiment=ablation_conditioning data=babel model=paper vq_ckpt=<vq run>/checkpoints/last.ckpt
#   python train.py -m experiment=ablation_conditioning model.prior.conditioning=sum,concat vq_ckpt=...
# Scored by val/loss (token negative log-likelihood). To compare by FID, give the prior
# an evaluator and select by it:
#   +evaluator@stage.module.evaluator=classifier stage.module.evaluator.ckpt=<classifier ckpt>
#   stage.monitor=val/fid stage.mode=min
defaults:
  - override /stage: prior
run_name: ablation_conditioning
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      model.prior.conditioning: token,sum,concat
