# @package _global_
# Ablation: the number of codebooks K of the product quantizer, K in {1, 2, 4} (the
# latent is cut into K sub-vectors, each quantized with its own codebook of
# model.vq.quantizer.codebook_size codes). One stage=vq job per value, on any data and
# model size; every job gets its own run dir and checkpoints:
#   python train.py -m experiment=ablation_codebooks data=babel model=paper
#   python train.py -m experiment=ablation_codebooks model.vq.quantizer.num_codebooks=1,8
#   python -m posegpt.cli.summarize logs/train/ablation_codebooks/multirun-<date>_<time>-<id>
# A VQ is scored by its reconstruction (val/mpjpe_mm). Its effect on generation needs a
# prior per VQ: train one on each job's checkpoint (the checkpoint column of summary.csv), e.g.
#   python train.py -m stage=prior data=babel model=paper vq_ckpt=<multirun>/0/checkpoints/last.ckpt,<multirun>/1/checkpoints/last.ckpt
# or run the whole pipeline (classifier, VQ, prior, evaluation) per value, which reports FID:
#   python train.py -m experiment=ablation_codebooks stage=pipeline
defaults:
  - override /stage: vq
run_name: ablation_codebooks
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      model.vq.quantizer.num_codebooks: 1,2,4
