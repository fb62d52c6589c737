"""The body of ``python eval.py``: score a classifier checkpoint on a split of its data."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import lightning as L
import torch
from omegaconf import DictConfig

from posegpt.errors import CheckpointError, ConfigError, report_user_errors
from posegpt.stages.classifier import ClassifierStage
from posegpt.utils.checkpoints import build_datamodule, load_stage
from posegpt.utils.config import to_primitive

log = logging.getLogger(__name__)


@torch.no_grad()
def evaluate_classifier(
    module: ClassifierStage, loader: torch.utils.data.DataLoader, class_names: list[str]
) -> dict:
    """Accuracy overall and per class, and the confusion matrix (rows: true class)."""
    num_classes = len(class_names)
    confusion = torch.zeros(num_classes, num_classes, dtype=torch.long)
    hits = total = 0
    for batch in loader:
        logits = module(batch)
        pred = logits.argmax(-1)
        if batch.action.ndim == 2:
            hits += int(batch.action.gather(1, pred[:, None]).gt(0).sum())
            target = batch.action.argmax(-1)
        else:
            target = batch.action
            hits += int((pred == target).sum())
        total += batch.batch_size
        confusion += torch.bincount(target * num_classes + pred, minlength=num_classes**2).view(
            num_classes, num_classes
        )
    support = confusion.sum(1)
    per_class = {
        name: (float(confusion[c, c] / support[c]) if support[c] else None)
        for c, name in enumerate(class_names)
    }
    return {
        "accuracy": hits / max(total, 1),
        "num_clips": total,
        "per_class_accuracy": per_class,
        "confusion": confusion.tolist(),
    }


@report_user_errors
def evaluate(cfg: DictConfig) -> dict:
    """Evaluate ``cfg.ckpt`` on ``cfg.split``; writes ``metrics.json`` to the run dir."""
    L.seed_everything(cfg.seed)
    module, stored = load_stage(cfg.ckpt)
    if not isinstance(module, ClassifierStage):
        raise CheckpointError(
            f"ckpt={cfg.ckpt}: eval.py scores classifier checkpoints; this is {type(module).__name__}"
        )
    if cfg.get("hidden_init"):
        if cfg.hidden_init not in ("randn", "zeros"):
            raise ConfigError(f"hidden_init must be randn or zeros, got {cfg.hidden_init!r}")
        module.net.hidden_init = cfg.hidden_init
    data_cfg = to_primitive(cfg.data) if cfg.get("data") else stored["data"]
    datamodule = build_datamodule(data_cfg)
    datamodule.prepare_data()
    results = evaluate_classifier(
        module, datamodule.eval_dataloader(cfg.split), datamodule.class_names
    )
    results.update({"ckpt": str(cfg.ckpt), "split": cfg.split})
    out = Path(cfg.paths.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(results, indent=2))
    log.info(
        "%s accuracy on %s (%d clips): %.4f",
        type(module).__name__,
        cfg.split,
        results["num_clips"],
        results["accuracy"],
    )
    log.info("metrics written to %s", out / "metrics.json")
    return results
