"""Reconstruction error of a motion auto-encoder, overall and per class.

Three joint position errors per frame (millimetres in the results): ``mpjpe`` with the
trajectory (the mean distance of the 24 joints), ``mpjpe_aligned`` with each frame's
pelvis moved onto the true one (the pose alone), and ``root``, the distance of the pelvis
itself (the trajectory alone). Means are over valid frames, so a long clip weighs more
than a short one, as in the VQ stage's validation metrics.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch
from torchmetrics import Metric

ERRORS = ("mpjpe", "mpjpe_aligned", "root")


def joint_errors(pred: torch.Tensor, true: torch.Tensor) -> dict[str, torch.Tensor]:
    """Per-frame errors (..., T) in metres of joints (..., T, 24, 3), keyed as :data:`ERRORS`."""
    aligned = (pred - pred[..., :1, :]) - (true - true[..., :1, :])
    return {
        "mpjpe": (pred - true).norm(dim=-1).mean(-1),
        "mpjpe_aligned": aligned.norm(dim=-1).mean(-1),
        "root": (pred[..., 0, :] - true[..., 0, :]).norm(dim=-1),
    }


class ReconstructionError(Metric):
    """Frame-weighted mean of each of :data:`ERRORS`, overall and per class.

    The states are sums over frames and clips, sum-reduced, so the result under DDP is
    that of all ranks' clips together.
    """

    full_state_update = False

    def __init__(self, num_classes: int, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.num_classes = num_classes
        self.add_state(
            "sums",
            default=torch.zeros(len(ERRORS), num_classes, dtype=torch.float64),
            dist_reduce_fx="sum",
        )
        self.add_state(
            "frames", default=torch.zeros(num_classes, dtype=torch.float64), dist_reduce_fx="sum"
        )
        self.add_state(
            "clips", default=torch.zeros(num_classes, dtype=torch.long), dist_reduce_fx="sum"
        )

    def update(
        self, pred: torch.Tensor, true: torch.Tensor, valid: torch.Tensor, labels: torch.Tensor
    ) -> None:
        """Joints pred and true (B, T, 24, 3) in metres, valid (B, T), labels (B,) class ids."""
        if labels.min() < 0 or labels.max() >= self.num_classes:
            raise ValueError(
                f"ReconstructionError: labels must lie in [0, {self.num_classes}), got "
                f"{labels.min().item()}..{labels.max().item()}"
            )
        valid = valid.bool()
        errors = joint_errors(pred, true)
        per_clip = torch.stack(  # where, not a product: a padded frame's value never enters
            [torch.where(valid, errors[k].to(torch.float64), 0.0).sum(1) for k in ERRORS]
        )
        self.sums.index_add_(1, labels, per_clip)
        self.frames.index_add_(0, labels, valid.sum(1).to(torch.float64))
        self.clips.index_add_(0, labels, torch.ones_like(labels))

    def compute(self) -> dict[str, torch.Tensor]:
        """``{error}_mm`` overall (scalars) and ``{error}_mm_per_class`` (C,) (NaN for a
        class without frames), ``frames`` and ``clips`` per class."""
        overall = self.sums.sum(1) / self.frames.sum().clamp(min=1) * 1000.0
        per_class = self.sums / self.frames.clamp(min=1) * 1000.0
        per_class = per_class.masked_fill(self.frames == 0, math.nan)
        results: dict[str, torch.Tensor] = {"frames": self.frames, "clips": self.clips}
        for i, key in enumerate(ERRORS):
            results[f"{key}_mm"] = overall[i]
            results[f"{key}_mm_per_class"] = per_class[i]
        return results


def per_class_table(results: dict[str, Any], class_names: Sequence[str]) -> str:
    """Markdown: one row per class that has clips, then the whole split."""
    lines = [
        "| class | clips | MPJPE (mm) ↓ | pelvis-aligned (mm) ↓ | root (mm) ↓ |",
        "| --- | --- | --- | --- | --- |",
    ]
    for name in class_names:
        row = results["per_class"][name]
        if row["clips"]:
            cells = [f"{row[f'{k}_mm']:.1f}" for k in ERRORS]
            lines.append(f"| {name} | {row['clips']} | " + " | ".join(cells) + " |")
    cells = [f"{results[f'{k}_mm']:.1f}" for k in ERRORS]
    lines.append(f"| all | {results['num_clips']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
