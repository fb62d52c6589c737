"""Checks that a run's trainer fits the way Hydra launched it.

Under ``-m`` the basic launcher runs every job in the sweep's own process. A trainer that
starts its ranks by re-running the command (Lightning's DDP with the subprocess launcher,
``trainer=ddp``) would start ``python train.py -m ...`` once per rank, and every rank
would run the whole sweep. Such sweeps go through ``launcher=slurm``, where SLURM starts
the ranks of each job (Lightning's SLURMEnvironment reads them), or run one job at a
time without ``-m``.

:class:`SweepChecks` (a Hydra callback, ``conf/hydra/default.yaml``) checks a sweep's
config before its sweeper and launcher start, so a sweep that cannot work is refused
once, before any job runs, SLURM job is submitted or Optuna study is opened.
"""

from __future__ import annotations

import os
from typing import Any

from hydra.core.hydra_config import HydraConfig
from hydra.experimental.callback import Callback
from hydra.types import RunMode
from omegaconf import DictConfig, ListConfig, OmegaConf

from posegpt.errors import ConfigError, PosegptError, exit_on
from posegpt.sweeps.runs import OPTUNA_SWEEPER
from posegpt.utils.config_checks import check_train_config
from posegpt.utils.device import trainer_devices, trainer_nodes

SLURM_LAUNCHER = "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher"
# Strategies whose ranks are started from inside the job's process (no command re-run).
IN_PROCESS_STARTS = ("spawn", "fork", "notebook")


def _strategy_name(trainer: DictConfig) -> str:
    """A registered strategy's name (``ddp_spawn``), or a strategy object's class with its
    start method (``DDPStrategy(start_method=spawn)``, ``FSDPStrategy``)."""
    strategy = trainer.get("strategy", "auto")
    if isinstance(strategy, DictConfig):
        name = str(strategy.get("_target_", "strategy")).rsplit(".", 1)[-1]
        start = strategy.get("start_method")
        return f"{name}(start_method={start})" if start else name
    return str(strategy)


def relaunches_command(trainer: DictConfig) -> bool:
    """Whether Lightning would start this trainer's ranks by re-running the command (a
    strategy object without an in-process ``start_method`` does: Lightning's default)."""
    processes = trainer_devices(trainer) * trainer_nodes(trainer)
    strategy = trainer.get("strategy", "auto")
    if isinstance(strategy, DictConfig):
        start = str(strategy.get("start_method") or "popen")
    else:
        start = str(strategy)
    return processes > 1 and not any(start.endswith(s) for s in IN_PROCESS_STARTS)


def slurm_gpus(accelerator: str, devices: Any) -> int | None:
    """``${slurm_gpus:${trainer.accelerator},${trainer.devices}}``: the GPUs per node
    launcher=slurm requests: none for a CPU trainer (no ``--gpus-per-node`` flag), else
    ``trainer.devices`` (which :func:`check_slurm_devices` requires to be an integer)."""
    return None if str(accelerator) == "cpu" else devices


def register_slurm_resolver() -> None:
    """``${slurm_gpus:${trainer.accelerator},${trainer.devices}}``: the GPUs per node
    ``launcher=slurm`` requests (:func:`slurm_gpus`)."""
    if not OmegaConf.has_resolver("slurm_gpus"):
        OmegaConf.register_new_resolver("slurm_gpus", slurm_gpus)


def check_slurm_devices(trainer: DictConfig) -> None:
    """Under launcher=slurm, tasks (and GPUs) per node and nodes are sbatch numbers given
    before the job runs: ``trainer.devices`` and ``trainer.num_nodes`` must be integers."""
    for key in ("devices", "num_nodes"):
        value = trainer.get(key, 1)
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ConfigError(
                f"trainer.{key}={value!r} under launcher=slurm: SLURM is asked for tasks "
                f"(and GPUs) per node and nodes before the job starts, so trainer.{key} must "
                "be a positive integer (auto, -1 and device lists cannot be sized up front)"
            )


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
    _refuse_local_relaunch(cfg, launcher)


def _refuse_local_relaunch(cfg: DictConfig, launcher: str) -> None:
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


def check_optuna(cfg: DictConfig) -> None:
    """hparams_search=optuna needs a metric the run returns and a direction to optimize it
    (stage=pipeline monitors none: both are the user's to set)."""
    direction = OmegaConf.select(cfg, "hydra.sweeper.direction")
    directions = list(direction) if isinstance(direction, ListConfig) else [direction]
    if cfg.get("optimized_metric") and all(d in ("minimize", "maximize") for d in directions):
        return
    stage = cfg.stage
    raise ConfigError(
        f"hparams_search=optuna with stage={stage.get('name')}: the search needs a metric and "
        f"its direction, and this stage monitors {stage.get('monitor') or 'none'} "
        f"(stage.mode={stage.get('mode') or 'null'}); set optimized_metric=<a metric the run returns, "
        "e.g. eval/fid for stage=pipeline> and hydra.sweeper.direction=minimize|maximize"
    )


def check_sweep(cfg: DictConfig) -> None:
    """A train.py sweep's checks on its composed config (``cfg.hydra`` included), before
    any job: :func:`~posegpt.utils.config_checks.check_train_config`, the launcher's (:func:`check_slurm_devices`
    under launcher=slurm; no rank re-running the sweep under a local launcher) and,
    under Optuna, :func:`check_optuna`. Each job checks its own config again."""
    if cfg.get("task_name") != "train":
        return
    hydra_cfg = cfg.hydra
    check_train_config(cfg)
    launcher = str(hydra_cfg.launcher.get("_target_", ""))
    if launcher == SLURM_LAUNCHER:
        check_slurm_devices(cfg.trainer)
    else:
        _refuse_local_relaunch(cfg, launcher)
    if str(hydra_cfg.sweeper.get("_target_", "")) == OPTUNA_SWEEPER:
        check_optuna(cfg)


class SweepChecks(Callback):
    """Hydra callback: :func:`check_sweep` when a ``-m`` sweep starts; a sweep that fails
    it prints ``error: ...`` and exits 2 before its sweeper or launcher starts."""

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        try:
            check_sweep(config)
        except PosegptError as err:
            exit_on(err)
