# Several GPUs on one node. Under a local sweep (-m) every rank would re-run the whole
# sweep: sweep with one device per trial, ddp_spawn, or launcher=slurm.
defaults:
  - default
accelerator: gpu
devices: 2
strategy: ddp
sync_batchnorm: true
