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
from posegpt.utils.config import build_group, build_module, flat_config, to_primitive

log = logging.getLogger(__name__)

# The run dir always holds Hydra's files before the CSV logger starts: that is expected.
warnings.filterwarnings("ignore", message="Experiment logs directory .* exists and is not empty")


def _scalars(metrics: dict) -> dict[str, float]:
    return {
        k: float(v)
        for k, v in metrics.items()
        if isinstance(v, torch.Tensor | float | int) and torch.as_tensor(v).numel() == 1
    }


def train(cfg: DictConfig) -> dict[str, float]:
    """Train ``cfg.stage`` on ``cfg.data``; returns the final metrics.

    Writes to ``cfg.paths.output_dir``: ``checkpoints/last.ckpt`` and the best
    checkpoint, ``metrics.csv`` (and wandb), ``config.yaml`` and ``summary.json``.
    """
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
    for logger in trainer.loggers:
        logger.log_hyperparams(flat_config(cfg))

    trainer.fit(module, datamodule=datamodule, ckpt_path=cfg.get("ckpt_path"))
    metrics = _scalars(trainer.callback_metrics)
    best = trainer.checkpoint_callback.best_model_path if trainer.checkpoint_callback else ""
    if cfg.get("test"):
        test_metrics = trainer.test(module, datamodule=datamodule, ckpt_path=best or None)
        metrics.update(_scalars(test_metrics[0]) if test_metrics else {})

    summary = {"run_dir": str(out), "best_checkpoint": best, "metrics": metrics}
    if trainer.is_global_zero:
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
