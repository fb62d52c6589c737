# @package _global_
# One batch of training and validation, no checkpoints written by Lightning.
defaults:
  - override /logger: none
trainer:
  fast_dev_run: true
