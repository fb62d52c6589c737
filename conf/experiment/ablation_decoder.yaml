# @package _global_
# Ablation: the VQ decoder (PoseGPT's transformer with a linear read-out per frame, or
# T2M-GPT's / MoMask's convolutional one), the trajectory it decodes (positions, per-frame
# displacements summed, or the same with the heading out of the codes) and the foot-contact
# loss (off, or on at stage.module.loss.contact_weight), the motion-quality work's comparison. One stage=vq
# job per combination, each scored on the test split (test=true): reconstruction error and the
# motion quality of the reconstructions against the clips (foot skating ratio, sliding,
# floating, penetration, acceleration, jerk: reconstruction/metrics.md of each job):
#   python train.py -m experiment=ablation_decoder                       # synthetic data
#   python train.py -m experiment=ablation_decoder data=bandai_namco model.vq.quantizer.codebook_size=256
#   python -m posegpt.cli.summarize logs/train/ablation_decoder/multirun-<date>_<time>-<id> --metric test/mpjpe_mm
# benchmarks/RESULTS.md ("VQ decoder and contact loss") has the figures that chose the
# defaults.
defaults:
  - override /stage: vq
run_name: ablation_decoder
test: true
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      model.vq.decoder: transformer,conv
      model.vq.trajectory: position,velocity,heading
      stage.module.loss.contact_weight: 0.0,150.0
