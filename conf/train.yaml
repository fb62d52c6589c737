# Primary config of `python train.py`: pick a stage, a dataset and a model size.
#   python train.py stage=classifier data=synthetic model=tiny
#   python train.py --cfg job stage=classifier        (print the composed config)
defaults:
  - _self_
  - hydra: default
  - paths: default
  - trainer: default
  - stage: classifier
  - data: synthetic
  - model: tiny
  - logger: wandb
  - callbacks: default
  - launcher: local
  - experiment: null
  - hparams_search: null
  - debug: null
  - optional local: default

task_name: train
run_name: ${stage.name}
seed: 42
# Resume a run exactly from a Lightning checkpoint (e.g. <run dir>/checkpoints/last.ckpt).
ckpt_path: null
# Evaluate the best checkpoint on the test split after training.
test: false
# Metric returned to sweepers (Optuna); null returns nothing.
optimized_metric: ${stage.monitor}
