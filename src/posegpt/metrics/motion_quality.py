"""Motion quality: every measure of how motion looks, beside FID and accuracy, in one
metric (:class:`MotionQuality`): the foot contact figures of
:mod:`posegpt.metrics.foot_skating` (the skating ratio, foot sliding, contact, floating,
penetration) and the jitter of :mod:`posegpt.metrics.jitter` (acceleration, jerk).

Real, reconstructed and generated motion are each scored with it, and every figure is
read beside the real clips': closer is better (:data:`QUALITY_KEYS`).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from posegpt.metrics.foot_skating import DEFINITION as CONTACT_DEFINITION
from posegpt.metrics.foot_skating import FootContact
from posegpt.metrics.jitter import DEFINITION as JITTER_DEFINITION
from posegpt.metrics.jitter import Jitter

# The figures, in the order tables show them, with their headers.
QUALITY_KEYS = {
    "skating_ratio": "Skating ratio",
    "foot_sliding_cm_s": "Foot sliding (cm/s)",
    "floating_fraction": "Floating",
    "penetration_fraction": "Penetration",
    "acceleration_m_s2": "Acceleration (m/s²)",
    "jerk_m_s3": "Jerk (m/s³)",
    "contact_fraction": "Foot contact",
}
QUALITY_DEFINITION = f"{CONTACT_DEFINITION} {JITTER_DEFINITION}"


class MotionQuality(nn.Module):
    """:class:`FootContact` and :class:`Jitter` of motions, updated together; sum-reduced
    states (correct under DDP)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__()
        self.contact = FootContact(**kwargs)
        self.jitter = Jitter(**kwargs)

    def update(self, joints: torch.Tensor, mask: torch.Tensor, fps: float) -> None:
        """Joints (B, T, 24, 3) metres, y up, floor at 0; mask (B, T); fps their rate."""
        self.contact.update(joints, mask, fps)
        self.jitter.update(joints, mask, fps)

    def compute(self) -> dict[str, float]:
        """Every figure of :data:`QUALITY_KEYS` as a float (NaN where undefined)."""
        values = {**self.contact.compute(), **self.jitter.compute()}
        return {key: float(values[key]) for key in QUALITY_KEYS}

    def reset(self) -> None:
        """Forget every batch added."""
        self.contact.reset()
        self.jitter.reset()


def motion_quality(joints: torch.Tensor, mask: torch.Tensor, fps: float) -> dict[str, float]:
    """:class:`MotionQuality`'s figures of one batch of motions."""
    metric = MotionQuality()
    metric.update(joints, mask, fps)
    return metric.compute()
