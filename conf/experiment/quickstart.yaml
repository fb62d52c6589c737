# @package _global_
# make quickstart: the whole pipeline (classifier, VQ, prior, evaluation, samples) on the
# synthetic data with model=tiny, into one folder with report.md, in minutes on a CPU
# (timings: benchmarks/RESULTS.md). A smoke run of every piece, sized for time: not the
# paper's recipe, and its numbers are not the paper's.
defaults:
  - override /stage: pipeline
  - override /data: synthetic
  - override /model: tiny
  - override /trainer: cpu
  - override /logger: csv
run_name: quickstart
pipeline:
  classifier:
    trainer:
      max_epochs: 6
  vq:
    trainer:
      max_epochs: 25
    callbacks:
      reconstruction_videos:
        every_n_epochs: 0
  prior:
    trainer:
      max_epochs: 25
    data:
      token_copies: 4
    stage:
      module:
        score_every_n_epochs: 10
    callbacks:
      sample_videos:
        every_n_epochs: 0
  evaluation:
    eval:
      num_samples: 300
      repetitions: 5
  samples_per_action: 1
