"""BVH export of SMPL motions (Blender, MotionBuilder and most animation tools import it).

The hierarchy is the SMPL skeleton: the pelvis is the root, with 6 channels (position,
then rotation), every other joint has 3 rotation channels, and each leaf (head, hands,
feet) ends with an End Site that continues its last bone. Offsets are the SMPL neutral
rest offsets (y-up, metres times ``scale``), so the rest pose of the file is the SMPL
rest pose and a joint's channels are its local SMPL rotation as Euler angles in degrees,
``Zrotation Xrotation Yrotation``: R = Rz(z) Rx(x) Ry(y) (intrinsic ZXY, the common BVH
order). The root's OFFSET is zero and its position channels are the absolute pelvis
position, which every importer reads the same way.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import roma
import torch

from posegpt.body.skeleton import Skeleton, smpl_skeleton

ROTATION_CHANNELS = "Zrotation Xrotation Yrotation"
EULER_ORDER = "ZXY"  # roma: upper case is intrinsic, R = Rz @ Rx @ Ry


def _children(parents: Sequence[int]) -> dict[int, list[int]]:
    children: dict[int, list[int]] = {j: [] for j in range(len(parents))}
    for j, p in enumerate(parents):
        if p >= 0:
            children[p].append(j)
    return children


def depth_first(skeleton: Skeleton) -> list[int]:
    """Joint indices in the order a BVH file lists them (children by index)."""
    children = _children(skeleton.parents)
    order, stack = [], [skeleton.parents.index(-1)]
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(children[j]))
    return order


def hierarchy_text(
    names: Sequence[str],
    parents: Sequence[int],
    offsets: np.ndarray,
    channels: Sequence[Sequence[str]],
    end_sites: Mapping[int, np.ndarray],
) -> str:
    """The HIERARCHY section of a skeleton: joint ``j`` named ``names[j]``, under
    ``parents[j]`` (-1: the root), at ``offsets[j]`` with ``channels[j]``, and an End
    Site at ``end_sites[j]`` where given; joints depth-first, children by index."""
    children = _children(parents)
    lines = ["HIERARCHY"]

    def fmt(v: np.ndarray) -> str:
        return " ".join(f"{x:.6f}" for x in v)

    def joint(j: int, depth: int) -> None:
        pad = "  " * depth
        lines.append(f"{pad}{'ROOT' if parents[j] < 0 else 'JOINT'} {names[j]}")
        lines.append(pad + "{")
        lines.append(f"{pad}  OFFSET {fmt(offsets[j])}")
        lines.append(f"{pad}  CHANNELS {len(channels[j])} {' '.join(channels[j])}".rstrip())
        for child in children[j]:
            joint(child, depth + 1)
        if j in end_sites:
            site = f"{pad}    OFFSET {fmt(end_sites[j])}"
            lines.extend([f"{pad}  End Site", pad + "  {", site, pad + "  }"])
        lines.append(pad + "}")

    joint(list(parents).index(-1), 0)
    return "\n".join(lines)


def hierarchy(skeleton: Skeleton, scale: float = 1.0) -> str:
    """The HIERARCHY section of the skeleton."""
    offsets = skeleton.offsets.numpy() * scale
    children = _children(skeleton.parents)
    root = skeleton.parents.index(-1)
    rotation = tuple(ROTATION_CHANNELS.split())
    channels = [rotation] * skeleton.num_joints
    channels[root] = ("Xposition", "Yposition", "Zposition", *rotation)
    at_root = offsets.copy()
    at_root[root] = 0.0
    ends = {j: offsets[j] for j in range(skeleton.num_joints) if not children[j]}
    return hierarchy_text(skeleton.joint_names, skeleton.parents, at_root, channels, ends)


def write_motion_text(path: str | Path, header: str, values: np.ndarray, fps: float) -> Path:
    """Write a BVH file: the HIERARCHY ``header``, then the frames of channel ``values``
    (T, columns) at ``fps``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as f:
        f.write(header + "\n")
        f.write(f"MOTION\nFrames: {len(values)}\nFrame Time: {1.0 / fps:.8f}\n")
        np.savetxt(f, values, fmt="%.6f")
    return path


def write_bvh(
    path: str | Path,
    rotmat: torch.Tensor | np.ndarray,
    trans: torch.Tensor | np.ndarray,
    fps: float,
    skeleton: Skeleton | None = None,
    scale: float = 1.0,
) -> Path:
    """Write one motion: local rotations (T, 24, 3, 3) and root translation (T, 3) in the
    SMPL convention of :func:`posegpt.body.forward_kinematics_matrix`."""
    skeleton = skeleton or smpl_skeleton()
    rotmat = torch.as_tensor(rotmat, dtype=torch.float64)
    trans = torch.as_tensor(trans, dtype=torch.float64)
    frames = rotmat.shape[0]
    if rotmat.shape != (frames, skeleton.num_joints, 3, 3) or trans.shape != (frames, 3):
        raise ValueError(
            f"write_bvh: expected rotations (T, {skeleton.num_joints}, 3, 3) and trans (T, 3), "
            f"got {tuple(rotmat.shape)} and {tuple(trans.shape)}"
        )
    if frames == 0 or fps <= 0:
        raise ValueError("write_bvh: needs at least one frame and a positive fps")
    order = depth_first(skeleton)
    euler = roma.rotmat_to_euler(EULER_ORDER, rotmat[:, order], degrees=True)  # (T, J, 3)
    pelvis = (trans + skeleton.offsets[0].double()) * scale
    values = torch.cat([pelvis, euler.flatten(1)], 1).numpy()
    return write_motion_text(path, hierarchy(skeleton, scale), values, fps)
