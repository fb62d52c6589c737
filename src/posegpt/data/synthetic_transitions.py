"""Synthetic motions of several actions in a row, blended into each other.

Each action is one program of :mod:`posegpt.data.synthetic_motions`, generated a few frames
longer so that consecutive actions overlap, and joined to the motion so far by
:func:`posegpt.data.transitions.join`: turned and moved so that its root faces and stands
where the previous one's does at their boundary, the overlap blended (slerp of every
joint's rotation, blended root steps, eased weights) and put back on the floor. Nothing
jumps at a boundary, and the label of each frame is the action in force, switching at the
blend's middle.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from posegpt.body.rotations import axis_angle_to_matrix, matrix_to_axis_angle
from posegpt.body.skeleton import NUM_JOINTS
from posegpt.data.synthetic_motions import make_motion
from posegpt.data.transitions import join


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
    rotmat = trans = None
    for k, action in enumerate(actions):
        lo = int(bounds[k]) - half if k else 0
        hi = int(bounds[k + 1]) + blend_frames - half if k < len(actions) - 1 else total
        aa, tr = make_motion(action, hi - lo, fps, rng)
        rot = axis_angle_to_matrix(torch.from_numpy(aa).double().view(-1, NUM_JOINTS, 3))
        tr = torch.from_numpy(tr).double()
        if rotmat is None:
            rotmat, trans = rot, tr
        else:
            rotmat, trans = join(rotmat, trans, rot, tr, blend_frames)
    aa = matrix_to_axis_angle(rotmat).reshape(total, -1)
    return aa.numpy().astype(np.float32), trans.numpy().astype(np.float32)
