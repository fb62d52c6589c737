"""Retargeting a BVH rig to SMPL's 24 joints, from the posed geometry.

A BVH rig's rest pose (all rotations zero) need not be a human pose (the Bandai-Namco rig
has every bone along its joint's local +X axis), so rotations cannot be copied across.
What does carry over: a BVH joint's world frame ``R(t)`` and the SMPL joint's world frame
``G(t)`` for the same body segment are both rigid on that segment, so ``G(t) = R(t) @ C``
with one constant rotation ``C`` per joint. ``C`` is a property of the rig, so it is found
once per rig from its motion (:class:`CalibrationSums` pools a whole library; preparation
stores the result, a :class:`~posegpt.data.calibration.RigCalibration`, with the prepared
cache) and every clip is retargeted with it: the same BVH pose gives the same SMPL
rotations in every clip. ``C`` comes from two-vector alignment (the TRIAD method):

- the *primary* vector is the segment's bone, from the joint to the next joint along it
  (the knee to the ankle for ``left_knee``); in the BVH joint's own frame it is constant,
  and ``C`` maps SMPL's rest bone onto its mean direction there, so every mapped bone
  points where the BVH bone points, in every frame. A bone of no length (CMU's
  ``LowerBack`` and ``Neck`` sit exactly on their parents, OFFSET 0 0 0) is walked on
  along the chain (:data:`CHAIN`) to the first BVH joint away from the joint (the pelvis'
  bone then runs to ``Spine``, spine2's joint, and is compared with SMPL's pelvis-to-spine2
  rest bone); where nothing along the chain has a length, retargeting refuses, naming the
  rig, the joint and the fix;
- the *secondary* vector fixes the twist about that bone: the plane of the next bone for
  hinges (thigh and shin for hip and knee, upper arm and forearm for shoulder and elbow,
  shin and foot for the ankle; SMPL's rest limbs are straight, so there the hinge axis is
  the one a bent SMPL knee or elbow has: +x for knees, -y/+y for the left/right elbow in
  the T-pose), the hip line for pelvis and spine1, the collar line (or, where the collars
  sit together, the shoulder line) for spine2 and neck, the chest's up axis for the
  collars. It is summed over all frames in the BVH joint's frame (weighted by how well
  defined it is: a straight knee says little), which removes noise.

Where no frame defines a twist (a limb that never bends, in a clip retargeted alone, or in
a whole library), the twist is the one that keeps the joint's SMPL frame closest to its
parent's over the frames (the largest mean trace of the SMPL local rotation): the bone
still points exactly where the BVH bone points, and the twist is the smallest on average.
Joints without a bone of their own (the head, wrists and toes, whose End Sites have no
length) keep the ``C`` of the joint before them (the neck, elbow, ankle): their SMPL local
rotation is the BVH local rotation in that frame; any other mapped joint without a bone
takes the rotation closest to its parent's frame. SMPL joints with no source (``spine3``
and the hands for the Bandai rig; any joint a rig file leaves out) get the identity local
rotation: the chest's rotation is carried by ``spine2`` and ``spine3`` stays straight.

Translation: the BVH hips' path, in metres (``unit_m``), in the project's frame (y up,
facing +z, left +x, from the rig's ``up`` and ``forward`` axes), scaled by the ratio of
SMPL's leg length (hip to ankle) to the rig's, so steps keep their length relative to the
body and planted feet do not slide; then lifted so the lowest SMPL joint over the clip is
on the floor (y = 0), per clip.
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from posegpt.body.kinematics import forward_kinematics_matrix
from posegpt.body.rotations import matrix_to_axis_angle
from posegpt.body.skeleton import smpl_skeleton
from posegpt.data.bvh import BvhMotion
from posegpt.data.calibration import JointCalibration, RigCalibration
from posegpt.errors import BadInputError, ConfigError

AXES = {
    "x": (1.0, 0.0, 0.0),
    "y": (0.0, 1.0, 0.0),
    "z": (0.0, 0.0, 1.0),
    "-x": (-1.0, 0.0, 0.0),
    "-y": (0.0, -1.0, 0.0),
    "-z": (0.0, 0.0, -1.0),
}

SMPL_INDEX = {name: j for j, name in enumerate(smpl_skeleton().joint_names)}
# A rig's name goes into file names and download links: no separators, no leading dot.
RIG_NAME = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9_.-]*")
# ``reference`` (a BVH file of the rig) is read by the export onto the rig
# (:mod:`posegpt.export.rig_bvh`), not by retargeting from it.
RIG_KEYS = ("joints", "unit_m", "up", "forward", "calibrate", "reference")
CALIBRATIONS = ("motion", "rest")

# Every rig must map these: the legs set the scale, the pelvis the root (with
# calibrate=motion also spine1, which with the hips fixes the pelvis' frame).
REQUIRED = (
    "pelvis",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
)

# Per SMPL joint: the primary (bone) vector's alternatives as (from, to) SMPL joints, and
# the secondary (twist) alternatives; the first whose joints the rig maps is used. A
# secondary is ("line", a, b): the vector a -> b; or ("hinge", a, b, c, rest): the normal
# of the plane (b - a) x (c - b), with ``rest`` its direction on SMPL's rest skeleton
# (None: computed from the rest joints, which for straight limbs is degenerate).
HIPS = ("line", "right_hip", "left_hip")
COLLARS = ("line", "right_collar", "left_collar")
SHOULDERS = ("line", "right_shoulder", "left_shoulder")


def _leg(side: str, a: str, b: str, c: str, rest: tuple | None) -> tuple:
    return ("hinge", f"{side}_{a}", f"{side}_{b}", f"{side}_{c}", rest)


SEGMENTS: dict[str, tuple[tuple[tuple[str, str], ...], tuple[tuple, ...]]] = {
    "pelvis": ((("pelvis", "spine1"),), (HIPS,)),
    "spine1": ((("spine1", "spine2"),), (HIPS,)),
    "spine2": ((("spine2", "spine3"), ("spine2", "neck")), (COLLARS, SHOULDERS)),
    "spine3": ((("spine3", "neck"),), (COLLARS, SHOULDERS)),
    "neck": ((("neck", "head"),), (COLLARS, SHOULDERS)),
    **{
        f"{side}_collar": (
            ((f"{side}_collar", f"{side}_shoulder"),),
            (("line", "spine3", "neck"), ("line", "spine2", "neck")),
        )
        for side in ("left", "right")
    },
    **{
        f"{side}_{joint}": (
            ((f"{side}_{joint}", f"{side}_{child}"),),
            (_leg(side, "hip", "knee", "ankle", (1.0, 0.0, 0.0)),),
        )
        for side in ("left", "right")
        for joint, child in (("hip", "knee"), ("knee", "ankle"))
    },
    **{
        f"{side}_ankle": (
            ((f"{side}_ankle", f"{side}_foot"),),
            (_leg(side, "knee", "ankle", "foot", None),),
        )
        for side in ("left", "right")
    },
    **{
        f"{side}_{joint}": (
            ((f"{side}_{joint}", f"{side}_{child}"),),
            (_leg(side, "shoulder", "elbow", "wrist", (0.0, sign, 0.0)),),
        )
        for side, sign in (("left", -1.0), ("right", 1.0))
        for joint, child in (("shoulder", "elbow"), ("elbow", "wrist"), ("wrist", "hand"))
    },
}

# Joints whose bone has no length in a BVH (an End Site at the joint), or whose next joint
# the rig does not map: they keep the constant rotation of the segment before them.
FOLLOWS = {
    "head": "neck",
    "left_wrist": "left_elbow",
    "right_wrist": "right_elbow",
    "left_hand": "left_elbow",
    "right_hand": "right_elbow",
    "left_foot": "left_ankle",
    "right_foot": "right_ankle",
}

# The next SMPL joint along the spine and each limb: a bone of no length (a BVH joint on
# its parent) is walked on along it to the first joint that has a length.
CHAIN = {
    "spine1": "spine2",
    "spine2": "spine3",
    "spine3": "neck",
    "neck": "head",
    **{
        f"{side}_{joint}": f"{side}_{child}"
        for side in ("left", "right")
        for joint, child in (
            ("hip", "knee"),
            ("knee", "ankle"),
            ("ankle", "foot"),
            ("collar", "shoulder"),
            ("shoulder", "elbow"),
            ("elbow", "wrist"),
            ("wrist", "hand"),
        )
    },
}

# A hinge normal this short (|(b - a) x (c - b)| over the bone lengths, i.e. the sine of
# the bend) on average over the frames cannot fix a twist.
MIN_TWIST_WEIGHT = 1e-3
# A bone shorter than this (metres) in some frame has no direction of its own.
MIN_BONE_M = 1e-3


@dataclass(frozen=True)
class Rig:
    """Which BVH joint drives which SMPL joint, and the file's units and axes.

    Args:
        name: the rig's name (for messages).
        joints: SMPL joint name -> BVH joint name; joints left out get identity rotations.
        unit_m: metres per file unit (0.01 for centimetres).
        up: the file's up axis (``x``, ``y``, ``z`` or negated, ``-z``).
        forward: the axis the actor faces when the root rotation is zero.
        calibrate: ``motion`` (find each joint's constant rotation from the posed
            geometry, for any rig) or ``rest`` (the rig's rest pose is SMPL's T-pose, so
            world rotations carry over as they are: the BVH files our exporter writes).
    """

    name: str
    joints: dict[str, str]
    unit_m: float = 1.0
    up: str = "y"
    forward: str = "z"
    calibrate: str = "motion"

    def __post_init__(self) -> None:
        where = f"rig {self.name!r}"
        if not RIG_NAME.fullmatch(str(self.name)):
            raise ConfigError(
                f"{where}: name must be letters, digits, '_', '-' or '.' (not starting with "
                "'.'): it names the rig's files (<stem>.<rig>.bvh, its calibration)"
            )
        skeleton = smpl_skeleton()
        unknown = sorted(set(self.joints) - set(skeleton.joint_names))
        if unknown:
            raise ConfigError(
                f"{where}: joints: unknown SMPL joints {unknown} (known: "
                f"{', '.join(skeleton.joint_names)})"
            )
        required = (*REQUIRED, "spine1") if self.calibrate == "motion" else REQUIRED
        missing = [name for name in required if name not in self.joints]
        if missing:
            raise ConfigError(f"{where}: joints must map {', '.join(missing)}")
        used = list(self.joints.values())
        if len(set(used)) != len(used):
            raise ConfigError(f"{where}: joints: a BVH joint drives two SMPL joints")
        for key in ("up", "forward"):
            if getattr(self, key) not in AXES:
                raise ConfigError(
                    f"{where}: {key}={getattr(self, key)!r}, expected one of {', '.join(AXES)}"
                )
        if abs(np.dot(AXES[self.up], AXES[self.forward])) > 0:
            raise ConfigError(
                f"{where}: up={self.up} and forward={self.forward} are not orthogonal"
            )
        if self.calibrate not in CALIBRATIONS:
            raise ConfigError(
                f"{where}: calibrate={self.calibrate!r}, expected one of {', '.join(CALIBRATIONS)}"
            )
        if not (np.isfinite(self.unit_m) and self.unit_m > 0):
            raise ConfigError(f"{where}: unit_m must be a positive number, got {self.unit_m}")

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> Rig:
        """A rig from a rig file's keys (``name`` and :data:`RIG_KEYS`)."""
        cfg = dict(cfg)
        name = str(cfg.pop("name", "rig"))
        unknown = sorted(set(cfg) - set(RIG_KEYS))
        if unknown:
            raise ConfigError(
                f"rig {name!r}: unknown keys {unknown} (known: name, {', '.join(RIG_KEYS)})"
            )
        joints = cfg.get("joints")
        if not isinstance(joints, Mapping) or not joints:
            raise ConfigError(f"rig {name!r}: joints must map SMPL joint names to BVH joint names")
        bad = {k: v for k, v in joints.items() if v is not None and not isinstance(v, str)}
        if bad:
            raise ConfigError(
                f"rig {name!r}: joints: {', '.join(map(str, bad))} must name one BVH joint each"
            )
        unit_m = cfg.get("unit_m", 1.0)
        if isinstance(unit_m, bool) or not isinstance(unit_m, int | float):
            raise ConfigError(f"rig {name!r}: unit_m must be a positive number, got {unit_m!r}")
        cfg.pop("reference", None)
        return cls(
            name=name,
            joints={str(k): v for k, v in joints.items() if v is not None},
            unit_m=float(unit_m),
            up=str(cfg.get("up", "y")),
            forward=str(cfg.get("forward", "z")),
            calibrate=str(cfg.get("calibrate", "motion")),
        )

    @classmethod
    def from_file(cls, path: str | Path) -> Rig:
        """A rig from a YAML rig file (``conf/data/rig/<name>.yaml``)."""
        return cls.from_config(rig_file_keys(path))

    @property
    def key(self) -> str:
        """A short hash of what a calibration depends on: the joints, axes and mode (not
        the name or the unit)."""
        what = {
            "joints": sorted(self.joints.items()),
            "up": self.up,
            "forward": self.forward,
            "calibrate": self.calibrate,
        }
        return hashlib.sha256(json.dumps(what).encode()).hexdigest()[:16]

    @property
    def frame(self) -> np.ndarray:
        """(3, 3) rotation from the file's axes to the project's (y up, facing +z, left +x)."""
        up, forward = np.array(AXES[self.up]), np.array(AXES[self.forward])
        return np.stack([np.cross(up, forward), up, forward])

    def check(self, motion: BvhMotion) -> None:
        """Refuse a motion that lacks a joint this rig maps, naming the file and the joints."""
        missing = sorted(set(self.joints.values()) - set(motion.joint_names))
        if missing:
            raise BadInputError(
                f"{motion.path}: joints {missing} of rig {self.name!r} are not in the file "
                f"(it has {', '.join(motion.joint_names)})"
            )


def rig_file_keys(path: str | Path) -> dict[str, Any]:
    """The keys of a YAML rig file, ``name`` its stem unless it names itself, and a
    relative ``reference`` (a BVH file of the rig) taken from the rig file's folder."""
    path = Path(path)
    try:
        cfg = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise ConfigError(f"{path}: unreadable rig file ({err})") from None
    if not isinstance(cfg, Mapping):
        raise ConfigError(f"{path}: a rig file is a mapping of keys")
    keys = {"name": path.stem, **cfg}
    reference = keys.get("reference")
    if isinstance(reference, str) and not Path(reference).expanduser().is_absolute():
        keys["reference"] = str(path.parent / reference)
    return keys


def joint_constants(rig: Rig, calibration: RigCalibration | None) -> dict[str, np.ndarray]:
    """``C`` (3, 3) of every SMPL joint the rig maps, ``G(t) = R(t) @ C`` with ``R(t)`` the
    BVH joint's world frame in the project's axes: a rig calibrated from its rest pose has
    SMPL's rest frames written in the file's axes (``G = F R F^T``, so ``C = F^T``),
    any other rig takes them from ``calibration``."""
    if rig.calibrate == "rest":
        return {name: rig.frame.T for name in rig.joints}
    if calibration is None:
        raise ValueError(f"rig {rig.name!r} is calibrated from its motion: give its calibration")
    return calibration.constants


def _unit(v: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), eps)


def _basis(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The orthonormal frame (columns) whose first axis is along a, second towards b."""
    e1 = _unit(a)
    e2 = _unit(b - e1 * (e1 @ b))
    return np.stack([e1, e2, np.cross(e1, e2)], axis=1)


def _triad(u1: np.ndarray, u2: np.ndarray, w1: np.ndarray, w2: np.ndarray) -> np.ndarray:
    """The rotation that maps u1 onto w1 exactly and u2 onto w2's side of that axis."""
    return _basis(w1, w2) @ _basis(u1, u2).T


def _closest_twist(u1: np.ndarray, w1: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Of the rotations C that map u1 onto w1, the one that maximizes trace(m @ C): with
    C = Bw Rx(a) Bu^T (Bu, Bw frames whose first axis is u1, w1) the trace is
    n00 + cos(a) (n11 + n22) + sin(a) (n12 - n21), n = Bu^T m Bw."""
    helper = np.eye(3)
    bu = _basis(u1, helper[np.argmin(np.abs(_unit(u1)))])
    bw = _basis(w1, helper[np.argmin(np.abs(_unit(w1)))])
    n = bu.T @ m @ bw
    angle = np.arctan2(n[1, 2] - n[2, 1], n[1, 1] + n[2, 2])
    c, s = np.cos(angle), np.sin(angle)
    twist = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    return bw @ twist @ bu.T


def _closest_rotation(m: np.ndarray) -> np.ndarray:
    """The rotation C that maximizes trace(m @ C) (m^T projected onto the rotations)."""
    u, _, vt = np.linalg.svd(m.T)
    return u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt


class _Posed:
    """The world frames of a BVH motion's joints that the rig maps and of their ancestors
    (the file's other joints are not computed), in the project's axes and metres; ``bvh``
    maps SMPL joint names to BVH joint indices, :meth:`position` / :meth:`rotation` read
    a BVH joint by index."""

    def __init__(self, motion: BvhMotion, rig: Rig) -> None:
        mapped = [motion.index(b) for b in rig.joints.values()]
        needed: set[int] = set()
        for j in mapped:
            while j >= 0 and j not in needed:
                needed.add(j)
                j = motion.parents[j]
        order = sorted(needed)
        rot, pos = motion.world_transforms(order)
        frame = rig.frame
        self.rot = np.einsum("ij,tkjl->tkil", frame, rot)
        self.pos = np.einsum("ij,tkj->tki", frame, pos) * rig.unit_m
        self.column = {j: k for k, j in enumerate(order)}
        self.bvh = {smpl: motion.index(b) for smpl, b in rig.joints.items()}
        self.path = motion.path
        self.names = motion.joint_names
        self.parents = motion.parents

    @property
    def num_frames(self) -> int:
        return len(self.pos)

    def has(self, *names: str) -> bool:
        return all(n in self.bvh for n in names)

    def position(self, index: int) -> np.ndarray:
        """(T, 3) world positions of BVH joint ``index`` (a mapped joint or an ancestor)."""
        return self.pos[:, self.column[index]]

    def rotation(self, index: int) -> np.ndarray:
        """(T, 3, 3) world rotations of BVH joint ``index``."""
        return self.rot[:, self.column[index]]

    def at(self, name: str) -> np.ndarray:
        return self.position(self.bvh[name])


def _spec_joints(spec: tuple) -> tuple[str, ...]:
    """The SMPL joints a secondary vector is made of."""
    return spec[1:3] if spec[0] == "line" else spec[1:4]


def _vectors(
    spec: tuple, rest: np.ndarray, posed: _Posed, index: Mapping[str, int]
) -> tuple[np.ndarray, np.ndarray]:
    """A secondary vector on SMPL's rest skeleton (3,) and in the BVH, per frame (T, 3),
    its length the weight of that frame."""
    if spec[0] == "line":
        _, a, b = spec
        return rest[index[b]] - rest[index[a]], _unit(posed.at(b) - posed.at(a))
    _, a, b, c, rest_dir = spec
    upper, lower = _unit(posed.at(b) - posed.at(a)), _unit(posed.at(c) - posed.at(b))
    if rest_dir is None:
        rest_dir = np.cross(rest[index[b]] - rest[index[a]], rest[index[c]] - rest[index[b]])
    return np.asarray(rest_dir, dtype=np.float64), np.cross(upper, lower)


def _frame_parent(name: str, mapped: Collection[str]) -> str | None:
    """The nearest SMPL ancestor of ``name`` that the rig maps: the frame it turns in."""
    skeleton = smpl_skeleton()
    parent = skeleton.parents[SMPL_INDEX[name]]
    while parent >= 0 and skeleton.joint_names[parent] not in mapped:
        parent = skeleton.parents[parent]
    return skeleton.joint_names[parent] if parent >= 0 else None


def _bvh_path(parents: tuple[int, ...], top: int, bottom: int) -> list[int] | None:
    """The BVH joints from the child of ``top`` down to ``bottom`` (None: not below it)."""
    path = []
    while bottom != top:
        if bottom < 0:
            return None
        path.append(bottom)
        bottom = parents[bottom]
    return path[::-1]


def _next_mapped(name: str, posed: _Posed) -> str | None:
    """The next SMPL joint after ``name`` along :data:`CHAIN` that the rig maps."""
    after = CHAIN.get(name)
    while after is not None and not posed.has(after):
        after = CHAIN.get(after)
    return after


def _bone(
    posed: _Posed, joint: str, rest: np.ndarray, rig: Rig
) -> tuple[str, np.ndarray, np.ndarray] | None:
    """The bone of a calibrated joint: the BVH joint it runs to, its direction on SMPL's
    rest skeleton (3,) and in the BVH, per frame (T, 3); None when the rig maps no joint
    after ``joint``. A bone of no length is walked on along :data:`CHAIN`, through the BVH
    joints between the mapped ones, to the first joint away from ``joint``; its rest
    direction runs to the last mapped joint passed."""
    primary = next((p for p in SEGMENTS[joint][0] if posed.has(*p)), None)
    if primary is None:
        return None
    start, end = posed.bvh[joint], primary[1]
    candidates = [(posed.bvh[end], end)]  # (BVH joint, the SMPL joint its rest end is)
    while candidates:
        for index, rest_end in candidates:
            vector = posed.position(index) - posed.position(start)
            if np.linalg.norm(vector, axis=-1).min() >= MIN_BONE_M:
                bone = rest[SMPL_INDEX[rest_end]] - rest[SMPL_INDEX[joint]]
                return posed.names[index], bone, vector
        after = _next_mapped(end, posed)
        path = None if after is None else _bvh_path(posed.parents, posed.bvh[end], posed.bvh[after])
        candidates = [(i, end) for i in path[:-1]] + [(path[-1], after)] if path else []
        end = after
    raise BadInputError(
        f"{posed.path}: rig {rig.name!r}: {joint}'s bone ({posed.names[start]} -> "
        f"{rig.joints[primary[1]]}) has no length, nor has any joint after it along the "
        f"chain: map {primary[1]} to a BVH joint away from {posed.names[start]}"
    )


@dataclass
class _JointSums:
    """One SMPL joint's sums over frames (see :class:`CalibrationSums`)."""

    relative: np.ndarray  # (3, 3) its BVH world rotation relative to its frame parent's
    end: str | None = None  # the BVH joint its bone runs to (None: no bone of its own)
    rest_bone: np.ndarray | None = None  # (3,) that bone on SMPL's rest skeleton
    bone: np.ndarray | None = None  # (3,) the unit bone in the BVH joint's frame
    # per secondary of SEGMENTS (by index): its rest direction, its vector in the frame
    twists: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)

    def merge(self, other: _JointSums, where: str) -> None:
        """Add another clip's sums of the same joint."""
        if other.end != self.end:
            raise BadInputError(
                f"{where}: the bone runs to {other.end} here, to {self.end} in the clips before"
            )
        self.relative = self.relative + other.relative
        if self.bone is not None:
            self.bone = self.bone + other.bone
            for k, (rest_dir, total) in other.twists.items():
                self.twists[k] = (rest_dir, self.twists[k][1] + total)


class CalibrationSums:
    """What calibrating a rig sums over frames, per SMPL joint: for one clip, or pooled
    over a library by adding clip after clip (:meth:`add`), then turned into constants
    (:meth:`calibration`).

    Per joint with a bone: the unit bone and each secondary (twist) vector, in the BVH
    joint's frame (the projection of the secondary onto the plane normal to the bone is
    linear, so it follows the summing); per mapped joint, its BVH world rotation relative
    to its frame parent's (the twist fallback's objective is linear in it too).
    """

    def __init__(self, rig: Rig) -> None:
        self.rig = rig
        self.clips = 0
        self.frames = 0
        self.rest = smpl_skeleton().rest_joints().double().numpy()
        self.frame_parents = {
            name: _frame_parent(name, rig.joints)
            for name in smpl_skeleton().joint_names
            if name in rig.joints
        }
        self.joints: dict[str, _JointSums] = {}

    def add(self, motion: BvhMotion) -> None:
        """Add one clip's sums (BadInputError naming the file when it cannot be used)."""
        self.rig.check(motion)
        if motion.num_frames == 0:
            raise BadInputError(f"{motion.path}: no frames")
        self._add(_Posed(motion, self.rig))

    def _add(self, posed: _Posed) -> None:
        clip = {joint: self._joint(posed, joint) for joint in self.frame_parents}
        for joint, sums in clip.items():
            if joint in self.joints:
                self.joints[joint].merge(sums, f"{posed.path}: rig {self.rig.name!r}: {joint}")
        for joint, sums in clip.items():
            self.joints.setdefault(joint, sums)
        self.clips += 1
        self.frames += posed.num_frames

    def _joint(self, posed: _Posed, joint: str) -> _JointSums:
        """One joint's sums over the frames of one clip."""
        frame = posed.rotation(posed.bvh[joint])
        parent = self.frame_parents[joint]
        relative = np.zeros((3, 3))
        if parent is not None:
            relative = np.einsum("tji,tjk->ik", posed.rotation(posed.bvh[parent]), frame)
        bone = _bone(posed, joint, self.rest, self.rig) if joint in SEGMENTS else None
        if bone is None:
            return _JointSums(relative)
        end, rest_bone, vector = bone
        twists = {}
        for k, spec in enumerate(SEGMENTS[joint][1]):
            if posed.has(*_spec_joints(spec)):
                rest_dir, v2 = _vectors(spec, self.rest, posed, SMPL_INDEX)
                twists[k] = (rest_dir, np.einsum("tji,tj->i", frame, v2))
        unit_bone = _unit(np.einsum("tji,tj->ti", frame, vector)).sum(0)
        return _JointSums(relative, end, rest_bone, unit_bone, twists)

    def _twist(self, sums: _JointSums, bone: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """(rest, summed) secondary of the first kind the frames define, or None."""
        axis = _unit(bone)
        for k in sorted(sums.twists):
            rest_dir, total = sums.twists[k]
            total = total - axis * (axis @ total)
            if np.linalg.norm(total) >= MIN_TWIST_WEIGHT * self.frames:
                return rest_dir, total
        return None

    def parent_twist(self, joint: str, parent_constant: np.ndarray) -> np.ndarray:
        """``joint``'s constant with the twist that keeps its SMPL frame closest to its
        frame parent's (whose constant is ``parent_constant``) over the frames: the
        fallback where no frame defines the twist (``joint`` must have a bone)."""
        sums = self.joints[joint]
        m = parent_constant.T @ sums.relative
        return _closest_twist(sums.rest_bone, sums.bone / self.frames, m)

    def calibration(self, where: str) -> RigCalibration:
        """The constants of the sums so far (parents before children); ``where`` names the
        clip or library in errors. No clips: a calibration with no joints."""
        constants: dict[str, np.ndarray] = {}
        sources: dict[str, str] = {}
        for joint, sums in self.joints.items():
            parent = self.frame_parents[joint]
            if sums.bone is not None:
                mean = sums.bone / self.frames
                twist = self._twist(sums, mean)
                if twist is not None:
                    constants[joint] = _triad(sums.rest_bone, twist[0], mean, twist[1])
                    sources[joint] = f"bone to {sums.end}, twist measured"
                elif parent is not None:
                    constants[joint] = self.parent_twist(joint, constants[parent])
                    sources[joint] = f"bone to {sums.end}, twist closest to {parent}'s frame"
                else:
                    raise _uncalibrated_pelvis(where, self.rig)
            elif FOLLOWS.get(joint) in constants:
                constants[joint] = constants[FOLLOWS[joint]]
                sources[joint] = f"follows {FOLLOWS[joint]}"
            elif parent is not None:
                constants[joint] = _closest_rotation(constants[parent].T @ sums.relative)
                sources[joint] = f"closest to {parent}'s frame"
            else:
                raise _uncalibrated_pelvis(where, self.rig)
        joints = {
            name: JointCalibration(c, self.clips, self.frames, sources[name])
            for name, c in constants.items()
        }
        return RigCalibration(self.rig.name, self.rig.key, joints)


def _uncalibrated_pelvis(where: str, rig: Rig) -> BadInputError:
    return BadInputError(
        f"{where}: rig {rig.name!r}: the pelvis cannot be calibrated (it needs spine1 and "
        "both hips mapped, and hips that are apart)"
    )


def calibrate(motion: BvhMotion, rig: Rig) -> RigCalibration:
    """The calibration of one clip alone (a library's: :class:`CalibrationSums`)."""
    sums = CalibrationSums(rig)
    sums.add(motion)
    return sums.calibration(motion.path)


def world_rotations(
    posed: _Posed, rig: Rig, calibration: RigCalibration | None = None
) -> np.ndarray:
    """SMPL world rotations (T, 24, 3, 3) of the motion, in the project's frame.

    Mapped joints follow their BVH joint (``R(t) @ C``, ``C`` of ``calibration``, or of
    this clip alone when None); every other joint keeps its parent's world rotation
    (identity local rotation).
    """
    if rig.calibrate == "motion" and calibration is None:
        sums = CalibrationSums(rig)
        sums._add(posed)
        calibration = sums.calibration(posed.path)
    constants = joint_constants(rig, calibration)
    skeleton = smpl_skeleton()
    out = np.empty((posed.num_frames, skeleton.num_joints, 3, 3))
    for j, name in enumerate(skeleton.joint_names):
        if name in posed.bvh and name in constants:
            out[:, j] = posed.rotation(posed.bvh[name]) @ constants[name]
        elif skeleton.parents[j] >= 0:
            out[:, j] = out[:, skeleton.parents[j]]
        else:
            raise _uncalibrated_pelvis(posed.path, rig)
    return out


def leg_length(positions: np.ndarray, index: Mapping[str, int]) -> float:
    """Mean hip-knee-ankle length of both legs, over the frames of ``positions`` (T, J, 3)."""
    total = 0.0
    for side in ("left", "right"):
        hip, knee, ankle = (positions[:, index[f"{side}_{p}"]] for p in ("hip", "knee", "ankle"))
        total += (
            np.linalg.norm(knee - hip, axis=-1).mean()
            + np.linalg.norm(ankle - knee, axis=-1).mean()
        )
    return total / 2


def retarget(
    motion: BvhMotion, rig: Rig, calibration: RigCalibration | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """SMPL poses (T, 72) axis-angle and root translation (T, 3) in metres, in the
    project's frame, of a BVH motion, at its own frame rate (see the module docstring).

    ``calibration``: the rig's (a library's, pooled by :class:`CalibrationSums`), so this
    clip's poses map as every other clip's do; None calibrates from this clip alone.
    """
    rig.check(motion)
    if motion.num_frames == 0:
        raise BadInputError(f"{motion.path}: no frames")
    if calibration is not None:
        calibration.check(rig.name, rig.key, f"the calibration given for {motion.path}")
    skeleton = smpl_skeleton()
    posed = _Posed(motion, rig)
    world = world_rotations(posed, rig, calibration)
    local = world.copy()
    parents = np.array(skeleton.parents[1:])
    local[:, 1:] = np.einsum("tjki,tjkl->tjil", world[:, parents], world[:, 1:])
    bvh_positions = np.stack([posed.at(n) for n in REQUIRED], axis=1)
    bvh_index = {n: i for i, n in enumerate(REQUIRED)}
    rest = skeleton.rest_joints().double().numpy()[None]
    scale = leg_length(rest, SMPL_INDEX) / leg_length(bvh_positions, bvh_index)
    trans = posed.at("pelvis") * scale - rest[0, 0]
    rotmat = torch.from_numpy(local)
    joints = forward_kinematics_matrix(rotmat, torch.from_numpy(trans)).numpy()
    trans[:, 1] -= joints[..., 1].min()
    poses = matrix_to_axis_angle(rotmat).reshape(motion.num_frames, -1).numpy()
    return poses.astype(np.float32), trans.astype(np.float32)
