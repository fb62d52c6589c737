_target_: lightning.pytorch.Trainer
accelerator: auto
devices: 1
# Nodes of a multi-node run (launcher=slurm requests as many: hydra.launcher.nodes).
num_nodes: 1
max_epochs: 100
max_steps: -1
# Wall-clock budget, e.g. 00:00:05:00 (DD:HH:MM:SS); null for none.
max_time: null
precision: 32-true
gradient_clip_val: null
log_every_n_steps: 10
check_val_every_n_epoch: 1
val_check_interval: null
limit_train_batches: null
limit_val_batches: null
limit_test_batches: null
num_sanity_val_steps: 2
deterministic: false
default_root_dir: ${paths.output_dir}
# Our SeededSampler shards itself under DDP (and keeps crops reproducible); Lightning
# must not wrap it in a DistributedSampler.
use_distributed_sampler: false
