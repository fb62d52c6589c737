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
    """The fused Adam kernel (one pass over each parameter: several times faster than the
    foreach form on CPU) takes float parameters on CPU or CUDA; fp16 with a grad scaler
    unscales inside the fused step, which Lightning's gradient clipping cannot follow."""
    if trainer is not None and str(trainer.precision).startswith("16"):
        return False
    return all(
        p.is_floating_point() and p.device.type in ("cpu", "cuda")
        for g in groups
        for p in g["params"]
    )


def clip_gradients(
    module: L.LightningModule,
    optimizer: torch.optim.Optimizer,
    clip_val: float | None,
    algorithm: str | None,
) -> None:
    """A stage's ``configure_gradient_clipping``: gradients of a fused optimizer are never
    scaled (see :func:`_fused_supported`), so they are clipped directly; Lightning's own
    clipping refuses fused optimizers under any mixed precision."""
    if not clip_val:
        return
    if not optimizer.defaults.get("fused"):
        module.clip_gradients(optimizer, clip_val, algorithm)
        return
    params = [p for g in optimizer.param_groups for p in g["params"] if p.grad is not None]
    if algorithm == "value":
        torch.nn.utils.clip_grad_value_(params, clip_val)
    else:
        torch.nn.utils.clip_grad_norm_(params, clip_val)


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
