"""Rotation conversions between axis-angle, rotation matrices, unit quaternions and 6D.

The 6D form is the first two columns of the rotation matrix, ``R[..., :, :2]``, flattened
row-major: ``(R00, R01, R10, R11, R20, R21)``. Reshaped to ``(..., 3, 2)`` it is exactly
the input of :func:`roma.special_gramschmidt`, which maps any 6D vector back to a rotation
(:func:`rot6d_to_matrix` computes the same, faster).
Quaternions follow roma's ``(x, y, z, w)`` convention.
"""

from __future__ import annotations

import roma
import torch


def axis_angle_to_matrix(aa: torch.Tensor) -> torch.Tensor:
    """(..., 3) axis-angle -> (..., 3, 3) rotation matrices."""
    return roma.rotvec_to_rotmat(aa)


def matrix_to_axis_angle(rotmat: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotation matrices -> (..., 3) axis-angle (angle in [0, pi])."""
    return roma.rotmat_to_rotvec(rotmat)


def matrix_to_rot6d(rotmat: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 6): the first two columns, flattened row-major."""
    return rotmat[..., :, :2].reshape(*rotmat.shape[:-2], 6)


def rot6d_to_matrix(rot6d: torch.Tensor) -> torch.Tensor:
    """(..., 6) -> (..., 3, 3) by Gram-Schmidt: a rotation for any 6D input whose two
    columns are neither zero nor parallel (degenerate ones give zero columns, not NaN).

    :func:`roma.special_gramschmidt` of the (..., 3, 2) reshape, written with sums over
    the strided columns instead of vector norms, which is faster on the
    CPU (the VQ converts every frame of every clip at every step).
    """
    first, second = rot6d[..., 0::2], rot6d[..., 1::2]  # the two columns
    tiny = torch.finfo(rot6d.dtype).tiny
    x = first * torch.rsqrt((first * first).sum(-1, keepdim=True).clamp_min(tiny))
    y = second - (x * second).sum(-1, keepdim=True) * x
    y = y * torch.rsqrt((y * y).sum(-1, keepdim=True).clamp_min(tiny))
    return torch.stack([x, y, torch.linalg.cross(x, y, dim=-1)], -1)


def axis_angle_to_rot6d(aa: torch.Tensor) -> torch.Tensor:
    """(..., 3) axis-angle -> (..., 6)."""
    return matrix_to_rot6d(axis_angle_to_matrix(aa))


def rot6d_to_axis_angle(rot6d: torch.Tensor) -> torch.Tensor:
    """(..., 6) -> (..., 3) axis-angle."""
    return matrix_to_axis_angle(rot6d_to_matrix(rot6d))


def axis_angle_to_quat(aa: torch.Tensor) -> torch.Tensor:
    """(..., 3) axis-angle -> (..., 4) unit quaternions (x, y, z, w)."""
    return roma.rotvec_to_unitquat(aa)


def quat_to_axis_angle(quat: torch.Tensor) -> torch.Tensor:
    """(..., 4) unit quaternions (x, y, z, w) -> (..., 3) axis-angle."""
    return roma.unitquat_to_rotvec(quat)


def quat_slerp(q0: torch.Tensor, q1: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Spherical interpolation along the shortest arc with a per-element fraction.

    q0, q1: (..., 4) unit quaternions; t: (...) fractions in [0, 1], broadcastable.
    Unlike roma's slerp (one list of steps for all inputs) every element gets its own t,
    which is what resampling a sequence to another frame rate needs.
    """
    t = t.unsqueeze(-1)
    dot = (q0 * q1).sum(-1, keepdim=True)
    q1 = torch.where(dot < 0, -q1, q1)
    dot = dot.abs().clamp(max=1.0)
    theta = torch.acos(dot)
    sin_theta = torch.sin(theta)
    small = sin_theta < 1e-6
    safe = torch.where(small, torch.ones_like(sin_theta), sin_theta)
    w0 = torch.where(small, 1.0 - t, torch.sin((1.0 - t) * theta) / safe)
    w1 = torch.where(small, t, torch.sin(t * theta) / safe)
    out = w0 * q0 + w1 * q1
    return out / out.norm(dim=-1, keepdim=True)


def yaw_matrix(angle: torch.Tensor) -> torch.Tensor:
    """(...) angles in radians -> (..., 3, 3) rotations about the vertical (+y) axis."""
    c, s = torch.cos(angle), torch.sin(angle)
    zero, one = torch.zeros_like(angle), torch.ones_like(angle)
    rows = [
        torch.stack([c, zero, s], -1),
        torch.stack([zero, one, zero], -1),
        torch.stack([-s, zero, c], -1),
    ]
    return torch.stack(rows, -2)
