# @package _global_
# Runs (and -m sweeps) in this process, one after the other.
defaults:
  - override /hydra/launcher: basic
