"""The body of ``python train.py``: build data, stage, callbacks, loggers and trainer; fit."""

from __future__ import annotations

import json
import logging
import warnings
from pathlib import Path

import lightning as L
import torch
from hydra.utils import instantiate
from lightning.pytorch.callbacks import LearningRateMonitor
from omegaconf import DictConfig, OmegaConf

from posegpt.errors import ConfigError, report_user_errors
from posegpt.utils.callbacks import ConfigInCheckpoint
from posegpt.utils.checkpoints import checkpoint_config
from posegpt.utils.config import build_group, build_module, flat_config, flatten, to_primitive
from posegpt.utils.dashboards import best_values, finishing_wandb

log = logging.getLogger(__name__)


def _scalars(metrics: dict) -> dict[str, float]:
    return {
        k: float(v)
        for k, v in metrics.items()
        if isinstance(v, torch.Tensor | float | int) and torch.as_tensor(v).numel() == 1
    }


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


def train(cfg: DictConfig) -> dict[str, float]:
    """Train ``cfg.stage`` on ``cfg.data``; returns the final metrics.

    Writes to ``cfg.paths.output_dir``: ``checkpoints/last.ckpt`` and the best
    checkpoint, ``metrics.csv`` (and wandb), ``config.yaml`` and ``summary.json`` (with
    the best values).
    ``stage=pipeline`` runs every stage instead (:mod:`posegpt.cli.pipeline`).
    """
    if cfg.stage.get("name") == "pipeline":
        # imported here: the pipeline module imports this one
        from posegpt.cli.pipeline import run_pipeline

        return run_pipeline(cfg)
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
    trainer: L.Trainer = instantiate(cfg.trainer, callbacks=callbacks, logger=loggers or False)
    with finishing_wandb(trainer):
        for logger in trainer.loggers:
            logger.log_hyperparams(flat_config(cfg))
        with warnings.catch_warnings():
            # the run dir always holds Hydra's files before the CSV logger starts
            warnings.filterwarnings(
                "ignore", message="Experiment logs directory .* exists and is not empty"
            )
            trainer.fit(module, datamodule=datamodule, ckpt_path=resume)
        metrics = _scalars(trainer.callback_metrics)
        best = trainer.checkpoint_callback.best_model_path if trainer.checkpoint_callback else ""
        if cfg.get("test"):
            test_metrics = trainer.test(module, datamodule=datamodule, ckpt_path=best or None)
            metrics.update(_scalars(test_metrics[0]) if test_metrics else {})

    if trainer.is_global_zero:
        summary = {
            "run_dir": str(out),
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


@report_user_errors
def train_main(cfg: DictConfig) -> float | None:
    """Entry for ``train.py``: train, then return ``cfg.optimized_metric`` for sweepers."""
    metrics = train(cfg)
    name = cfg.get("optimized_metric")
    if not name:
        return None
    if name not in metrics:
        raise ConfigError(
            f"optimized_metric {name!r} was not logged; logged: {', '.join(sorted(metrics))}"
        )
    return metrics[name]
