# @package _global_
# A short run for checking that everything is wired: python train.py debug=default
defaults:
  - override /logger: csv
trainer:
  max_epochs: 2
  limit_train_batches: 5
  limit_val_batches: 2
  num_sanity_val_steps: 1
  log_every_n_steps: 1
  detect_anomaly: true
