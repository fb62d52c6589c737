"""Jitter: the joints' mean acceleration and jerk.

A decoder that lets consecutive frames disagree makes motion shake: every joint's path
gains high-frequency wiggles that FID and accuracy do not see and feet visibly slide. The
field measures it as the mean magnitude of the joints' acceleration, the second difference
of positions times fps^2 (MotionGPT's and T2M-GPT's acceleration figures, the smoothness
terms of MDM and EDGE), and of the jerk, the third difference times fps^3:

    acceleration = mean |p(t + 1) - 2 p(t) + p(t - 1)| * fps^2     (m/s^2)
    jerk         = mean |p(t + 2) - 3 p(t + 1) + 3 p(t) - p(t - 1)| * fps^3   (m/s^3)

over all 24 joints and every run of 3 (4) consecutive valid frames, positions in metres.
Both are physical, so they compare across frame rates for smooth motion; jitter of a
fixed size in metres weighs more at a higher frame rate, which is what it looks like.
Real Bandai-Namco test clips at 20 fps: about 4.2 m/s^2.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from torchmetrics import Metric

from posegpt.metrics.foot_skating import check_motions

DEFINITION = (
    "Acceleration / jerk: the joints' mean second / third difference of position times "
    "fps² / fps³ (jitter; closer to the real clips' is better)."
)


def jitter_sums(
    joints: torch.Tensor, mask: torch.Tensor, fps: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Float64 scalars over a batch: summed acceleration magnitudes (m/s^2) and their
    number (joint, frame triplet), summed jerk magnitudes (m/s^3) and their number."""
    check_motions(joints, mask, fps, "jitter")
    valid = mask.bool()
    p = torch.where(valid[..., None, None], joints.to(torch.float64), 0.0)
    acc = (p[:, 2:] - 2 * p[:, 1:-1] + p[:, :-2]).norm(dim=-1) * fps**2  # (B, T - 2, J)
    jerk = (p[:, 3:] - 3 * p[:, 2:-1] + 3 * p[:, 1:-2] - p[:, :-3]).norm(dim=-1) * fps**3
    triple = (valid[:, 2:] & valid[:, 1:-1] & valid[:, :-2])[..., None]
    quad = triple[:, 1:] & valid[:, :-3, None]
    joints_n = joints.shape[2]
    return (
        torch.where(triple, acc, 0.0).sum(),
        triple.sum(dtype=torch.float64) * joints_n,
        torch.where(quad, jerk, 0.0).sum(),
        quad.sum(dtype=torch.float64) * joints_n,
    )


class Jitter(Metric):
    """:func:`jitter_sums` accumulated over batches; sum-reduced states (correct under DDP)."""

    full_state_update = False

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        for name in ("acc", "acc_n", "jerk", "jerk_n"):
            self.add_state(name, default=torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, joints: torch.Tensor, mask: torch.Tensor, fps: float) -> None:
        """Joints (B, T, 24, 3) metres; mask (B, T) valid frames; fps their frame rate."""
        acc, acc_n, jerk, jerk_n = jitter_sums(joints, mask, fps)
        self.acc += acc
        self.acc_n += acc_n
        self.jerk += jerk
        self.jerk_n += jerk_n

    def compute(self) -> dict[str, torch.Tensor]:
        """``acceleration_m_s2`` and ``jerk_m_s3`` (NaN with too few frames)."""
        nan = torch.tensor(math.nan, dtype=torch.float64, device=self.acc.device)
        return {
            "acceleration_m_s2": torch.where(
                self.acc_n > 0, self.acc / self.acc_n.clamp(min=1), nan
            ),
            "jerk_m_s3": torch.where(self.jerk_n > 0, self.jerk / self.jerk_n.clamp(min=1), nan),
        }


def jitter(joints: torch.Tensor, mask: torch.Tensor, fps: float) -> dict[str, float]:
    """:class:`Jitter`'s figures of one batch of motions, as floats."""
    metric = Jitter()
    metric.update(joints, mask, fps)
    return {key: float(value) for key, value in metric.compute().items()}
