model_checkpoint:
  _target_: posegpt.tracking.callbacks.RunCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: best-epoch{epoch:03d}-step{step:06d}
  auto_insert_metric_name: false
  monitor: ${stage.monitor}
  mode: ${stage.mode}
  save_top_k: 1
# last.ckpt after every epoch (Lightning's save_last only refreshes it when the best
# checkpoint changes), for resuming with ckpt_path=.../last.ckpt.
last_checkpoint:
  _target_: posegpt.tracking.callbacks.RunCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: last
  monitor: null
  save_top_k: 1
  enable_version_counter: false
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: step
progress_bar:
  _target_: lightning.pytorch.callbacks.RichProgressBar
  leave: false
epoch_seed:
  _target_: posegpt.tracking.callbacks.EpochSeed
  seed: ${seed}
stopwatch:
  _target_: posegpt.tracking.callbacks.Stopwatch
# per-codebook usage (every logger) and code-count histograms (wandb) at each validation;
# best/<monitored metric>, best/epoch, best/step as every logger's last row (wandb: summary)
dashboard:
  _target_: posegpt.tracking.dashboards.Dashboard
