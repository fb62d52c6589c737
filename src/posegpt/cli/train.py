"""The body of ``python train.py``: build data, stage, callbacks, loggers and trainer; fit."""

from __future__ import annotations

import json
import logging
import warnings
from collections.abc import Callable
from pathlib import Path

import lightning as L
from hydra.utils import instantiate
from lightning.pytorch.callbacks import LearningRateMonitor
from lightning.pytorch.utilities import rank_zero_only
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from posegpt.errors import ConfigError, find_user_error, report_user_errors
from posegpt.sweeps.launch import check_launch
from posegpt.sweeps.runs import read_json_object
from posegpt.tracking.callbacks import ConfigInCheckpoint
from posegpt.tracking.dashboards import best_values, finishing_wandb, scalar_values
from posegpt.utils.checkpoint_io import checkpoint_config
from posegpt.utils.config import build_group, build_module, flat_config, flatten, to_primitive
from posegpt.utils.config_checks import check_train_config
from posegpt.utils.precision import training_precision

log = logging.getLogger(__name__)


# What must match between a run and the checkpoint it resumes (paths may differ).
RESUME_SECTIONS = ("stage", "data", "model", "seed")
RESUME_IGNORED = ("cache_dir",)


def check_resume(cfg: DictConfig) -> Path | None:
    """The checkpoint to resume from, after checking it exists and matches this config."""
    if not cfg.get("ckpt_path"):
        return None
    path = Path(cfg.ckpt_path)
    stored = checkpoint_config(path, key="ckpt_path")
    current = to_primitive(cfg)
    old, new = ({k: c.get(k) for k in RESUME_SECTIONS} for c in (stored, current))
    old, new = flatten(old, "."), flatten(new, ".")
    changed = sorted(
        key
        for key in old.keys() | new.keys()
        if old.get(key) != new.get(key) and not key.endswith(RESUME_IGNORED)
    )
    if changed and not cfg.get("resume_allow_changes"):
        shown = ", ".join(f"{k}: {old.get(k)!r} -> {new.get(k)!r}" for k in changed[:8])
        raise ConfigError(
            f"ckpt_path={path}: this run's config differs from the checkpoint's ({shown}"
            f"{', ...' if len(changed) > 8 else ''}); repeat the original overrides (its config.yaml is "
            "beside its checkpoints folder) or set resume_allow_changes=true"
        )
    return path


def _never_validated(cfg: DictConfig, trainer: L.Trainer) -> bool:
    """Whether a fit that ended normally (e.g. on trainer.max_steps within its first
    epoch) never logged the stage's monitored metric although it has validation batches:
    its final metrics, and a sweeper's value, then come from one validation at the end."""
    monitor = cfg.stage.get("monitor")
    return bool(
        monitor
        and monitor not in trainer.callback_metrics
        and not trainer.interrupted
        and trainer.limit_val_batches != 0
    )


def train(cfg: DictConfig) -> dict[str, float]:
    """Train ``cfg.stage`` on ``cfg.data``; returns the final metrics.

    Writes to ``cfg.paths.output_dir``: ``checkpoints/last.ckpt`` and the best
    checkpoint, ``metrics.csv`` (and wandb), ``config.yaml`` and ``summary.json`` (with
    the best values).
    """
    resume = check_resume(cfg)
    L.seed_everything(cfg.seed, workers=True)
    out = Path(cfg.paths.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    OmegaConf.save(cfg, out / "config.yaml", resolve=True)

    datamodule = instantiate(cfg.data)
    module = build_module(cfg.stage.module)
    loggers = build_group(cfg.get("logger"))
    callbacks = [*build_group(cfg.get("callbacks")), ConfigInCheckpoint(to_primitive(cfg))]
    if not loggers:  # logger=none: nothing to report learning rates to
        callbacks = [c for c in callbacks if not isinstance(c, LearningRateMonitor)]
    trainer: L.Trainer = instantiate(
        cfg.trainer,
        callbacks=callbacks,
        logger=loggers or False,
        precision=training_precision(cfg.trainer.precision, cfg.trainer.accelerator),
    )
    with finishing_wandb(trainer.loggers, trainer.is_global_zero):
        for logger in trainer.loggers:
            logger.log_hyperparams(flat_config(cfg))
        with warnings.catch_warnings():
            # the run dir always holds Hydra's files before the CSV logger starts
            warnings.filterwarnings(
                "ignore", message="Experiment logs directory .* exists and is not empty"
            )
            trainer.fit(module, datamodule=datamodule, ckpt_path=resume)
            metrics = scalar_values(trainer.callback_metrics)
            if _never_validated(cfg, trainer):
                log.info(
                    "the run stopped before its first validation: validating its final weights"
                )
                trainer.validate(module, datamodule=datamodule, verbose=False)
                metrics.update(scalar_values(trainer.callback_metrics))
        best = trainer.checkpoint_callback.best_model_path if trainer.checkpoint_callback else ""
        if cfg.get("test"):
            test_metrics = trainer.test(module, datamodule=datamodule, ckpt_path=best or None)
            metrics.update(scalar_values(test_metrics[0]) if test_metrics else {})

    if trainer.is_global_zero:
        summary = {
            "run_dir": str(out),
            "status": "completed",
            "best_checkpoint": best,
            "resumed_from": str(resume or ""),
            "best": best_values(trainer),
            "metrics": metrics,
        }
        (out / "summary.json").write_text(json.dumps(summary, indent=2))
        log.info("run dir: %s", out)
        log.info("best checkpoint: %s", best or "(none)")
        for key in sorted(metrics):
            log.info("  %s = %.4f", key, metrics[key])
    return metrics


def record_failure(cfg: DictConfig, err: BaseException) -> None:
    """Write ``summary.json`` with ``status: failed`` and the error into the run dir (over
    the one a run that trained wrote), so a sweep's summary lists the job as failed (rank
    zero only)."""
    if rank_zero_only.rank != 0:
        return
    try:
        out = Path(cfg.paths.output_dir)
    except (OmegaConfBaseException, ValueError):  # no run dir to write to
        return
    out.mkdir(parents=True, exist_ok=True)
    shown = find_user_error(err) or err  # the ConfigError, not Hydra's wrapper of it
    path = out / "summary.json"
    # a run that trained keeps its metrics and checkpoints in the summary
    summary = read_json_object(path)[0] or {}
    summary.update(run_dir=str(out), status="failed", error=f"{type(shown).__name__}: {shown}")
    path.write_text(json.dumps(summary, indent=2))


def sweep_value(cfg: DictConfig, metrics: dict[str, float]) -> float | None:
    """``cfg.optimized_metric`` as a sweeper (Optuna) gets it: its best value over the run
    (``best/<metric>`` of ``summary.json``: the best checkpoint's score) when a checkpoint
    callback monitors it, else its final value."""
    name = cfg.get("optimized_metric")
    if not name:
        return None
    summary = Path(cfg.paths.output_dir) / "summary.json"
    best = {}
    if summary.is_file():  # rank zero's (other ranks take the final value)
        best = json.loads(summary.read_text()).get("best") or {}
    if f"best/{name}" in best:
        return float(best[f"best/{name}"])
    if name not in metrics:
        raise ConfigError(
            f"optimized_metric {name!r} was not logged; logged: {', '.join(sorted(metrics))}"
        )
    return metrics[name]


@report_user_errors
def train_main(
    cfg: DictConfig, run: Callable[[DictConfig], dict[str, float]] = train
) -> float | None:
    """Entry for ``train.py``: ``run`` the config (:func:`train`, or for ``stage=pipeline``
    :func:`posegpt.cli.pipeline.run_pipeline`), then return ``cfg.optimized_metric`` for
    sweepers (:func:`sweep_value`).

    A sweep whose jobs would each re-run the sweep (:mod:`posegpt.sweeps.launch`), and a
    metric this run cannot log (:mod:`posegpt.utils.config_checks`), are refused first; a
    run that fails, an optimized metric never logged included, leaves a ``summary.json``
    saying so."""
    check_launch(cfg)
    try:
        check_train_config(cfg)
        return sweep_value(cfg, run(cfg))
    except Exception as err:
        record_failure(cfg, err)
        raise
