# Primary config of `python sample.py`.
#   python sample.py num_samples=8 action=jump            real clips of data=... (reference motions)
# ckpt=null draws reference motions from the dataset; a generating checkpoint (the prior
# stage) samples new ones.
defaults:
  - _self_
  - hydra: default
  - paths: default
  - data: synthetic
  - optional local: default

task_name: sample
run_name: sample
seed: 0
ckpt: null
split: val
num_samples: 8
# Action name or id; null draws from every action.
action: null
# Where samples.npz and the renderings go.
out: ${paths.output_dir}
# gif | mp4 | none
render: gif
