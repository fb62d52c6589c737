"""Reconstruction error of a motion auto-encoder, overall and per class.

Three joint position errors per frame (millimetres in the results): ``mpjpe`` with the
trajectory (the mean distance of the 24 joints), ``mpjpe_aligned`` with each frame's
pelvis moved onto the true one (the pose alone), and ``root``, the distance of the pelvis
itself (the trajectory alone). Means are over valid frames, so a long clip weighs more
than a short one, as in the VQ stage's validation metrics.

:class:`ReconstructionScore` gathers everything a VQ is scored on (these errors, its
codebook usage, and the motion quality of the reconstructions and of the clips: foot
skating, sliding, floating, penetration, jitter): eval.py's ``ckpt=<vq ckpt>`` and the VQ
stage's test step both report it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch
from torch import nn
from torchmetrics import Metric

from posegpt.data.batch import MotionBatch
from posegpt.metrics.codebook import CodebookUsage
from posegpt.metrics.motion_quality import QUALITY_KEYS, MotionQuality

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


class ReconstructionScore(nn.Module):
    """A VQ's score over batches of clips and their reconstructions: the
    :class:`ReconstructionError` overall and per class (a multi-hot clip counts under its
    lowest-index label), the :class:`~posegpt.metrics.codebook.CodebookUsage` of its
    latent steps, and the :class:`~posegpt.metrics.motion_quality.MotionQuality` of the
    reconstructions and of the clips. Every state is a sum, so the result under DDP is that
    of all ranks' clips together.

    Args:
        class_names: the dataset's classes (their order is the label ids').
        num_codebooks, codebook_size: the quantizer's.
    """

    def __init__(self, class_names: Sequence[str], num_codebooks: int, codebook_size: int) -> None:
        super().__init__()
        self.class_names = list(class_names)
        self.errors = ReconstructionError(len(self.class_names))
        self.usage = CodebookUsage(num_codebooks, codebook_size)
        self.quality = MotionQuality()
        self.real_quality = MotionQuality()

    def update(
        self,
        batch: MotionBatch,
        pred: torch.Tensor,
        true: torch.Tensor,
        indices: torch.Tensor,
        latent_valid: torch.Tensor,
    ) -> None:
        """Reconstructed and true joints (B, T, 24, 3) in metres of ``batch``'s clips (its
        mask, labels and frame rate), and the indices (B, T/f, K) with their validity (B, T/f)."""
        labels = batch.action.argmax(-1) if batch.action.ndim == 2 else batch.action
        self.errors.update(pred, true, batch.mask, labels)
        self.usage.update(indices, latent_valid)
        self.quality.update(pred, batch.mask, batch.fps)
        self.real_quality.update(true, batch.mask, batch.fps)

    def compute(self) -> dict[str, Any]:
        """``{error}_mm`` (of :data:`ERRORS`), ``codebook_usage``, ``perplexity``, the
        motion quality of the reconstructions (``skating_ratio``, ``acceleration_m_s2``, ...:
        :data:`~posegpt.metrics.motion_quality.QUALITY_KEYS`) and of the clips
        (``real_...``) as floats, ``num_clips``, ``num_frames`` and ``per_class`` (class
        name -> ``clips`` and ``{error}_mm``)."""
        measured = self.errors.compute()
        codebook = self.usage.compute()
        clips = measured["clips"].tolist()
        skating = {"": self.quality.compute(), "real_": self.real_quality.compute()}
        return {
            **{f"{k}_mm": float(measured[f"{k}_mm"]) for k in ERRORS},
            "codebook_usage": float(codebook.usage),
            "perplexity": float(codebook.perplexity),
            **{
                f"{prefix}{key}": float(value)
                for prefix, values in skating.items()
                for key, value in values.items()
            },
            "num_clips": int(sum(clips)),
            "num_frames": int(measured["frames"].sum()),
            "per_class": {
                name: {
                    "clips": clips[c],
                    **{f"{k}_mm": float(measured[f"{k}_mm_per_class"][c]) for k in ERRORS},
                }
                for c, name in enumerate(self.class_names)
            },
        }

    def reset(self) -> None:
        """Forget every batch added."""
        for metric in (self.errors, self.usage, self.quality, self.real_quality):
            metric.reset()


def reconstruction_scalars(results: dict[str, Any]) -> dict[str, float]:
    """The scalars of :meth:`ReconstructionScore.compute`'s results (undefined ones, e.g.
    the foot skating of motions that never touch the ground, left out)."""
    keys = [
        *(f"{k}_mm" for k in ERRORS),
        "codebook_usage",
        "perplexity",
        *QUALITY_KEYS,
        *(f"real_{k}" for k in QUALITY_KEYS),
    ]
    return {k: results[k] for k in keys if math.isfinite(results[k])}
