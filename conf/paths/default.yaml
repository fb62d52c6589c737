# Where things go. POSEGPT_LOG_DIR / POSEGPT_CACHE_DIR / POSEGPT_DATA_DIR override the defaults.
root_dir: ${cwd:}
log_dir: ${oc.env:POSEGPT_LOG_DIR,${paths.root_dir}/logs}
cache_dir: ${oc.env:POSEGPT_CACHE_DIR,${paths.root_dir}/.cache}
data_dir: ${oc.env:POSEGPT_DATA_DIR,${paths.root_dir}/data}
# This run's folder (Hydra's run dir): checkpoints/, metrics.csv, wandb/ ...
output_dir: ${hydra:runtime.output_dir}
