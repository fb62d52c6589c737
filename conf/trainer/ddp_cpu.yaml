# Two CPU processes with the gloo backend: exercises the DDP code paths without a GPU.
defaults:
  - default
accelerator: cpu
devices: 2
strategy: ddp_spawn
