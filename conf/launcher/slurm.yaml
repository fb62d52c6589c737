# @package _global_
# SLURM through hydra-submitit-launcher (pip install -e ".[slurm]"); every job of a -m
# sweep becomes a SLURM job, and SLURM starts the ranks of multi-GPU jobs.
#   python train.py -m launcher=slurm hydra.launcher.partition=gpu trainer=ddp ...
defaults:
  - override /hydra/launcher: submitit_slurm
hydra:
  launcher:
    partition: null
    account: null
    qos: null
    timeout_min: 1440
    nodes: 1
    gpus_per_node: ${trainer.devices}
    tasks_per_node: ${trainer.devices}
    cpus_per_task: 8
    mem_gb: 64
    constraint: null
    submitit_folder: ${hydra.sweep.dir}/.submitit/%j
