# wandb beside the CSV log, written to <run dir>/wandb/.
# mode: offline (default; upload later with `wandb sync <run dir>/wandb/offline-run-*`),
# online (needs a key: `wandb login`), disabled. $WANDB_MODE, when set, is the default
# (the tests set it to disabled); logger.wandb.mode=... on the command line wins over it.
# Under -m, runs are grouped by sweep folder (group: null) and named <name>-<job number>.
defaults:
  - csv
wandb:
  _target_: posegpt.tracking.dashboards.wandb_logger
  _convert_: all
  mode: ${oc.env:WANDB_MODE,offline}
  save_dir: ${paths.output_dir}
  project: posegpt
  entity: null
  name: ${run_name}
  group: null
  # the stage (train.py), else the task (eval.py, which has no stage)
  job_type: ${oc.select:stage.name,${task_name}}
  tags: []
  notes: null
  log_model: false
