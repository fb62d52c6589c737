"""Whole-motion transforms: global rotation, canonicalisation, y-up, mirroring, resampling.

A motion here is ``rotmat`` (T, J, 3, 3) local rotations (joint 0 the global root
orientation) with ``trans`` (T, 3), in the SMPL convention of
:func:`posegpt.body.kinematics.forward_kinematics_matrix`. Because the root rotates about
its rest position ``j0``, rotating the whole body by G about the world origin maps
``trans`` to ``G (trans + j0) - j0``, not to ``G trans``; every helper here gets that right.
The ``*_joints`` helpers do the same for motions known only by joint positions (T, 24, 3)
(the Action2Motion HumanAct12 files).
"""

from __future__ import annotations

import math

import torch

from posegpt.body.rotations import (
    axis_angle_to_quat,
    quat_slerp,
    quat_to_axis_angle,
    yaw_matrix,
)
from posegpt.body.skeleton import Skeleton, smpl_skeleton


def _root_rest(skeleton: Skeleton | None, like: torch.Tensor) -> torch.Tensor:
    skeleton = skeleton or smpl_skeleton()
    return skeleton.offsets[0].to(device=like.device, dtype=like.dtype)


def rotate_global(
    rotmat: torch.Tensor, trans: torch.Tensor, rot: torch.Tensor, skeleton: Skeleton | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Rotate a whole motion by ``rot`` (3, 3) or (T, 3, 3) about the world origin."""
    j0 = _root_rest(skeleton, trans)
    rotmat = rotmat.clone()
    rotmat[..., 0, :, :] = rot @ rotmat[..., 0, :, :]
    trans = (rot @ (trans + j0).unsqueeze(-1)).squeeze(-1) - j0
    return rotmat, trans


def heading_angle(root_rotmat: torch.Tensor) -> torch.Tensor:
    """Yaw (radians) of the body's forward axis (local +z) in the ground plane; 0 faces +z."""
    forward = root_rotmat[..., :, 2]
    return torch.atan2(forward[..., 0], forward[..., 2])


def zup_to_yup(
    rotmat: torch.Tensor, trans: torch.Tensor, skeleton: Skeleton | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Turn a z-up motion (AMASS) into our y-up frame: a -90 degree rotation about x."""
    rot = torch.tensor(
        [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]], dtype=trans.dtype, device=trans.device
    )
    return rotate_global(rotmat, trans, rot, skeleton)


def canonical_frame(
    rotmat: torch.Tensor, trans: torch.Tensor, skeleton: Skeleton | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """The yaw rotation (..., 3, 3) and ground shift (..., 3) that :func:`canonicalize`
    applies to a motion rotmat (..., T, J, 3, 3), trans (..., T, 3): the canonical motion
    is ``rotate_global(motion, rot)`` with ``shift`` subtracted from its translation."""
    rot = yaw_matrix(-heading_angle(rotmat[..., 0, 0, :, :]))
    root0 = (rot @ (trans[..., 0, :] + _root_rest(skeleton, trans)).unsqueeze(-1)).squeeze(-1)
    shift = root0 * torch.tensor([1.0, 0.0, 1.0], dtype=trans.dtype, device=trans.device)
    return rot, shift


def canonicalize(
    rotmat: torch.Tensor, trans: torch.Tensor, skeleton: Skeleton | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """First frame facing +z with its root above the origin (height kept, so the floor stays).

    rotmat (T, J, 3, 3), trans (T, 3).
    """
    rot, shift = canonical_frame(rotmat, trans, skeleton)
    rotmat, trans = rotate_global(rotmat, trans, rot, skeleton)
    return rotmat, trans - shift


def uncanonicalize(
    rotmat: torch.Tensor,
    trans: torch.Tensor,
    rot: torch.Tensor,
    shift: torch.Tensor,
    skeleton: Skeleton | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Undo :func:`canonicalize` with the frame (rot, shift) of :func:`canonical_frame`:
    puts a motion generated in the canonical frame back where the original motion was.
    rotmat (..., T, J, 3, 3), trans (..., T, 3), rot (..., 3, 3), shift (..., 3)."""
    back = rot.transpose(-1, -2)[..., None, :, :]
    return rotate_global(rotmat, trans + shift[..., None, :], back, skeleton)


def root_to_origin(joints: torch.Tensor) -> torch.Tensor:
    """Joints (..., T, J, 3) moved so the root of the first frame is at the origin."""
    return joints - joints[..., :1, :1, :]


def mirror(
    aa: torch.Tensor, trans: torch.Tensor, skeleton: Skeleton | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Reflect a motion through the x = 0 plane, swapping left and right joints.

    aa (T, J, 3) axis-angle, trans (T, 3). A reflection M = diag(-1, 1, 1) conjugates a
    rotation with axis (x, y, z) into one with axis (x, -y, -z) and the same angle.
    """
    skeleton = skeleton or smpl_skeleton()
    flip = torch.tensor([1.0, -1.0, -1.0], dtype=aa.dtype, device=aa.device)
    aa = aa[..., skeleton.mirror_permutation(), :] * flip
    j0 = _root_rest(skeleton, trans)
    pelvis = trans + j0
    pelvis = torch.cat([-pelvis[..., :1], pelvis[..., 1:]], dim=-1)
    return aa, pelvis - j0


def _nothing_to_resample(num_frames: int, src_fps: float, dst_fps: float) -> bool:
    if src_fps <= 0 or dst_fps <= 0:
        raise ValueError(f"resample: frame rates must be positive, got {src_fps} -> {dst_fps}")
    return num_frames == 0 or math.isclose(src_fps, dst_fps)


def _resample_index(
    num_frames: int, src_fps: float, dst_fps: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """For each output frame: the source frames before and after it and the fraction between."""
    new_len = math.floor((num_frames - 1) * dst_fps / src_fps + 1e-9) + 1
    pos = torch.arange(new_len, dtype=torch.float64) * (src_fps / dst_fps)
    lo = pos.floor().long().clamp(max=num_frames - 1)
    hi = (lo + 1).clamp(max=num_frames - 1)
    return lo, hi, pos - lo


def resample(
    aa: torch.Tensor, trans: torch.Tensor, src_fps: float, dst_fps: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Resample a motion to another frame rate: slerp on rotations, linear on translation.

    aa (T, J, 3), trans (T, 3). The output covers the same duration, starting at frame 0:
    ``floor((T - 1) * dst / src) + 1`` frames.
    """
    if _nothing_to_resample(aa.shape[0], src_fps, dst_fps):
        return aa, trans
    lo, hi, frac = _resample_index(aa.shape[0], src_fps, dst_fps)
    frac = frac.to(aa.dtype)
    quat = axis_angle_to_quat(aa)
    t = frac[:, None].expand(len(lo), aa.shape[1])
    new_aa = quat_to_axis_angle(quat_slerp(quat[lo], quat[hi], t))
    f = frac[:, None]
    new_trans = trans[lo] * (1 - f) + trans[hi] * f
    return new_aa, new_trans


def joints_heading(joints: torch.Tensor, skeleton: Skeleton | None = None) -> torch.Tensor:
    """Yaw (radians) a pose (..., 24, 3) faces, from its hips and shoulders; 0 faces +z.

    The body's left is +x when it faces +z (y-up), so forward = across x up with
    across = (left - right) hips plus shoulders.
    """
    skeleton = skeleton or smpl_skeleton()
    left = [skeleton.index("left_hip"), skeleton.index("left_shoulder")]
    right = [skeleton.index("right_hip"), skeleton.index("right_shoulder")]
    across = (joints[..., left, :] - joints[..., right, :]).sum(-2)
    # forward = across x (0, 1, 0) = (-across_z, 0, across_x)
    return torch.atan2(-across[..., 2], across[..., 0])


def rotate_joints(joints: torch.Tensor, rot: torch.Tensor) -> torch.Tensor:
    """Joint positions (..., J, 3) rotated by ``rot`` (3, 3) about the world origin."""
    return joints @ rot.transpose(-1, -2)


def canonicalize_joints(joints: torch.Tensor, skeleton: Skeleton | None = None) -> torch.Tensor:
    """Joints (T, J, 3) turned so the first frame faces +z with its root above the origin.

    The counterpart of :func:`canonicalize` for motions without rotations; height is kept.
    """
    yaw = joints_heading(joints[0], skeleton)
    joints = rotate_joints(joints, yaw_matrix(-yaw))
    root0 = joints[0, 0]
    return joints - torch.stack([root0[0], torch.zeros_like(root0[1]), root0[2]])


def mirror_joints(joints: torch.Tensor, skeleton: Skeleton | None = None) -> torch.Tensor:
    """Joints (..., J, 3) reflected through x = 0 with left and right swapped."""
    skeleton = skeleton or smpl_skeleton()
    flip = torch.tensor([-1.0, 1.0, 1.0], dtype=joints.dtype, device=joints.device)
    return joints[..., skeleton.mirror_permutation(), :] * flip


def resample_joints(joints: torch.Tensor, src_fps: float, dst_fps: float) -> torch.Tensor:
    """Joint positions (T, J, 3) linearly resampled to another frame rate (as :func:`resample`)."""
    if _nothing_to_resample(joints.shape[0], src_fps, dst_fps):
        return joints
    lo, hi, frac = _resample_index(joints.shape[0], src_fps, dst_fps)
    frac = frac.to(joints.dtype)[:, None, None]
    return joints[lo] * (1 - frac) + joints[hi] * frac
