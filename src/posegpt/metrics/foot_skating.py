"""Foot contact: the foot skating ratio (the field's measure), foot sliding while in contact,
floating and ground penetration.

All read joint positions (B, T, 24, 3) in metres, y up, the floor at y = 0: every
prepared clip is floored (its lowest joint over the clip on y = 0,
:func:`posegpt.data.clips.floored`), so a model trained on them makes motion on that floor,
and motions from elsewhere (``eval.py motions=``) must be floored the same way. A mask
(B, T) marks the valid frames (each motion's first frames, as every batch here has them). Thresholds are physical (metres, metres
per second) and the motions are read at one rate, :data:`REFERENCE_FPS`.

**Foot skating ratio** (:func:`skating_ratios`), as Guided Motion Diffusion defines it
(Karunratanakul et al., ICCV 2023; korrawe/guided-motion-diffusion,
``data_loaders/humanml/utils/metrics.py``, ``calculate_skating_ratio``; the measure MotionLCM
and OmniControl report): the toes (SMPL joints 10 and 11); per pair of consecutive frames a
toe's horizontal speed ``|(x, z)(t + 1) - (x, z)(t)| * fps`` and that speed's moving average
over :data:`AVERAGE_PAIRS` (5) pairs (zeros outside the motion, as the reference's
``uniform_filter1d(mode="constant")``); a toe skates in a pair when it is under
:data:`CONTACT_HEIGHT` (5 cm) in both frames and both its speed and the average exceed
:data:`SKATING_SPEED` (0.5 m/s); a pair skates when either toe does. Per motion: skating
pairs over its pairs; reported as the mean over motions. The reference works at 20 fps
(hard-coded), and its "under 5 cm in both frames of a pair" makes the figure depend on the
frame rate (a real walk scores 0.14 / 0.24 / 0.30 at 15 / 30 / 60 fps: the finer the
frames, the more of each toe-off counts as contact): motions at another rate are resampled
to 20 fps first (joint positions, linearly), so the figure is the reference's at any rate.
One departure: each motion counts its own valid frames (the reference divides by the
padded batch length). Real HumanML3D motion scores about 0.05-0.075.

**Foot sliding** (:func:`sliding_sums`): the slip of planted toes, the mean horizontal
speed of a toe over the frame pairs in which it is in contact: under :data:`CONTACT_HEIGHT`
in both frames and slower than :data:`CONTACT_SPEED`, the skating speed (a toe moving
faster is swinging or skating, which the ratio counts: without a limit the toe-off and
landing of every real step counted as sliding, and the figure moved with the frame rate),
at 20 fps as the ratio. In cm/s; NaN when no pair is in contact (undefined, not 0). With
it, the fraction of toe pairs in contact. A pose gliding at 1 m/s skates in every pair; one
gliding at 0.3 m/s never skates and slides at 30 cm/s.

**Floating and penetration** (:func:`ground_sums`): the fraction of valid frames whose
lowest foot joint (ankles and toes) is more than :data:`FLOAT_HEIGHT` (5 cm) above the
floor, or more than :data:`PENETRATION_DEPTH` (2 cm) below it. The skating ratio cannot see
either: a motion hovering 6 cm up never touches the floor, one sunk into it always does.
"""

from __future__ import annotations

import math
from typing import Any

import torch
import torch.nn.functional as F
from torchmetrics import Metric

from posegpt.body import NUM_JOINTS, smpl_skeleton
from posegpt.body.transforms import resample_joints

TOE_JOINTS = ("left_foot", "right_foot")  # SMPL's "foot" joints are the toes (10, 11)
FOOT_JOINTS = ("left_ankle", "right_ankle", "left_foot", "right_foot")
CONTACT_HEIGHT = 0.05  # m above the floor: a toe under it touches the ground
SKATING_SPEED = 0.5  # m/s: a touching toe faster than this skates (the reference's)
AVERAGE_PAIRS = 5  # the speed's moving average, in frame pairs at REFERENCE_FPS
REFERENCE_FPS = 20.0  # the reference's rate: motions are resampled to it
CONTACT_SPEED = SKATING_SPEED  # m/s: a low toe faster than this is not planted
FLOAT_HEIGHT = 0.05  # m: the lowest foot joint above this floats
PENETRATION_DEPTH = 0.02  # m: the lowest foot joint below -this is in the floor

# What the figures mean, for the notes under tables.
DEFINITION = (
    "Skating ratio: the fraction of frame pairs in which a toe under "
    f"{100 * CONTACT_HEIGHT:g} cm moves faster than {SKATING_SPEED:g} m/s (Guided Motion "
    "Diffusion's measure; real motion about 0.05-0.08). Foot sliding: the toes' mean "
    f"horizontal speed while in contact (under {100 * CONTACT_HEIGHT:g} cm and slower than "
    f"{CONTACT_SPEED:g} m/s). Floating / penetration: the fraction of frames whose lowest "
    f"foot joint is over {100 * FLOAT_HEIGHT:g} cm above the floor / over "
    f"{100 * PENETRATION_DEPTH:g} cm below it."
)


def joint_indices(names: tuple[str, ...]) -> list[int]:
    """Indices of SMPL joints by name."""
    skeleton = smpl_skeleton()
    return [skeleton.index(name) for name in names]


def check_motions(joints: torch.Tensor, mask: torch.Tensor, fps: float, what: str) -> None:
    """Refuse joints that are not (B, T, 24, 3) with a (B, T) mask, or a bad frame rate."""
    if joints.ndim != 4 or joints.shape[2:] != (NUM_JOINTS, 3) or mask.shape != joints.shape[:2]:
        raise ValueError(
            f"{what}: joints must be (B, T, 24, 3) with a (B, T) mask, got "
            f"{tuple(joints.shape)} and {tuple(mask.shape)}"
        )
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"{what}: fps must be positive, got {fps}")


def at_reference_rate(
    joints: torch.Tensor, mask: torch.Tensor, fps: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Joints (B, T, 24, 3) with their mask at :data:`REFERENCE_FPS`: each motion's valid
    frames (its first ``mask.sum(1)``) linearly resampled
    (:func:`posegpt.body.transforms.resample_joints`), float64; unchanged at 20 fps.
    Frames past a motion's new length are zeros."""
    joints = joints.to(torch.float64)
    valid = mask.bool()
    if abs(fps - REFERENCE_FPS) < 1e-9:
        return torch.where(valid[..., None, None], joints, 0.0), valid
    motions = [
        resample_joints(motion[:n], fps, REFERENCE_FPS)
        for motion, n in zip(joints, valid.sum(1).tolist(), strict=True)
    ]
    frames = max((len(m) for m in motions), default=0)
    out = joints.new_zeros(len(motions), frames, *joints.shape[2:])
    out_mask = torch.zeros(len(motions), frames, dtype=torch.bool, device=joints.device)
    for i, motion in enumerate(motions):
        out[i, : len(motion)] = motion
        out_mask[i, : len(motion)] = True
    return out, out_mask


def _pairs(joints: torch.Tensor, mask: torch.Tensor, fps: float, names: tuple[str, ...]):
    """Per pair of consecutive frames (B, T - 1, J) of the named joints: both frames
    valid (B, T - 1, 1), the larger of the two heights, and the horizontal speed (m/s);
    invalid frames never enter the arithmetic (their values may be NaN)."""
    valid = mask.bool()[..., None]
    feet = joints[:, :, joint_indices(names)].to(torch.float64)
    feet = torch.where(valid[..., None], feet, 0.0)
    pair = valid[:, 1:] & valid[:, :-1]
    height = torch.maximum(feet[:, 1:, :, 1], feet[:, :-1, :, 1])
    step = feet[:, 1:, :, [0, 2]] - feet[:, :-1, :, [0, 2]]
    return pair, height, step.norm(dim=-1) * fps


def skating_ratios(joints: torch.Tensor, mask: torch.Tensor, fps: float) -> torch.Tensor:
    """The foot skating ratio of each motion (B,) float64 (see the module docstring); NaN
    for a motion with fewer than two valid frames at 20 fps."""
    check_motions(joints, mask, fps, "skating ratio")
    return _skating_ratios(*at_reference_rate(joints, mask, fps))


def _skating_ratios(joints: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """:func:`skating_ratios` of motions already at :data:`REFERENCE_FPS`."""
    if joints.shape[1] < 2:
        return torch.full((joints.shape[0],), math.nan, dtype=torch.float64, device=joints.device)
    pair, height, speed = _pairs(joints, mask, REFERENCE_FPS, TOE_JOINTS)
    speed = torch.where(pair, speed, 0.0)
    k = AVERAGE_PAIRS
    b, n, j = speed.shape
    flat = speed.permute(0, 2, 1).reshape(b * j, 1, n)
    average = F.avg_pool1d(flat, k, stride=1, padding=k // 2, count_include_pad=True)
    average = average.reshape(b, j, n).permute(0, 2, 1)
    skating = pair & (height < CONTACT_HEIGHT) & (speed > SKATING_SPEED)
    skating = (skating & (average > SKATING_SPEED)).any(-1)
    pairs = pair[..., 0].sum(1, dtype=torch.float64)
    nan = torch.tensor(math.nan, dtype=torch.float64, device=joints.device)
    return torch.where(pairs > 0, skating.sum(1, dtype=torch.float64) / pairs.clamp(min=1), nan)


def sliding_sums(
    joints: torch.Tensor, mask: torch.Tensor, fps: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Float64 scalars over a batch: the summed speed (m/s) of the toe pairs in contact,
    their number, and the number of all toe pairs (see the module docstring)."""
    check_motions(joints, mask, fps, "foot sliding")
    return _sliding_sums(*at_reference_rate(joints, mask, fps))


def _sliding_sums(
    joints: torch.Tensor, mask: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """:func:`sliding_sums` of motions already at :data:`REFERENCE_FPS`."""
    pair, height, speed = _pairs(joints, mask, REFERENCE_FPS, TOE_JOINTS)
    contact = pair & (height < CONTACT_HEIGHT) & (speed < CONTACT_SPEED)
    total = pair.sum(dtype=torch.float64) * len(TOE_JOINTS)
    return torch.where(contact, speed, 0.0).sum(), contact.sum(dtype=torch.float64), total


def ground_sums(
    joints: torch.Tensor, mask: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Float64 scalars over a batch: valid frames whose lowest foot joint floats, that are
    in the floor, and all valid frames (see the module docstring)."""
    check_motions(joints, mask, 1.0, "floating")
    valid = mask.bool()
    lowest = joints[:, :, joint_indices(FOOT_JOINTS), 1].to(torch.float64).amin(-1)
    lowest = torch.where(valid, lowest, 0.0)
    floating = (valid & (lowest > FLOAT_HEIGHT)).sum(dtype=torch.float64)
    sunk = (valid & (lowest < -PENETRATION_DEPTH)).sum(dtype=torch.float64)
    return floating, sunk, valid.sum(dtype=torch.float64)


def _fraction(part: torch.Tensor, whole: torch.Tensor) -> torch.Tensor:
    nan = torch.tensor(math.nan, dtype=torch.float64, device=part.device)
    return torch.where(whole > 0, part / whole.clamp(min=1), nan)


class FootContact(Metric):
    """The skating ratio, foot sliding, contact, floating and penetration of motions,
    accumulated over batches (each with its own frame rate).

    The states are sums (of per-motion ratios, speeds and counts), sum-reduced, so the
    result under DDP is that of all ranks' motions together.
    """

    full_state_update = False
    STATES = (
        "ratio_sum",
        "motions",
        "speed",
        "contacts",
        "toe_pairs",
        "floating",
        "sunk",
        "frames",
    )

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        for name in self.STATES:
            self.add_state(name, default=torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, joints: torch.Tensor, mask: torch.Tensor, fps: float) -> None:
        """Joints (B, T, 24, 3) metres, y up, floor at 0; mask (B, T); fps their frame rate."""
        check_motions(joints, mask, fps, "foot contact")
        at20, mask20 = at_reference_rate(joints, mask, fps)
        ratios = _skating_ratios(at20, mask20)
        scored = ratios.isfinite()
        self.ratio_sum += ratios[scored].sum()
        self.motions += scored.sum(dtype=torch.float64)
        speed, contacts, pairs = _sliding_sums(at20, mask20)
        self.speed += speed
        self.contacts += contacts
        self.toe_pairs += pairs
        floating, sunk, frames = ground_sums(joints, mask)
        self.floating += floating
        self.sunk += sunk
        self.frames += frames

    def compute(self) -> dict[str, torch.Tensor]:
        """``skating_ratio``, ``foot_sliding_cm_s`` (NaN without contact),
        ``contact_fraction``, ``floating_fraction`` and ``penetration_fraction``."""
        return {
            "skating_ratio": _fraction(self.ratio_sum, self.motions),
            "foot_sliding_cm_s": 100.0 * _fraction(self.speed, self.contacts),
            "contact_fraction": _fraction(self.contacts, self.toe_pairs),
            "floating_fraction": _fraction(self.floating, self.frames),
            "penetration_fraction": _fraction(self.sunk, self.frames),
        }


def foot_contact(joints: torch.Tensor, mask: torch.Tensor, fps: float) -> dict[str, float]:
    """:class:`FootContact`'s figures of one batch of motions, as floats."""
    metric = FootContact()
    metric.update(joints, mask, fps)
    return {key: float(value) for key, value in metric.compute().items()}
