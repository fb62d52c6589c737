# @package _global_
# Ablation: the temporal downsampling factor f = T / T_z of the encoder, f in {2, 4, 8}
# (x2 after the first block, then after each following block: f = 8 needs 3 blocks, as
# model=tiny and model=paper have; model=official has 2, so add model.vq.num_blocks=3
# model.vq.layers_per_block=[0,3,3] there). One stage=vq job per value, on any data:
#   python train.py -m experiment=ablation_downsampling data=grab model=paper
#   python train.py -m experiment=ablation_downsampling model.vq.downsample=1,2
# Scored by reconstruction (val/mpjpe_mm); a larger f gives the prior T / f steps to model.
# For generation, train a prior on each job's checkpoint (see
# experiment/ablation_codebooks.yaml) or add stage=pipeline.
defaults:
  - override /stage: vq
run_name: ablation_downsampling
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      model.vq.downsample: 2,4,8
