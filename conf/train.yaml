# Primary config of `python train.py`: pick a stage, a dataset and a model size.
#   python train.py stage=classifier data=synthetic model=tiny
#   python train.py --cfg job stage=classifier        (print the composed config)
defaults:
  - _self_
  - hydra: default
  - paths: default
  - trainer: default
  - data: synthetic
  - model: tiny
  - stage: classifier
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
# Resuming checks that stage, data, model and seed match the checkpoint's; true skips that.
resume_allow_changes: false
# Evaluate the best checkpoint on the test split after training.
test: false
# Metric returned to sweepers (Optuna); null returns nothing.
optimized_metric: ${stage.monitor}
