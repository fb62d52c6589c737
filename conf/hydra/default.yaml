# Run and sweep directories: time stamp plus a per-process random id, so two runs
# started in the same second never share a folder.
run:
  dir: ${paths.log_dir}/${task_name}/${run_name}/${now:%Y-%m-%d_%H-%M-%S}-${run_id:}
sweep:
  dir: ${paths.log_dir}/${task_name}/${run_name}/multirun-${now:%Y-%m-%d_%H-%M-%S}-${run_id:}
  subdir: ${hydra.job.num}
job:
  chdir: false
job_logging:
  handlers:
    file:
      filename: ${hydra.runtime.output_dir}/${hydra.job.name}.log
# Checks of a -m sweep before any job starts (posegpt.sweeps.launch.check_sweep).
callbacks:
  sweep_checks:
    _target_: posegpt.sweeps.launch.SweepChecks
