"""Two motions joined into one: the second turned and moved onto the first, then blended.

The second motion is turned about +y and moved on the ground so that, at the blend's middle
frame, its root faces and stands where the first's does; the first's last ``blend_frames``
frames and the second's first ones are blended (slerp of every joint's rotation with eased
weights, the root moving by the blend of both motions' steps, so its speed goes from one
motion's to the other's, and the blended frames put on the floor as both motions are); the
second's frames after the blend go on from where the blend ends. Nothing jumps at the join:
each blended frame lies between the two motions' poses, each root step between their steps.

The synthetic sequences (:mod:`posegpt.data.synthetic_transitions`) are folds of this join,
and the datamodule's transition augmentation (``data.augment.transition_prob``) joins a crop
of one clip to a crop of a clip of another action, so that any dataset of single-action
clips teaches the prior to go from one action to the next.
"""

from __future__ import annotations

import torch

from posegpt.body.kinematics import forward_kinematics_matrix
from posegpt.body.rotations import axis_angle_to_matrix, matrix_to_axis_angle, yaw_matrix
from posegpt.body.transforms import heading_angle, rotate_global


def _lowest(rotmat: torch.Tensor, trans: torch.Tensor) -> torch.Tensor:
    """Height of the lowest joint of every frame."""
    return forward_kinematics_matrix(rotmat, trans)[..., 1].amin(-1)


def align(
    rot: torch.Tensor,
    trans: torch.Tensor,
    ref_rot: torch.Tensor,
    ref_trans: torch.Tensor,
    frame: int,
    ref_frame: int,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(rot, trans)`` turned about +y and moved on the ground so that, at its own
    ``frame``, its root faces and stands where the reference's does at ``ref_frame``."""
    turn = heading_angle(ref_rot[ref_frame, 0]) - heading_angle(rot[frame, 0])
    rot, trans = rotate_global(rot, trans, yaw_matrix(turn))
    shift = ref_trans[ref_frame] - trans[frame]
    shift[1] = 0.0
    return rot, trans + shift


def blend(
    rot_a: torch.Tensor, trans_a: torch.Tensor, rot_b: torch.Tensor, trans_b: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Frames going from motion a to motion b (the same number of frames) with eased
    weights, on the floor as both are; on the ground the root moves by the blend of both
    motions' steps, so its speed goes from a's to b's."""
    n = rot_a.shape[0]
    w = 0.5 - 0.5 * torch.cos(
        torch.pi * (torch.arange(n, dtype=trans_a.dtype, device=trans_a.device) + 0.5) / n
    )
    relative = matrix_to_axis_angle(rot_a.transpose(-1, -2) @ rot_b)
    rot = rot_a @ axis_angle_to_matrix(relative * w[:, None, None])
    trans = trans_a * (1 - w[:, None]) + trans_b * w[:, None]
    steps = (
        torch.diff(trans_a, dim=0) * (1 - w[1:, None]) + torch.diff(trans_b, dim=0) * w[1:, None]
    )
    ground = torch.cat([trans_a[:1], trans_a[:1] + torch.cumsum(steps, 0)])
    trans[:, [0, 2]] = ground[:, [0, 2]]
    floor_a, floor_b = _lowest(torch.cat([rot_a, rot_b]), torch.cat([trans_a, trans_b])).split(n)
    floor = floor_a * (1 - w) + floor_b * w
    trans[:, 1] += floor - _lowest(rot, trans)
    return rot, trans


def switch_frame(first_frames: int, blend_frames: int) -> int:
    """The first frame of the second motion's label in a join: the blend's middle."""
    return first_frames - blend_frames + blend_frames // 2


def join(
    rot_a: torch.Tensor,
    trans_a: torch.Tensor,
    rot_b: torch.Tensor,
    trans_b: torch.Tensor,
    blend_frames: int,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Motion a (rotations (Ta, J, 3, 3), translation (Ta, 3)) followed by motion b,
    their ``blend_frames`` overlapping frames blended: Ta + Tb - blend_frames frames.
    Both motions must be at least ``blend_frames`` long; a's label holds until
    :func:`switch_frame`, b's from there."""
    first, second = rot_a.shape[0], rot_b.shape[0]
    if not 1 <= blend_frames <= min(first, second):
        raise ValueError(
            f"join: blend_frames={blend_frames} must be at least 1 and at most both motions' "
            f"lengths ({first}, {second})"
        )
    lo, half = first - blend_frames, blend_frames // 2
    rot_b, trans_b = align(rot_b, trans_b, rot_a, trans_a, half, lo + half)
    mixed_rot, mixed_trans = blend(
        rot_a[lo:], trans_a[lo:], rot_b[:blend_frames], trans_b[:blend_frames]
    )
    shift = mixed_trans[-1] - trans_b[blend_frames - 1]
    shift[1] = 0.0  # b goes on from where the blend ends
    rot = torch.cat([rot_a[:lo], mixed_rot, rot_b[blend_frames:]])
    trans = torch.cat([trans_a[:lo], mixed_trans, trans_b[blend_frames:] + shift])
    return rot, trans
