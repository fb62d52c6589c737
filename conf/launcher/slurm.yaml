# @package _global_
# SLURM through hydra-submitit-launcher (pip install -e ".[slurm]"): every job of a sweep
# becomes a SLURM job (one array), and SLURM starts its ranks: tasks_per_node tasks on
# each of nodes nodes, which Lightning's SLURMEnvironment reads (SLURM_PROCID, ...), so
# the trainer starts no processes itself. Submitting and waiting happen on the login node.
#   python train.py -m launcher=slurm trainer=ddp hydra.launcher.partition=gpu \
#     hydra.launcher.account=<account> hydra.launcher.timeout_min=2880 stage=vq data=babel
#   python train.py launcher=slurm ...     (no -m needed: one config is a one-job sweep)
# The keys a cluster user sets (sbatch flag -> key), all under hydra.launcher:
#   --partition: partition          --account: account          --qos: qos
#   --time: timeout_min (minutes)   --gpus-per-node: gpus_per_node (= trainer.devices; none
#                                     with trainer.accelerator=cpu)
#   --nodes: nodes (= trainer.num_nodes)   --ntasks-per-node: tasks_per_node (= trainer.devices)
#   --cpus-per-task: cpus_per_task  --mem: mem_gb (per node)    --constraint: constraint
#   --exclude: exclude              anything else: additional_parameters={mail-type: END}
#   commands before srun (module load ..., source venv): setup=[...]
# Sizes follow the trainer of the command line: set trainer.devices / trainer.num_nodes,
# not tasks_per_node, and do not sweep them (a job whose SLURM tasks differ from its
# trainer is refused); both must be integers (devices=auto is refused before submitting).
# Not checked on a cluster here: a preempted or timed-out job does not resume from its
# checkpoint by itself (submitit may requeue it with the same arguments, which starts it
# over); resume it by hand: python train.py <its overrides> ckpt_path=<run dir>/checkpoints/last.ckpt.
# Every rank of a job runs Hydra's job set-up, so each writes the job's .hydra/ files and
# log (same content; the run's own files are written by rank 0).
defaults:
  - override /hydra/launcher: submitit_slurm
hydra:
  mode: MULTIRUN
  launcher:
    partition: null
    account: null
    qos: null
    timeout_min: 1440
    nodes: ${trainer.num_nodes}
    gpus_per_node: ${slurm_gpus:${trainer.accelerator},${trainer.devices}}
    tasks_per_node: ${trainer.devices}
    cpus_per_task: 8
    mem_gb: 64
    constraint: null
    exclude: null
    additional_parameters: {}
    setup: null
    submitit_folder: ${hydra.sweep.dir}/.submitit/%j
