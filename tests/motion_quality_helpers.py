"""Real motion for the motion-quality measures' tests: a Bandai-Namco walk of the shared
sample, retargeted to SMPL (skipped where ../shared is absent)."""

from __future__ import annotations

from functools import cache

import pytest
import torch

from posegpt.body import axis_angle_to_matrix, forward_kinematics_matrix
from posegpt.body.transforms import resample_joints
from posegpt.data.bvh import read_bvh
from posegpt.data.retarget import Rig, retarget
from tests.conftest import ROOT, SHARED_DATA

CLIPS = SHARED_DATA / "bandai_namco_2" / "data"
WALK = "dataset-2_walk_normal_001.bvh"
# every walk of the sample: straight and turning, in its three styles
WALKS = tuple(
    f"dataset-2_{content}_{style}_001.bvh"
    for content in ("walk", "walk-turn-left", "walk-turn-right")
    for style in ("normal", "elderly", "active")
)


@cache
def _clip30(name: str) -> torch.Tensor:
    """Joints (T, 24, 3) of a shared clip at its own 30 fps."""
    path = CLIPS / name
    if not path.is_file():
        pytest.skip(f"the shared Bandai-Namco sample is absent ({path})")
    rig = Rig.from_file(ROOT / "conf" / "data" / "rig" / "bandai_namco.yaml")
    poses, trans = retarget(read_bvh(path), rig)
    rot = axis_angle_to_matrix(torch.from_numpy(poses).view(-1, 24, 3))
    return forward_kinematics_matrix(rot, torch.from_numpy(trans))


def real_walk(fps: float = 20.0) -> torch.Tensor:
    """Joints (1, T, 24, 3) of a real walk (metres, y up, floored) at ``fps``."""
    return resample_joints(_clip30(WALK), 30.0, fps)[None].clone()


def real_walks(fps: float = 20.0) -> tuple[torch.Tensor, torch.Tensor]:
    """Joints (9, T, 24, 3) of the sample's nine walks at ``fps`` (short ones padded with
    their last pose) and their mask (9, T)."""
    clips = [resample_joints(_clip30(name), 30.0, fps) for name in WALKS]
    frames = max(len(c) for c in clips)
    joints = torch.stack([torch.cat([c, c[-1:].expand(frames - len(c), -1, -1)]) for c in clips])
    mask = torch.arange(frames)[None] < torch.tensor([len(c) for c in clips])[:, None]
    return joints, mask


@cache
def _rotations30(name: str) -> tuple[torch.Tensor, torch.Tensor]:
    path = CLIPS / name
    if not path.is_file():
        pytest.skip(f"the shared Bandai-Namco sample is absent ({path})")
    rig = Rig.from_file(ROOT / "conf" / "data" / "rig" / "bandai_namco.yaml")
    poses, trans = retarget(read_bvh(path), rig)
    return axis_angle_to_matrix(torch.from_numpy(poses).view(-1, 24, 3)), torch.from_numpy(trans)


def real_walk_rotations() -> tuple[torch.Tensor, torch.Tensor]:
    """Local rotations (1, T, 24, 3, 3) and translation (1, T, 3) of the real walk, 30 fps."""
    rot, trans = _rotations30(WALK)
    return rot[None].clone(), trans[None].clone()
