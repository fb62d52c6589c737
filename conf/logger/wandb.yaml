# wandb (offline unless logger.wandb.offline=false) beside the CSV log.
# WANDB_MODE=disabled turns wandb off entirely (the tests do this).
defaults:
  - csv
wandb:
  _target_: lightning.pytorch.loggers.WandbLogger
  save_dir: ${paths.output_dir}
  project: posegpt
  name: ${run_name}
  group: null
  tags: []
  offline: true
  log_model: false
