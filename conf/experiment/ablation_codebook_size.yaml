# @package _global_
# Ablation: the number of codes per codebook V (model.vq.quantizer.codebook_size), over
# 64 (model=tiny's), 128, 256 (model=official's) and 512 (model=paper's), at the model's K.
# One stage=vq job per value, on any data and model size:
#   python train.py -m experiment=ablation_codebook_size data=humanact12 model=paper
#   python train.py -m experiment=ablation_codebook_size model.vq.quantizer.codebook_size=1024,2048
# Scored by reconstruction (val/mpjpe_mm) and codebook usage (val/codebook_usage,
# val/perplexity). For generation, train a prior on each job's checkpoint (see
# experiment/ablation_codebooks.yaml) or add stage=pipeline.
defaults:
  - override /stage: vq
run_name: ablation_codebook_size
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      model.vq.quantizer.codebook_size: 64,128,256,512
