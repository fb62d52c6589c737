# @package _global_
# Optuna search through hydra-optuna-sweeper (pip install -e ".[sweep]"), optimizing the
# validation metric the stage monitors (stage.monitor: val/accuracy, val/mpjpe_mm,
# val/loss; the direction follows stage.mode), the value train.py returns (see below):
#   python train.py -m hparams_search=optuna stage=vq data=babel model=paper
# The search space is hydra.sweeper.params below; a key on the command line replaces its
# entry (a range, or one value, which takes the key out of the search):
#   python train.py -m hparams_search=optuna stage=vq hydra.sweeper.n_trials=50 \
#     'stage.module.optim.lr=tag(log, interval(1e-5, 1e-3))' data.batch_size=32 'model.vq.downsample=choice(2, 4)'
# Each search is its own study: an SQLite file in the sweep's folder,
# <multirun dir>/optuna.db, study name <run_name>, read with
# optuna.load_study(study_name=<run_name>, storage="sqlite:///<multirun dir>/optuna.db").
# Continuing a study is explicit: name its storage and study on the command line
# (hydra.sweeper.storage=sqlite:///<old multirun dir>/optuna.db hydra.sweeper.study_name=<its
# name>; the new trials are the jobs of the new multirun folder). Every trial is a job of the
# multirun folder, so python -m posegpt.cli.summarize <it> tabulates them.
# The value a trial returns is the best value of optimized_metric (train.yaml's key:
# stage.monitor by default) over the run, the best checkpoint's (summary.json best/<metric>),
# or its last value when no checkpoint callback monitors it. stage=pipeline monitors none:
# set optimized_metric (e.g. eval/fid) and hydra.sweeper.direction (minimize) yourself.
# A failed trial (a user error, a crash, a NaN value) is marked failed in the study and the
# search goes on (max_failure_rate: 1.0).
defaults:
  - override /hydra/sweeper: optuna
hydra:
  mode: MULTIRUN
  sweeper:
    _target_: hydra_plugins.hydra_optuna_sweeper.optuna_sweeper.OptunaSweeper
    storage: sqlite:///${ensure_dir:${hydra.sweep.dir}}/optuna.db
    study_name: ${run_name}
    n_jobs: 1
    # maximize or minimize, following the stage's monitored metric (stage.mode: max | min)
    direction: ${stage.mode}imize
    n_trials: 20
    max_failure_rate: 1.0
    sampler:
      _target_: optuna.samplers.TPESampler
      seed: ${seed}
      n_startup_trials: 5
    params:
      stage.module.optim.lr: tag(log, interval(1e-4, 1e-2))
      data.batch_size: choice(16, 32, 64)
