"""Forward kinematics on the SMPL skeleton."""

from __future__ import annotations

import torch

from posegpt.body.rotations import rot6d_to_matrix
from posegpt.body.skeleton import Skeleton, smpl_skeleton


def forward_kinematics_matrix(
    rotmat: torch.Tensor, trans: torch.Tensor, skeleton: Skeleton | None = None
) -> torch.Tensor:
    """Joint positions from local rotation matrices.

    rotmat: (..., J, 3, 3) local (parent-relative) rotations, joint 0 the global root
    orientation; trans: (..., 3) root translation. SMPL convention: the root rotates about
    its own rest position and ``trans`` is added to every joint, so identity rotations and
    zero translation give the rest joints. Returns (..., J, 3).
    """
    skeleton = skeleton or smpl_skeleton()
    if rotmat.shape[-3:] != (skeleton.num_joints, 3, 3):
        raise ValueError(
            f"forward_kinematics: expected (..., {skeleton.num_joints}, 3, 3) rotations, got {tuple(rotmat.shape)}"
        )
    if trans.shape[-1] != 3 or trans.shape[:-1] != rotmat.shape[:-3]:
        raise ValueError(
            f"forward_kinematics: trans {tuple(trans.shape)} does not match rotations {tuple(rotmat.shape)}"
        )
    offsets = skeleton.offsets.to(device=rotmat.device, dtype=rotmat.dtype)
    glob_rot = world_rotations(rotmat, skeleton)
    joints = [offsets[0] + trans]
    for j in range(1, skeleton.num_joints):
        p = skeleton.parents[j]
        joints.append(joints[p] + (glob_rot[..., p, :, :] @ offsets[j].unsqueeze(-1)).squeeze(-1))
    return torch.stack(joints, dim=-2)


def world_rotations(rotmat: torch.Tensor, skeleton: Skeleton | None = None) -> torch.Tensor:
    """Local (parent-relative) rotations (..., J, 3, 3) -> world rotations (..., J, 3, 3)."""
    skeleton = skeleton or smpl_skeleton()
    world = [rotmat[..., 0, :, :]]
    for j in range(1, skeleton.num_joints):
        world.append(world[skeleton.parents[j]] @ rotmat[..., j, :, :])
    return torch.stack(world, dim=-3)


def forward_kinematics(
    rot6d: torch.Tensor, trans: torch.Tensor, skeleton: Skeleton | None = None
) -> torch.Tensor:
    """rot6d (..., 24, 6) local rotations, trans (..., 3) -> joints (..., 24, 3); differentiable."""
    return forward_kinematics_matrix(rot6d_to_matrix(rot6d), trans, skeleton)
