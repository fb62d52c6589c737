"""BVH export onto a rig of the user's: SMPL motion written with that rig's own hierarchy,
joint names, offsets, channel layout, Euler orders, units and axes (retargeting out).

The inverse of :mod:`posegpt.data.retarget`. Importing a BVH puts each SMPL joint's world
frame at ``G(t) = R(t) @ C``, ``R(t)`` the world frame of the BVH joint that drives it (in
the project's axes) and ``C`` the rig's constant rotation of that joint (its calibration:
the one a library was prepared with, :class:`~posegpt.data.calibration.RigCalibration`).
Writing goes back: ``R(t) = G(t) @ C^T`` for every mapped joint, turned into the file's
axes, and the local rotations follow from the parents' world frames.

What the rig's own file gives (a *reference* BVH of the rig: any clip of its library, or a
rig file's ``reference``): the skeleton (names, parents, offsets, End Sites, channels and
their order, so the Euler order of every joint) and the pose of the joints SMPL does not
drive (fingers, and joints between mapped ones such as CMU's ``LHipJoint`` or Bandai's
``joint_Root``): they keep the local rotation and translation of the reference's first
frame, and the mapped joints below them are solved against their actual parent frames, so
the mapped joints still get their world rotations exactly. Position channels of joints
other than the one driving the pelvis repeat the reference's first frame too.

Translation: the pelvis path is SMPL's scaled back by the legs' ratio (the rig's hip to
ankle length, from the reference, over SMPL's), in the file's axes and units; then the
motion is lifted so that its lowest mapped joint over the clip is as high as the
reference's lowest mapped joint over its frames: SMPL motion has no floor height of the
capture, the reference shows where the rig's joints are when its feet are on the floor.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import roma
import torch

from posegpt.body.kinematics import world_rotations
from posegpt.body.skeleton import smpl_skeleton
from posegpt.data.bvh import POSITION_CHANNELS, ROTATION_CHANNELS, BvhMotion
from posegpt.data.calibration import RigCalibration
from posegpt.data.retarget import (
    MIN_BONE_M,
    REQUIRED,
    SMPL_INDEX,
    Rig,
    joint_constants,
    leg_length,
)
from posegpt.errors import BadInputError
from posegpt.export.bvh import hierarchy_text, write_motion_text


class RigTarget:
    """A rig to write SMPL motions onto: its rig file's ``rig``, a ``reference`` BVH of it
    and, for a rig calibrated from its motion, its ``calibration`` (see the module
    docstring). BadInputError, naming the reference file, when the reference lacks a joint
    the rig maps, when the joint driving the pelvis has no position channels or a mapped
    joint not all three rotation channels, or when a mapped joint is not below the pelvis."""

    def __init__(
        self, rig: Rig, reference: BvhMotion, calibration: RigCalibration | None = None
    ) -> None:
        rig.check(reference)
        if calibration is not None:
            calibration.check(rig.name, rig.key, f"the calibration for rig {rig.name!r}")
        where = f"{reference.path}: rig {rig.name!r}"
        self.rig, self.reference = rig, reference
        self.constants = joint_constants(rig, calibration)
        uncalibrated = sorted(set(rig.joints) - set(self.constants))
        if uncalibrated:
            raise BadInputError(f"{where}: the calibration has no {', '.join(uncalibrated)}")
        self.mapped = {reference.index(b): s for s, b in rig.joints.items()}
        self.pelvis = reference.index(rig.joints["pelvis"])
        if not set(POSITION_CHANNELS) <= set(reference.channels[self.pelvis]):
            raise BadInputError(
                f"{where}: {rig.joints['pelvis']} drives the pelvis but has no "
                "Xposition Yposition Zposition channels to carry the root path"
            )
        for j in self.mapped:
            name = reference.joint_names[j]
            if not set(ROTATION_CHANNELS) <= set(reference.channels[j]):
                raise BadInputError(
                    f"{where}: {name} drives {self.mapped[j]} but lacks some of the "
                    "Xrotation Yrotation Zrotation channels"
                )
            if self.pelvis not in self.ancestors(j):
                raise BadInputError(f"{where}: {name} is not below {rig.joints['pelvis']}")
        first = dataclasses.replace(reference, values=reference.values[:1])
        rot, trans = first.local_transforms()
        self.rest_rotations, self.rest_translations = rot[0], trans[0]
        self.rest_values = reference.values[0]
        legs = [reference.index(rig.joints[n]) for n in REQUIRED]
        rest = smpl_skeleton().rest_joints().double().numpy()
        self.rest_pelvis = rest[0]
        self.scale = leg_length(rest[None], SMPL_INDEX) / leg_length(
            self.project(reference.world_transforms(legs)[1]),
            {n: k for k, n in enumerate(REQUIRED)},
        )
        mapped_positions = self.project(reference.world_transforms(sorted(self.mapped))[1])
        self.floor = float(mapped_positions[..., 1].min())

    def ancestors(self, joint: int) -> list[int]:
        """``joint`` and the reference joints above it."""
        out = []
        while joint >= 0:
            out.append(joint)
            joint = self.reference.parents[joint]
        return out

    def project(self, positions: np.ndarray) -> np.ndarray:
        """Positions (..., 3) in the file's axes and units -> the project's, in metres."""
        return positions @ self.rig.frame.T * self.rig.unit_m

    def pose(self, rotmat: np.ndarray, trans: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Local rotations (T, J, 3, 3) and translations (T, J, 3, file units) of every
        reference joint for SMPL local rotations (T, 24, 3, 3) and root translation (T, 3)."""
        ref, frame = self.reference, self.rig.frame
        frames = len(rotmat)
        smpl_world = world_rotations(torch.as_tensor(rotmat, dtype=torch.float64)).numpy()
        world = np.empty((frames, ref.num_joints, 3, 3))
        local = np.empty_like(world)
        for j, parent in enumerate(ref.parents):
            if j in self.mapped:
                smpl = self.mapped[j]
                world[:, j] = frame.T @ smpl_world[:, SMPL_INDEX[smpl]] @ self.constants[smpl].T
                local[:, j] = world[:, j] if parent < 0 else _t(world[:, parent]) @ world[:, j]
            else:
                local[:, j] = self.rest_rotations[j]
                world[:, j] = local[:, j] if parent < 0 else world[:, parent] @ local[:, j]
        translations = np.broadcast_to(self.rest_translations, (frames, ref.num_joints, 3)).copy()
        pelvis = (np.asarray(trans, dtype=np.float64) + self.rest_pelvis) / self.scale
        pelvis = pelvis @ frame / self.rig.unit_m  # the file's axes and units
        self._place_pelvis(world, translations, pelvis)
        heights = self.project(self.positions(world, translations)[:, sorted(self.mapped)])
        lift = np.array([0.0, self.floor - heights[..., 1].min(), 0.0])
        self._place_pelvis(world, translations, pelvis + lift @ frame / self.rig.unit_m)
        return local, translations

    def _place_pelvis(self, world: np.ndarray, translations: np.ndarray, at: np.ndarray) -> None:
        """Set the pelvis joint's local translation so that it is at ``at`` (T, 3)."""
        parent = self.reference.parents[self.pelvis]
        if parent < 0:
            translations[:, self.pelvis] = at
            return
        above = self.positions(world, translations, self.pelvis)[:, parent]
        offset = (_t(world[:, parent]) @ (at - above)[..., None])[..., 0]
        translations[:, self.pelvis] = offset

    def positions(
        self, world: np.ndarray, translations: np.ndarray, upto: int | None = None
    ) -> np.ndarray:
        """(T, J, 3) world positions of the joints (file units and axes) from their world
        rotations and local translations (those from ``upto`` on are left at zero)."""
        out = np.zeros(translations.shape)
        for j, parent in enumerate(self.reference.parents[:upto]):
            if parent < 0:
                out[:, j] = translations[:, j]
            else:
                step = (world[:, parent] @ translations[:, j, :, None])[..., 0]
                out[:, j] = out[:, parent] + step
        return out

    def values(self, rotmat: np.ndarray, trans: np.ndarray) -> np.ndarray:
        """(T, columns) channel values of the motion, in the reference's channel layout."""
        local, translations = self.pose(rotmat, trans)
        ref = self.reference
        out = np.broadcast_to(self.rest_values, (len(local), self.rest_values.size)).copy()
        column = 0
        for j, channels in enumerate(ref.channels):
            order = "".join(c[0] for c in channels if c in ROTATION_CHANNELS)
            euler = None
            if j in self.mapped:
                rotation = torch.from_numpy(local[:, j])
                euler = roma.rotmat_to_euler(order, rotation, degrees=True).numpy()
            for name in channels:
                if name in POSITION_CHANNELS:
                    out[:, column] = translations[:, j, POSITION_CHANNELS.index(name)]
                elif euler is not None:
                    out[:, column] = euler[:, order.index(name[0])]
                column += 1
        return out

    def write(
        self,
        path: str | Path,
        rotmat: torch.Tensor | np.ndarray,
        trans: torch.Tensor | np.ndarray,
        fps: float,
    ) -> Path:
        """Write one SMPL motion (local rotations (T, 24, 3, 3), root translation (T, 3) in
        metres) as a BVH file of the rig at ``fps``."""
        rotmat = torch.as_tensor(rotmat, dtype=torch.float64).numpy()
        trans = torch.as_tensor(trans, dtype=torch.float64).numpy()
        ref = self.reference
        header = hierarchy_text(
            ref.joint_names, ref.parents, ref.offsets, ref.channels, ref.end_sites
        )
        return write_motion_text(path, header, self.values(rotmat, trans), fps)


def _t(m: np.ndarray) -> np.ndarray:
    """The transposes of stacked matrices (..., 3, 3): a rotation's inverse."""
    return np.swapaxes(m, -1, -2)


def mapped_bones(motion: BvhMotion, rig: Rig) -> list[tuple[int, int]]:
    """(ancestor, joint) BVH joint indices of the rig's mapped bones: every mapped joint
    below another, with its nearest mapped ancestor."""
    mapped = {motion.index(b) for b in rig.joints.values()}
    bones = []
    for j in sorted(mapped):
        parent = motion.parents[j]
        while parent >= 0 and parent not in mapped:
            parent = motion.parents[parent]
        if parent >= 0:
            bones.append((parent, j))
    return bones


def mapped_agreement(
    source: BvhMotion, written: BvhMotion, rig: Rig
) -> tuple[np.ndarray, np.ndarray]:
    """How far ``written`` is from ``source``, two BVH motions of the rig with the same
    frames: the distance (T, joints) in metres between every mapped joint's world positions,
    and the angle (T, bones) in degrees between every mapped bone's directions
    (:func:`mapped_bones` that have a length in ``source``: CMU's ``LowerBack`` sits on
    ``Hips``), each from the file's own forward kinematics."""
    if written.num_frames != source.num_frames:
        raise ValueError(f"{written.path}: {written.num_frames} frames, not {source.num_frames}")
    names = sorted(rig.joints.values(), key=source.index)
    a = source.world_transforms([source.index(n) for n in names])[1] * rig.unit_m
    b = written.world_transforms([written.index(n) for n in names])[1] * rig.unit_m
    column = {source.index(n): k for k, n in enumerate(names)}
    bones = [(column[p], column[j]) for p, j in mapped_bones(source, rig)]
    starts, ends = (np.array(side) for side in zip(*bones, strict=True))
    da, db = a[:, ends] - a[:, starts], b[:, ends] - b[:, starts]
    long = np.linalg.norm(da, axis=-1).min(0) >= MIN_BONE_M
    da, db = da[:, long], db[:, long]
    cos = (da * db).sum(-1) / np.maximum(
        np.linalg.norm(da, axis=-1) * np.linalg.norm(db, axis=-1), 1e-12
    )
    return np.linalg.norm(a - b, axis=-1), np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
