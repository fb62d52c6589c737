# @package _global_
# Optuna search through hydra-optuna-sweeper (pip install -e ".[sweep]"):
#   python train.py -m hparams_search=optuna
# The sweeper maximises/minimises `optimized_metric`, the value train() returns.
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
      stage.module.lr: interval(1e-4, 1e-2)
      data.batch_size: choice(16, 32, 64)
