# @package _global_
# The first thing to run (make quickstart): train the evaluator classifier on the
# synthetic data in a couple of minutes on a laptop CPU.
defaults:
  - override /stage: classifier
  - override /data: synthetic
  - override /model: tiny
  - override /trainer: cpu
  - override /logger: csv
run_name: quickstart
trainer:
  max_epochs: 10
test: true
