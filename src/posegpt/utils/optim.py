"""Optimizer and learning-rate schedule shared by the stages."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable

import lightning as L
import torch

from posegpt.errors import ConfigError


def lr_lambda(warmup_steps: int, total_steps: int, schedule: str) -> Callable[[int], float]:
    """Linear warm-up, then constant or cosine decay to zero at ``total_steps``."""
    if schedule not in ("constant", "cosine"):
        raise ConfigError(f"stage.module.schedule must be 'constant' or 'cosine', got {schedule!r}")

    def factor(step: int) -> float:
        if warmup_steps and step < warmup_steps:
            return (step + 1) / warmup_steps
        if schedule == "constant":
            return 1.0
        progress = (step - warmup_steps) / max(1, total_steps - warmup_steps)
        return 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))

    return factor


def adam_with_schedule(
    params: Iterable[torch.nn.Parameter] | list[dict],
    trainer: L.Trainer | None,
    *,
    lr: float,
    betas: tuple[float, float],
    weight_decay: float,
    warmup_steps: int,
    schedule: str,
) -> dict:
    """Adam (AdamW when weight_decay > 0, foreach implementation) with a per-step schedule.

    ``trainer`` gives the total number of steps of a cosine schedule (None otherwise).
    """
    cls = torch.optim.AdamW if weight_decay else torch.optim.Adam
    optimizer = cls(params, lr=lr, betas=tuple(betas), weight_decay=weight_decay, foreach=True)
    total = (
        int(trainer.estimated_stepping_batches)
        if trainer is not None and schedule == "cosine"
        else 1
    )
    scheduler = torch.optim.lr_scheduler.LambdaLR(
        optimizer, lr_lambda(warmup_steps, total, schedule)
    )
    return {
        "optimizer": optimizer,
        "lr_scheduler": {"scheduler": scheduler, "interval": "step", "name": "train/lr"},
    }


def decay_groups(module: torch.nn.Module, weight_decay: float) -> list[dict]:
    """Two parameter groups: weight decay on the matrices that multiply activations
    (weights of linear layers and other parameters named ``weight`` with two or more
    dimensions, outside embeddings), none on biases, norms, embeddings, position tables
    and learned tokens, which decay would only pull towards zero (nanoGPT's split).
    Named, so the learning-rate monitor logs ``train/lr/decay`` and ``train/lr/no_decay``."""
    embeddings = {id(m.weight) for m in module.modules() if isinstance(m, torch.nn.Embedding)}
    decay, keep = [], []
    for name, param in module.named_parameters():
        if not param.requires_grad:
            continue
        is_matrix = name.rsplit(".", 1)[-1] == "weight" and param.ndim >= 2
        (decay if is_matrix and id(param) not in embeddings else keep).append(param)
    return [
        {"params": decay, "weight_decay": weight_decay, "name": "decay"},
        {"params": keep, "weight_decay": 0.0, "name": "no_decay"},
    ]
