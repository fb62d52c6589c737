"""Synthetic motions of several actions in a row, blended into each other.

Each action is one program of :mod:`posegpt.data.synthetic_motions`, generated a few frames
longer so that consecutive actions overlap; the next action is turned and moved so that its
root faces and stands where the previous one's does at their boundary, then the overlap is
blended (slerp of every joint's rotation, blended root steps, eased weights), and the
feet of the blended frames are put back on the floor. Nothing jumps at a boundary, and the
label of each frame is the action in force, switching at the blend's middle.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from posegpt.body.kinematics import forward_kinematics_matrix
from posegpt.body.rotations import axis_angle_to_matrix, matrix_to_axis_angle, yaw_matrix
from posegpt.body.skeleton import NUM_JOINTS
from posegpt.body.transforms import heading_angle, rotate_global
from posegpt.data.synthetic_motions import make_motion


def _lowest(rotmat: torch.Tensor, trans: torch.Tensor) -> torch.Tensor:
    """Height of the lowest joint of every frame."""
    return forward_kinematics_matrix(rotmat, trans)[..., 1].min(-1).values


def make_sequence(
    actions: Sequence[str],
    durations: Sequence[int],
    fps: float,
    blend_frames: int,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """One motion of ``actions`` in a row, ``durations`` frames each (every one at least
    ``blend_frames``), blended over ``blend_frames`` frames centred on each boundary:
    SMPL axis-angle poses (T, 72) and translation (T, 3), float32."""
    if len(actions) != len(durations) or not actions:
        raise ValueError("make_sequence: one duration per action, at least one action")
    if min(durations) < blend_frames or blend_frames < 1:
        raise ValueError(
            f"make_sequence: durations {list(durations)} must be at least {blend_frames} frames"
        )
    bounds = np.concatenate([[0], np.cumsum(durations)]).astype(int)
    total, half = int(bounds[-1]), blend_frames // 2
    rotmat = torch.zeros(total, NUM_JOINTS, 3, 3, dtype=torch.float64)
    trans = torch.zeros(total, 3, dtype=torch.float64)
    prev = None  # (rotations, translation, first frame) of the previous action
    for k, action in enumerate(actions):
        lo = int(bounds[k]) - half if k else 0
        hi = int(bounds[k + 1]) + blend_frames - half if k < len(actions) - 1 else total
        aa, tr = make_motion(action, hi - lo, fps, rng)
        rot = axis_angle_to_matrix(torch.from_numpy(aa).double().view(-1, NUM_JOINTS, 3))
        tr = torch.from_numpy(tr).double()
        if prev is None:
            rotmat[lo:hi], trans[lo:hi] = rot, tr
        else:
            rot, tr = _aligned(rot, tr, prev, int(bounds[k]) - lo, int(bounds[k]))
            window = slice(lo, lo + blend_frames)
            rotmat[window], trans[window] = _blend(
                prev[0][lo - prev[2] : lo - prev[2] + blend_frames],
                prev[1][lo - prev[2] : lo - prev[2] + blend_frames],
                rot[:blend_frames],
                tr[:blend_frames],
            )
            shift = trans[lo + blend_frames - 1] - tr[blend_frames - 1]
            shift[1] = 0.0  # the next action goes on from where the blend ends
            tr = tr + shift
            rotmat[lo + blend_frames : hi] = rot[blend_frames:]
            trans[lo + blend_frames : hi] = tr[blend_frames:]
        prev = (rot, tr, lo)
    aa = matrix_to_axis_angle(rotmat).reshape(total, -1)
    return aa.numpy().astype(np.float32), trans.numpy().astype(np.float32)


def _aligned(
    rot: torch.Tensor,
    trans: torch.Tensor,
    prev: tuple[torch.Tensor, torch.Tensor, int],
    local: int,
    frame: int,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The next action turned about +y and moved on the ground so that, at ``frame`` (its
    own frame ``local``), its root faces and stands where the previous action's does."""
    prev_rot, prev_trans, prev_lo = prev
    at = frame - prev_lo
    turn = heading_angle(prev_rot[at, 0]) - heading_angle(rot[local, 0])
    rot, trans = rotate_global(rot, trans, yaw_matrix(turn))
    shift = prev_trans[at] - trans[local]
    shift[1] = 0.0
    return rot, trans + shift


def _blend(
    rot_a: torch.Tensor, trans_a: torch.Tensor, rot_b: torch.Tensor, trans_b: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Frames going from motion a to motion b with eased weights, on the floor as both are;
    on the ground the root moves by the blend of both motions' steps, so its speed goes
    from a's to b's."""
    n = rot_a.shape[0]
    w = 0.5 - 0.5 * torch.cos(torch.pi * (torch.arange(n, dtype=torch.float64) + 0.5) / n)
    relative = matrix_to_axis_angle(rot_a.transpose(-1, -2) @ rot_b)
    rot = rot_a @ axis_angle_to_matrix(relative * w[:, None, None])
    trans = trans_a * (1 - w[:, None]) + trans_b * w[:, None]
    steps = (
        torch.diff(trans_a, dim=0) * (1 - w[1:, None]) + torch.diff(trans_b, dim=0) * w[1:, None]
    )
    ground = torch.cat([trans_a[:1], trans_a[:1] + torch.cumsum(steps, 0)])
    trans[:, [0, 2]] = ground[:, [0, 2]]
    floor = _lowest(rot_a, trans_a) * (1 - w) + _lowest(rot_b, trans_b) * w
    trans[:, 1] += floor - _lowest(rot, trans)
    return rot, trans
