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

SLURM_LAUNCHER = "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher"
# What stage=pipeline returns (posegpt.cli.pipeline.run_pipeline): the protocol's
# eval/<metric> and each stage's <stage>/<metric>.
PIPELINE_PREFIXES = ("eval/", "classifier/", "vq/", "prior/")
# The evaluator stage=pipeline loads from the checkpoint of the classifier it trains.
PIPELINE_EVALUATOR = "posegpt.models.evaluator.load_classifier_evaluator"
# What a prior logs only with an evaluator (stage.module.evaluator).
GENERATED_SCORES = ("val/fid", "val/accuracy_generated")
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


def check_train_config(cfg: DictConfig) -> None:
    """train.py's checks before any data is built: an eval.py experiment (its ``eval``
    settings) given to train.py, and an ``optimized_metric`` the run can never log."""
    if "eval" in cfg:
        choice = _choice(cfg, "experiment") or "<it>"
        raise ConfigError(
            f"experiment={choice} is an eval.py experiment (it sets eval.*, which train.py "
            f"does not read): run python eval.py -m experiment={choice} ckpt=<checkpoint>"
        )
    name = cfg.get("optimized_metric")
    if not name:
        return
    stage = cfg.stage.get("name")
    if stage == "pipeline":
        logged = str(name).startswith(PIPELINE_PREFIXES)
        forms = "eval/<metric> (eval/fid, ...) or <stage>/<metric> (vq/val/mpjpe_mm, ...)"
    else:
        prefixes = ("train/", "val/", "test/") if cfg.get("test") else ("train/", "val/")
        logged = str(name).startswith(prefixes)
        forms = "train/<metric>, val/<metric>, or with test=true test/<metric>"
    if not logged:
        raise ConfigError(f"optimized_metric={name}: stage={stage} never logs it; it gives {forms}")
    if stage == "prior" and name in GENERATED_SCORES and not cfg.stage.module.get("evaluator"):
        raise ConfigError(
            f"optimized_metric={name} needs an evaluator to score generated motions: "
            "stage.module.evaluator (e.g. +evaluator@stage.module.evaluator=classifier "
            "stage.module.evaluator.ckpt=<classifier ckpt>)"
        )


def check_pipeline_config(cfg: DictConfig) -> None:
    """stage=pipeline's checks before anything runs: it neither resumes nor spreads over
    devices, it reports the generation protocol, and an evaluator other than the
    classifier it trains needs its checkpoint."""
    if cfg.get("ckpt_path"):
        raise ConfigError(
            "ckpt_path: the pipeline does not resume; resume the stage that stopped alone "
            "(python train.py stage=<stage> <its overrides> ckpt_path=...) and feed it on by hand"
        )
    processes = trainer_devices(cfg.trainer) * trainer_nodes(cfg.trainer)
    if processes > 1:
        raise ConfigError(
            f"trainer.devices x trainer.num_nodes = {processes}: the pipeline runs in one "
            "process on one device (trainer=cpu or trainer=gpu); for multi-device training "
            "run the stages one by one (python train.py stage=<stage> trainer=ddp ...)"
        )
    if int(cfg.pipeline.samples_per_action) < 0:
        raise ConfigError(
            f"pipeline.samples_per_action must be 0 or more, got {cfg.pipeline.samples_per_action}"
        )
    if cfg.pipeline.evaluation.get("eval", {}).get("task", "generation") != "generation":
        raise ConfigError(
            "pipeline.evaluation.eval.task: the pipeline reports the generation protocol; "
            "score forecasting on the prior's checkpoint afterwards (python eval.py "
            "ckpt=<pipeline dir>/prior/checkpoints/... eval.task=forecast)"
        )
    evaluator = cfg.pipeline.evaluator
    if not evaluator.get("ckpt") and evaluator.get("_target_") != PIPELINE_EVALUATOR:
        raise ConfigError(
            f"pipeline.evaluator.ckpt: {evaluator.get('_target_')} needs its checkpoint (only "
            "the classifier evaluator defaults to the classifier stage's)"
        )


def _choice(cfg: DictConfig, group: str) -> str | None:
    """The option of config group ``group`` this run composed (None when unknown)."""
    if "hydra" in cfg:  # a sweep's config, before Hydra's own is set
        return OmegaConf.select(cfg, f"hydra.runtime.choices.{group}")
    if not HydraConfig.initialized():
        return None
    return HydraConfig.get().runtime.choices.get(group)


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
    any job: :func:`check_train_config`, the launcher's (:func:`check_slurm_devices`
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
