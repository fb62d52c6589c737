"""Checks that a run's trainer fits the way Hydra launched it.

Under ``-m`` the basic launcher runs every job in the sweep's own process. A trainer that
starts its ranks by re-running the command (Lightning's DDP with the subprocess launcher,
``trainer=ddp``) would start ``python train.py -m ...`` once per rank, and every rank
would run the whole sweep. Such sweeps go through ``launcher=slurm``, where SLURM starts
the ranks of each job (Lightning's SLURMEnvironment reads them), or run one job at a
time without ``-m``.
"""

from __future__ import annotations

import os
from typing import Any

from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, ListConfig

from posegpt.errors import ConfigError

SLURM_LAUNCHER = "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher"
# Strategies whose ranks are started from inside the job's process (no command re-run).
IN_PROCESS_STARTS = ("spawn", "fork", "notebook")


def _visible_devices(accelerator: str) -> int:
    """What ``devices=auto`` (or -1) means for ``accelerator`` on this machine."""
    import torch

    if accelerator in ("gpu", "cuda", "auto") and torch.cuda.is_available():
        return torch.cuda.device_count()
    return 1


def trainer_devices(trainer: DictConfig) -> int:
    """The number of devices (ranks per node) a trainer config asks for."""
    devices: Any = trainer.get("devices", "auto")
    accelerator = str(trainer.get("accelerator", "auto"))
    if isinstance(devices, ListConfig | list | tuple):
        return len(devices)
    if isinstance(devices, str):
        text = devices.strip()
        if text in ("auto", "-1"):
            return _visible_devices(accelerator)
        if "," in text:  # a list of device ids, "0,1" or "0,"
            return len([d for d in text.split(",") if d.strip()])
        devices = int(text)
    devices = int(devices)
    return _visible_devices(accelerator) if devices == -1 else devices


def trainer_nodes(trainer: DictConfig) -> int:
    """The number of nodes a trainer config asks for."""
    return int(trainer.get("num_nodes", 1) or 1)


def _strategy_name(trainer: DictConfig) -> str:
    strategy = trainer.get("strategy", "auto")
    if isinstance(strategy, DictConfig):  # a strategy object: DDPStrategy(start_method=...)
        return f"ddp_{strategy.get('start_method', 'popen')}"
    return str(strategy)


def relaunches_command(trainer: DictConfig) -> bool:
    """Whether Lightning would start this trainer's ranks by re-running the command."""
    processes = trainer_devices(trainer) * trainer_nodes(trainer)
    strategy = _strategy_name(trainer)
    return processes > 1 and not any(strategy.endswith(s) for s in IN_PROCESS_STARTS)


def check_slurm_tasks(trainer: DictConfig, environ: dict[str, str] | None = None) -> None:
    """In a SLURM job: its tasks per node and nodes must be the trainer's devices and nodes
    (the launcher's sizes come from the sweep's config, not from each job's)."""
    environ = os.environ if environ is None else environ
    devices, nodes = trainer_devices(trainer), trainer_nodes(trainer)
    for variable, what, key, launcher_key, expected in (
        ("SLURM_NTASKS_PER_NODE", "tasks per node", "devices", "tasks_per_node", devices),
        ("SLURM_NNODES", "nodes", "num_nodes", "nodes", nodes),
    ):
        found = environ.get(variable, "")
        if found.isdigit() and int(found) != expected:
            raise ConfigError(
                f"trainer.{key}={expected}, but this SLURM job has {found} {what} "
                f"(hydra.launcher.{launcher_key} follows the trainer.{key} of the command "
                f"line: do not sweep trainer.{key} under launcher=slurm)"
            )


def check_launch(cfg: DictConfig, hydra_cfg: DictConfig | None = None) -> None:
    """Refuse a sweep whose jobs would each re-run the sweep (see the module docstring).

    ``hydra_cfg``: the run's Hydra config (default: Hydra's current one; nothing is
    checked outside a Hydra app)."""
    if hydra_cfg is None:
        if not HydraConfig.initialized():
            return
        hydra_cfg = HydraConfig.get()
    if hydra_cfg.get("mode") != RunMode.MULTIRUN:
        return
    launcher = str(hydra_cfg.launcher.get("_target_", ""))
    if launcher == SLURM_LAUNCHER:
        check_slurm_tasks(cfg.trainer)
        return
    if relaunches_command(cfg.trainer):
        trainer = cfg.trainer
        raise ConfigError(
            f"trainer.devices={trainer.get('devices')} with trainer.strategy="
            f"{_strategy_name(trainer)} under a -m sweep with the "
            f"{launcher.rsplit('.', 1)[-1] or 'basic'} launcher: Lightning would start each "
            "rank by re-running the command, and every rank would re-run the whole sweep. "
            "Use launcher=slurm (SLURM starts the ranks of each job: python train.py -m "
            "launcher=slurm trainer=ddp hydra.launcher.partition=<partition> ...), or run "
            "each config on its own without -m (python train.py trainer=ddp <its "
            "overrides>), or sweep with one device per job (trainer.devices=1) or "
            "trainer.strategy=ddp_spawn"
        )
