# Primary config of `python eval.py`: score a checkpoint.
#   python eval.py ckpt=<run dir>/checkpoints/last.ckpt [split=test] [data=...]
# By default the data the checkpoint was trained on is used; data=<name> picks another.
defaults:
  - _self_
  - hydra: default
  - paths: default
  - data: null
  - optional local: default

task_name: eval
run_name: ${split}
seed: 0
ckpt: ???
split: test
# Classifier GRU start state: null keeps the checkpoint's, or randn | zeros.
hidden_init: null
