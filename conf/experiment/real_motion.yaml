# @package _global_
# The real-motion run: every stage on the full Bandai-Namco Dataset-2 (real motion capture,
# 2,901 clips after preparation, retargeted to SMPL), into one folder with report.md, sized
# for about an hour on 2 CPU cores (benchmarks/real_motion.py runs it and writes its figures
# and wall time; hosts differ, benchmarks/RESULTS.md):
#   python train.py experiment=real_motion
# The same as `python train.py stage=pipeline data=bandai_namco model=tiny` with the epochs
# and codebook below: model=tiny (its conv decoder and velocity trajectory, the VQ stage's
# velocity and foot-contact losses: motion with the real clips' jitter and far less foot
# skating, benchmarks/RESULTS.md), with 256 codes per codebook instead of 64: real motion
# needs more codes than the synthetic set (usage stays high), at no cost in time. The VQ
# trains 120 epochs (the model size's 52; 60 before 2026-12-25): its reconstructions and
# the generated feet keep improving over a longer cosine schedule, and it is most of the
# run's time (benchmarks/RESULTS.md, "the VQ's epochs").
defaults:
  - override /stage: pipeline
  - override /data: bandai_namco
  - override /model: tiny
  - override /trainer: cpu
  - override /logger: csv
run_name: real_motion
model:
  vq:
    quantizer:
      codebook_size: 256
pipeline:
  # the evaluator: 20 epochs (10 before 2026-12-25: a steadier reading of real clips;
  # benchmarks/RESULTS.md, "the VQ's epochs")
  classifier:
    trainer:
      max_epochs: 20
  vq:
    trainer:
      max_epochs: 120
    callbacks:
      reconstruction_videos:
        every_n_epochs: 0
  prior:
    trainer:
      max_epochs: 60
    stage:
      module:
        score_every_n_epochs: 20
    callbacks:
      sample_videos:
        every_n_epochs: 0
  # classifier-free guidance 1.25 (the prior drops its condition with model.prior.cond_dropout):
  # chosen on the validation split, the largest of 1 / 1.25 / 1.5 / 2 / 3 that kept FID at or
  # under 0.1 (benchmarks/RESULTS.md, "the VQ's epochs"); sampling.guidance=1 for unguided
  evaluation:
    sampling:
      guidance: 1.25
    eval:
      num_samples: 500
      repetitions: 5
  samples:
    sampling:
      guidance: 1.25
  samples_per_action: 2
