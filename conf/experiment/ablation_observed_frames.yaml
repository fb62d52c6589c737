# @package _global_
# Ablation (eval.py): forecasting after K observed frames, K in {5, 10, 20, 30}: best-of-N
# ADE / FDE and APD of a prior's continuations of the held-out clips of split. One eval.py
# job per K on a stage=prior checkpoint whose VQ encoder is causal (model.vq.causal=true,
# so the indices of the observed frames do not depend on later ones); data defaults to
# the checkpoint's (data=<name> scores another):
#   python eval.py -m experiment=ablation_observed_frames ckpt=<prior run>/checkpoints/last.ckpt
#   python eval.py -m experiment=ablation_observed_frames eval.observed_frames=10,40 ckpt=...
#   python -m posegpt.cli.summarize logs/eval/forecast_observed_frames/multirun-<date>_<time>-<id>
# This is an eval.py experiment (eval.py has no evaluator by default: forecasting needs
# none); train.py refuses it, naming the eval.py command.
run_name: forecast_observed_frames
eval:
  task: forecast
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      eval.observed_frames: 5,10,20,30
