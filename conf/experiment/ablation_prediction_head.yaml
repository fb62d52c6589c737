# @package _global_
# Ablation: how the prior predicts the K indices of a time step (model.prior.head):
# autoregressive (index k from the logits and the embeddings of indices 0..k-1, the
# supplement's), independent (K parallel heads) or flattened (the K indices laid out
# along time: K times longer sequences). One stage=prior job per head over the same
# frozen VQ (K >= 2 makes the heads differ), so vq_ckpt is required:
#   python train.py -m experiment=ablation_prediction_head data=babel model=paper vq_ckpt=<vq run>/checkpoints/last.ckpt
#   python train.py -m experiment=ablation_prediction_head model.prior.head=independent vq_ckpt=...
# Scored by val/loss; for FID add an evaluator (see experiment/ablation_conditioning.yaml).
defaults:
  - override /stage: prior
run_name: ablation_prediction_head
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      model.prior.head: autoregressive,independent,flattened
