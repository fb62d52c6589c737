"""Foot skating: how fast a foot slides while it is on the ground.

FID and accuracy read motions through an evaluator's features and do not see a foot that
glides over the floor; this measures it directly on joint positions (B, T, 24, 3), metres,
y up (the SMPL joints of :func:`posegpt.body.forward_kinematics`), with a mask (B, T) of
valid frames and the frame rate.

The foot joints are SMPL's ankles and feet (toes), :data:`FOOT_JOINTS`. A foot joint is
in contact at frame t when its height is less than ``contact_height`` (0.05 m) above its
own lowest height over that motion's valid frames: per joint and per motion, so ankles and
toes each have their standing height, and a motion floating above the floor is still
judged. A sample is one foot joint over a pair of consecutive valid frames (t, t + 1); it
is a contact sample when the joint is in contact in both frames, and its skating speed is
then the horizontal (x, z) speed ``|p(t + 1) - p(t)| * fps``.

Results: ``foot_skating_cm_s``, the mean skating speed over all contact samples in cm/s
(NaN when no sample is in contact: undefined, not 0), and ``contact_fraction``, contact
samples over all samples. Motions without contact add nothing to the first.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from torchmetrics import Metric

from posegpt.body import NUM_JOINTS, smpl_skeleton

FOOT_JOINTS = ("left_ankle", "right_ankle", "left_foot", "right_foot")
CONTACT_HEIGHT = 0.05  # metres above the joint's lowest height in the motion
# The keys of foot_skating and FootSkating.compute.
RESULTS = ("foot_skating_cm_s", "contact_fraction")


def foot_indices() -> list[int]:
    """Indices of :data:`FOOT_JOINTS` in the SMPL skeleton."""
    skeleton = smpl_skeleton()
    return [skeleton.index(name) for name in FOOT_JOINTS]


def skating_sums(
    joints: torch.Tensor, mask: torch.Tensor, fps: float, contact_height: float = CONTACT_HEIGHT
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Float64 scalars over a batch: the sum of contact samples' speeds (m/s), the number
    of contact samples and of all samples (see the module docstring)."""
    if joints.ndim != 4 or joints.shape[2:] != (NUM_JOINTS, 3) or mask.shape != joints.shape[:2]:
        raise ValueError(
            f"foot skating: joints must be (B, T, 24, 3) with a (B, T) mask, got "
            f"{tuple(joints.shape)} and {tuple(mask.shape)}"
        )
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"foot skating: fps must be positive, got {fps}")
    valid = mask.bool()[..., None]  # (B, T, 1)
    feet = joints[:, :, foot_indices()].to(torch.float64)  # (B, T, F, 3)
    height = feet[..., 1]
    # where, not arithmetic with the mask: a NaN in a padded frame never enters
    floor = torch.where(valid, height, math.inf).amin(1, keepdim=True)
    contact = valid & (torch.where(valid, height, math.inf) - floor < contact_height)
    pairs = valid[:, 1:] & valid[:, :-1]  # (B, T - 1, 1)
    both = contact[:, 1:] & contact[:, :-1]  # (B, T - 1, F), only where both frames are valid
    step = feet[:, 1:, :, [0, 2]] - feet[:, :-1, :, [0, 2]]
    speed = torch.where(both, step.norm(dim=-1), 0.0) * fps
    samples = pairs.sum(dtype=torch.float64) * feet.shape[2]
    return speed.sum(), both.sum(dtype=torch.float64), samples


def _results(
    speed: torch.Tensor, contacts: torch.Tensor, samples: torch.Tensor
) -> dict[str, torch.Tensor]:
    nan = torch.tensor(math.nan, dtype=torch.float64, device=speed.device)
    return {
        "foot_skating_cm_s": torch.where(contacts > 0, 100.0 * speed / contacts.clamp(min=1), nan),
        "contact_fraction": torch.where(samples > 0, contacts / samples.clamp(min=1), nan),
    }


def foot_skating(
    joints: torch.Tensor, mask: torch.Tensor, fps: float, contact_height: float = CONTACT_HEIGHT
) -> dict[str, float]:
    """``{"foot_skating_cm_s", "contact_fraction"}`` of a batch of motions (see the module
    docstring)."""
    sums = skating_sums(joints, mask, fps, contact_height)
    return {key: float(value) for key, value in _results(*sums).items()}


class FootSkating(Metric):
    """:func:`foot_skating` accumulated over batches (each with its own frame rate).

    The states are sums over samples, sum-reduced, so the result under DDP is that of all
    ranks' motions together.
    """

    full_state_update = False

    def __init__(self, contact_height: float = CONTACT_HEIGHT, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        if not (math.isfinite(contact_height) and contact_height > 0):
            raise ValueError(f"FootSkating: contact_height must be positive, got {contact_height}")
        self.contact_height = contact_height
        for name in ("speed", "contacts", "samples"):
            self.add_state(name, default=torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, joints: torch.Tensor, mask: torch.Tensor, fps: float) -> None:
        """Joints (B, T, 24, 3) metres, y up; mask (B, T) valid frames; fps their frame rate."""
        speed, contacts, samples = skating_sums(joints, mask, fps, self.contact_height)
        self.speed += speed
        self.contacts += contacts
        self.samples += samples

    def compute(self) -> dict[str, torch.Tensor]:
        """``foot_skating_cm_s`` (NaN without contact) and ``contact_fraction``."""
        return _results(self.speed, self.contacts, self.samples)
