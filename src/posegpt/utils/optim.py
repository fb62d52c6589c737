"""Optimizer and learning-rate schedule shared by the stages.

A stage's optimizer is config data, ``stage.module.optim`` (:class:`OptimSettings`):
Adam (AdamW with weight decay, on weight matrices only) and a per-step schedule, built by
:func:`adam_with_schedule` over :func:`parameter_groups`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any

import lightning as L
import torch

from posegpt.errors import ConfigError

SCHEDULES = ("constant", "cosine")


@dataclass(frozen=True)
class OptimSettings:
    """The optimizer and schedule of a stage (``stage.module.optim``).

    lr: the peak learning rate; betas: Adam's; weight_decay: AdamW's decoupled decay of
    weight matrices (0: plain Adam); warmup_steps: linear warm-up from lr / warmup_steps;
    schedule: 'constant' or 'cosine' (decay to zero over the trainer's total steps).
    """

    lr: float = 1e-3
    betas: tuple[float, float] = (0.9, 0.999)
    weight_decay: float = 0.0
    warmup_steps: int = 0
    schedule: str = "constant"

    @classmethod
    def from_config(
        cls, node: Mapping[str, Any] | None, key: str = "stage.module.optim"
    ) -> OptimSettings:
        """Settings from a config node (None: the defaults), checked; a bad value is a
        :class:`~posegpt.errors.ConfigError` naming ``key.<field>``."""
        node = dict(node or {})
        known = [f.name for f in fields(cls)]
        unknown = sorted(set(node) - set(known))
        if unknown:
            raise ConfigError(f"{key}: unknown keys {unknown} (known: {known})")
        settings = cls(**{**asdict(cls()), **node})
        betas = tuple(settings.betas)
        if not (isinstance(settings.lr, int | float) and settings.lr > 0):
            raise ConfigError(f"{key}.lr must be a positive number, got {settings.lr!r}")
        if len(betas) != 2 or not all(isinstance(b, int | float) and 0 <= b < 1 for b in betas):
            raise ConfigError(f"{key}.betas must be two numbers in [0, 1), got {settings.betas!r}")
        if not (isinstance(settings.weight_decay, int | float) and settings.weight_decay >= 0):
            raise ConfigError(f"{key}.weight_decay must be >= 0, got {settings.weight_decay!r}")
        if not (isinstance(settings.warmup_steps, int) and settings.warmup_steps >= 0):
            raise ConfigError(
                f"{key}.warmup_steps must be an integer >= 0, got {settings.warmup_steps!r}"
            )
        if settings.schedule not in SCHEDULES:
            raise ConfigError(
                f"{key}.schedule must be one of {', '.join(SCHEDULES)}, got {settings.schedule!r}"
            )
        return cls(**{**asdict(settings), "betas": betas})


def lr_lambda(warmup_steps: int, total_steps: int, schedule: str) -> Callable[[int], float]:
    """Linear warm-up, then constant or cosine decay to zero at ``total_steps``."""
    if schedule not in SCHEDULES:
        raise ConfigError(
            f"stage.module.optim.schedule must be one of {', '.join(SCHEDULES)}, got {schedule!r}"
        )

    def factor(step: int) -> float:
        if warmup_steps and step < warmup_steps:
            return (step + 1) / warmup_steps
        if schedule == "constant":
            return 1.0
        progress = (step - warmup_steps) / max(1, total_steps - warmup_steps)
        return 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))

    return factor


def parameter_groups(module: torch.nn.Module, weight_decay: float) -> list[dict]:
    """Adam groups 'decay' (the weights of linear and convolution layers) and 'no_decay'
    (biases, norms, embeddings, position tables: decaying them only pulls them towards
    zero); one group when weight_decay is 0. The learning-rate monitor logs
    ``train/lr/<group>`` for two groups, ``train/lr`` for one."""
    params = [p for p in module.parameters() if p.requires_grad]
    if not weight_decay:
        return [{"params": params, "weight_decay": 0.0}]
    decayed = {
        id(m.weight)
        for m in module.modules()
        if isinstance(m, (torch.nn.Linear, torch.nn.Conv1d)) and m.weight.requires_grad
    }
    groups = [
        {
            "name": "decay",
            "params": [p for p in params if id(p) in decayed],
            "weight_decay": weight_decay,
        },
        {
            "name": "no_decay",
            "params": [p for p in params if id(p) not in decayed],
            "weight_decay": 0.0,
        },
    ]
    return [g for g in groups if g["params"]]


def _fused_supported(groups: list[dict], trainer: L.Trainer | None) -> bool:
    """The fused Adam kernel (one pass over each parameter: faster than the
    foreach form on CPU) takes float parameters on CPU or CUDA; fp16 with a grad scaler
    unscales inside the fused step, which Lightning's gradient clipping cannot follow."""
    if trainer is not None and str(trainer.precision).startswith("16"):
        return False
    return all(
        p.is_floating_point() and p.device.type in ("cpu", "cuda")
        for g in groups
        for p in g["params"]
    )


class FusedClipping:
    """LightningModule mixin: gradient clipping that works with the fused Adam of
    :func:`adam_with_schedule`. Lightning's own clipping refuses fused optimizers under any
    mixed precision; their gradients are never scaled (see :func:`_fused_supported`), so
    they are clipped directly."""

    def configure_gradient_clipping(
        self,
        optimizer: torch.optim.Optimizer,
        gradient_clip_val: float | None = None,
        gradient_clip_algorithm: str | None = None,
    ) -> None:
        if not gradient_clip_val:
            return
        if not optimizer.defaults.get("fused"):
            self.clip_gradients(optimizer, gradient_clip_val, gradient_clip_algorithm)
            return
        params = [p for g in optimizer.param_groups for p in g["params"] if p.grad is not None]
        if gradient_clip_algorithm == "value":
            torch.nn.utils.clip_grad_value_(params, gradient_clip_val)
        else:
            torch.nn.utils.clip_grad_norm_(params, gradient_clip_val)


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
    """Adam (AdamW when weight_decay > 0; fused where supported) with a per-step schedule.

    ``params`` are parameters or groups (:func:`parameter_groups`); ``trainer`` gives the
    precision and the total number of steps of a cosine schedule.
    """
    groups = list(params)
    if groups and not isinstance(groups[0], dict):
        groups = [{"params": groups}]
    cls = torch.optim.AdamW if weight_decay else torch.optim.Adam
    fused = _fused_supported(groups, trainer)
    optimizer = cls(
        groups,
        lr=lr,
        betas=tuple(betas),
        weight_decay=weight_decay,
        fused=fused or None,
        foreach=None if fused else True,
    )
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
