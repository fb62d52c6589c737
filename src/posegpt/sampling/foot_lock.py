"""Foot locking: planted feet pinned where they stand, the legs solved by two-bone IK.

A clean-up after generation, as the field's tool-kits ship it (MoMask's ``remove_fs``,
the foot-contact IK of animation packages), and kept apart from the model's own figures:

1. contacts: a toe (SMPL joints 10, 11) is planted at frame t when it is under
   ``height`` (5 cm, the contact height of :mod:`posegpt.metrics.foot_skating`) above the
   floor and its horizontal speed into t is under ``speed`` (2.5 m/s: a generated foot
   that skates at 0.5-2.5 m/s while down is what locking is for; a real walk's swinging
   toe is low for a frame or two at most. Measured: the Bandai prior's skating ratio goes
   from 1.60x the real clips' to 0.80x, at 1.5 m/s to 1.16x; a real walk's from 0.19 to
   0.14, its acceleration up 9%); gaps of one frame are closed and stretches shorter than
   ``min_frames`` dropped;
2. pins: each stretch holds its toe at the stretch's mean horizontal position (the least
   total displacement), its height as generated; over ``blend`` frames before and after a
   stretch the offset to the pin fades in and out (smoothstep), so a foot never jumps;
3. IK: the ankle moves by the toe's offset; hip and knee are re-posed so that the thigh
   and shin (their lengths fixed by the skeleton) reach it, with the knee kept in the
   plane of its current bend (the minimal rotations that do so); the ankle keeps its world
   orientation, so the toe follows the ankle exactly. Nothing else of the body changes.

Targets out of the leg's reach are clamped to it (the foot stops short). ``fixed`` first
frames (observed frames a motion continues) never change: a planted stretch that began in
them holds its toe where the last of them left it.
"""

from __future__ import annotations

import torch

from posegpt.body.kinematics import forward_kinematics_matrix, world_rotations
from posegpt.body.rotations import axis_angle_to_matrix
from posegpt.body.skeleton import smpl_skeleton
from posegpt.data.segments import frame_segments

LEGS = (
    ("left_hip", "left_knee", "left_ankle", "left_foot"),
    ("right_hip", "right_knee", "right_ankle", "right_foot"),
)
CONTACT_HEIGHT = 0.05
CONTACT_SPEED = 2.5
MIN_FRAMES = 2
BLEND = 3
REACH = 0.999  # of the leg's full length: a straight knee has no defined bend


def swing(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """The minimal rotations (..., 3, 3) taking directions a onto b (..., 3): about a x b
    by the angle between them (opposite directions: by pi about an axis orthogonal to a)."""
    a = a / a.norm(dim=-1, keepdim=True).clamp(min=1e-12)
    b = b / b.norm(dim=-1, keepdim=True).clamp(min=1e-12)
    axis = torch.cross(a, b, dim=-1)
    sin, cos = axis.norm(dim=-1, keepdim=True), (a * b).sum(-1, keepdim=True)
    x, y = a.new_tensor([1.0, 0.0, 0.0]), a.new_tensor([0.0, 1.0, 0.0])
    across = torch.cross(a, torch.where(a[..., :1].abs() < 0.9, x, y), dim=-1)
    axis = torch.where(
        sin > 1e-9, axis / sin.clamp(min=1e-12), across / across.norm(dim=-1, keepdim=True)
    )
    return axis_angle_to_matrix(axis * torch.atan2(sin, cos))


def planted_runs(planted: torch.Tensor) -> list[tuple[int, int]]:
    """The frames [start, end) of each run of planted frames (T,)."""
    return [(s.start, s.end) for s in frame_segments(planted.cpu().numpy()) if s.label]


def contact_stretches(
    toe: torch.Tensor, fps: float, height: float, speed: float, min_frames: int
) -> torch.Tensor:
    """Planted frames (T,) of one toe's path (T, 3) (see the module docstring)."""
    moved = torch.zeros_like(toe[:, 0])
    moved[1:] = (toe[1:, [0, 2]] - toe[:-1, [0, 2]]).norm(dim=-1) * fps
    if len(moved) > 1:
        moved[0] = moved[1]
    planted = (toe[:, 1] < height) & (moved < speed)
    gaps = ~planted[1:-1] & planted[:-2] & planted[2:]  # one-frame gaps closed
    planted[1:-1] |= gaps
    out = torch.zeros_like(planted)
    for start, end in planted_runs(planted):
        if end - start >= min_frames:
            out[start:end] = True
    return out


def pin_offsets(
    toe: torch.Tensor, planted: torch.Tensor, blend: int, fixed: int = 0
) -> torch.Tensor:
    """Horizontal offsets (T, 3) that hold a toe (T, 3) at each planted stretch's mean
    position (at its position in frame ``fixed - 1`` for a stretch that began in the first
    ``fixed`` frames, which keep offset 0), faded in and out over ``blend`` frames around it."""
    n = len(toe)
    offset = torch.zeros_like(toe)
    weight = torch.zeros(n, dtype=toe.dtype, device=toe.device)
    for t, end in planted_runs(planted):
        pin = toe[fixed - 1] if t < fixed else toe[t:end].mean(0)
        offset[t:end, [0, 2]] = pin[[0, 2]] - toe[t:end, [0, 2]]
        weight[t:end] = 1.0
        for k in range(1, blend + 1):
            w = 1.0 - k / (blend + 1)
            w = w * w * (3 - 2 * w)  # smoothstep
            for f, edge in ((t - k, t), (end - 1 + k, end - 1)):
                if fixed <= f < n and not planted[f] and w > weight[f]:
                    offset[f, [0, 2]] = offset[edge, [0, 2]] * w
                    weight[f] = w
    offset[:fixed] = 0.0
    return offset


def two_bone_ik(
    world: torch.Tensor, joints: torch.Tensor, leg: tuple[int, int, int], target: torch.Tensor
) -> torch.Tensor:
    """World rotations (T, 24, 3, 3) with hip and knee of ``leg`` (hip, knee, ankle
    indices) turned so the ankle reaches ``target`` (T, 3) (clamped to the leg's reach);
    the ankle keeps its world rotation."""
    hip, knee, ankle = leg
    h, k, a = joints[:, hip], joints[:, knee], joints[:, ankle]
    l1 = (k - h).norm(dim=-1, keepdim=True)
    l2 = (a - k).norm(dim=-1, keepdim=True)
    to_target = target - h
    d = to_target.norm(dim=-1, keepdim=True).clamp(
        min=(l1 - l2).abs() + 1e-6, max=REACH * (l1 + l2)
    )
    u = to_target / to_target.norm(dim=-1, keepdim=True).clamp(min=1e-12)
    side = (k - h) - u * ((k - h) * u).sum(-1, keepdim=True)  # where the knee points now
    bend = torch.cross(k - h, a - k, dim=-1)
    fallback = torch.cross(bend, u, dim=-1)
    side = torch.where(side.norm(dim=-1, keepdim=True) > 1e-6, side, fallback)
    v = side / side.norm(dim=-1, keepdim=True).clamp(min=1e-12)
    cos_a = ((l1**2 + d**2 - l2**2) / (2 * l1 * d)).clamp(-1.0, 1.0)
    new_k = h + l1 * (cos_a * u + (1 - cos_a**2).clamp(min=0).sqrt() * v)
    new_a = h + u * d
    thigh = swing(k - h, new_k - h)
    moved_a = new_k + (thigh @ (a - k)[..., None])[..., 0]
    shin = swing(moved_a - new_k, new_a - new_k)
    out = world.clone()
    out[:, hip] = thigh @ world[:, hip]
    out[:, knee] = shin @ thigh @ world[:, knee]
    return out


def foot_lock(
    rotmat: torch.Tensor,
    trans: torch.Tensor,
    fps: float,
    *,
    height: float = CONTACT_HEIGHT,
    speed: float = CONTACT_SPEED,
    min_frames: int = MIN_FRAMES,
    blend: int = BLEND,
    fixed: int = 0,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Motions (B, T, 24, 3, 3) local rotations and (B, T, 3) translation with planted feet
    pinned (see the module docstring); returns new rotations and the same translation.
    Only the hips', knees' and ankles' local rotations change, and not in the first
    ``fixed`` frames. Computed on the CPU in float64 (its loops are per frame)."""
    skeleton = smpl_skeleton()
    dtype, device = rotmat.dtype, rotmat.device
    rot = rotmat.detach().to("cpu", torch.float64)
    joints = forward_kinematics_matrix(rot, trans.detach().to("cpu", torch.float64))
    out = rot.clone()
    parents = skeleton.parents
    for b in range(rot.shape[0]):
        world = world_rotations(rot[b])
        locked = world.clone()
        for names in LEGS:
            hip, knee, ankle, toe = (skeleton.index(n) for n in names)
            planted = contact_stretches(joints[b, :, toe], fps, height, speed, min_frames)
            if not planted.any():
                continue
            offset = pin_offsets(joints[b, :, toe], planted, blend, fixed)
            target = joints[b, :, ankle] + offset
            solved = two_bone_ik(locked, joints[b], (hip, knee, ankle), target)
            locked[:, hip], locked[:, knee] = solved[:, hip], solved[:, knee]
            for j in (hip, knee, ankle):
                out[b, :, j] = locked[:, parents[j]].transpose(-1, -2) @ locked[:, j]
    out[:, :fixed] = rot[:, :fixed]  # the IK of a zero offset is exact only to rounding
    return out.to(device, dtype), trans
