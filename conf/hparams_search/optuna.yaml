# @package _global_
# Optuna search through hydra-optuna-sweeper (pip install -e ".[sweep]"), optimizing the
# validation metric the stage monitors (stage.monitor: val/accuracy, val/mpjpe_mm,
# val/loss; the direction follows stage.mode), the value train.py returns:
#   python train.py -m hparams_search=optuna stage=vq data=babel model=paper
# The search space is hydra.sweeper.params below; a key on the command line replaces its
# entry (a range, or one value, which takes the key out of the search):
#   python train.py -m hparams_search=optuna stage=vq hydra.sweeper.n_trials=50 \
#     'stage.module.lr=tag(log, interval(1e-5, 1e-3))' data.batch_size=32 'model.vq.downsample=choice(2, 4)'
# Trials go to an SQLite study, ${paths.log_dir}/optuna/<run_name>.db; the same command
# again continues that study (load_if_exists), and
# optuna.load_study(study_name=<run_name>, storage="sqlite:///<that file>") reads it. Every trial is a
# job of the multirun folder, so python -m posegpt.summarize <it> tabulates them.
defaults:
  - override /hydra/sweeper: optuna
optimized_metric: ${stage.monitor}
hydra:
  mode: MULTIRUN
  sweeper:
    _target_: hydra_plugins.hydra_optuna_sweeper.optuna_sweeper.OptunaSweeper
    storage: sqlite:///${ensure_dir:${paths.log_dir}/optuna}/${run_name}.db
    study_name: ${run_name}
    n_jobs: 1
    # maximize or minimize, following the stage's monitored metric (stage.mode: max | min)
    direction: ${stage.mode}imize
    n_trials: 20
    sampler:
      _target_: optuna.samplers.TPESampler
      seed: ${seed}
      n_startup_trials: 5
    params:
      stage.module.lr: tag(log, interval(1e-4, 1e-2))
      data.batch_size: choice(16, 32, 64)
