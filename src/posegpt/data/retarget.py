"""Retargeting a BVH rig to SMPL's 24 joints, from the posed geometry.

A BVH rig's rest pose (all rotations zero) need not be a human pose (the Bandai-Namco rig
has every bone along its joint's local +X axis), so rotations cannot be copied across.
What does carry over: a BVH joint's world frame ``R(t)`` and the SMPL joint's world frame
``G(t)`` for the same body segment are both rigid on that segment, so ``G(t) = R(t) @ C``
with one constant rotation ``C`` per joint. ``C`` is found from the motion itself by
two-vector alignment (the TRIAD method):

- the *primary* vector is the segment's bone, from the joint to the next joint along it
  (the knee to the ankle for ``left_knee``); in the BVH joint's own frame it is constant,
  and ``C`` maps SMPL's rest bone onto it exactly, so every mapped bone points where the
  BVH bone points, in every frame;
- the *secondary* vector fixes the twist about that bone: the plane of the next bone for
  hinges (thigh and shin for hip and knee, upper arm and forearm for shoulder and elbow,
  shin and foot for the ankle; SMPL's rest limbs are straight, so there the hinge axis is
  the one a bent SMPL knee or elbow has: +x for knees, -y/+y for the left/right elbow in
  the T-pose), the hip line for pelvis and spine1, the collar line for spine2 and neck,
  the chest's up axis for the collars. It is averaged over all frames in the BVH joint's
  frame (weighted by how well defined it is: a straight knee says little), which removes
  noise.

Joints without a bone of their own (the head, wrists and toes, whose End Sites have no
length) keep the ``C`` of the joint before them (the neck, elbow, ankle): their SMPL local
rotation is the BVH local rotation in that frame. SMPL joints with no source (``spine3``
and the hands for the Bandai rig; any joint a rig file leaves out) get the identity local
rotation: the chest's rotation is carried by ``spine2`` and ``spine3`` stays straight.

Translation: the BVH hips' path, in metres (``unit_m``), in the project's frame (y up,
facing +z, left +x, from the rig's ``up`` and ``forward`` axes), scaled by the ratio of
SMPL's leg length (hip to ankle) to the rig's, so steps keep their length relative to the
body and planted feet do not slide; then lifted so the lowest SMPL joint over the clip is
on the floor (y = 0), per clip.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from posegpt.body.kinematics import forward_kinematics_matrix
from posegpt.body.rotations import matrix_to_axis_angle
from posegpt.body.skeleton import smpl_skeleton
from posegpt.data.bvh import BvhMotion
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
RIG_KEYS = ("joints", "unit_m", "up", "forward", "calibrate")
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

# A hinge normal this short (|(b - a) x (c - b)| over the bone lengths, i.e. the sine of
# the bend) in every frame cannot fix a twist.
MIN_TWIST_WEIGHT = 1e-3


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
        path = Path(path)
        try:
            cfg = yaml.safe_load(path.read_text())
        except (OSError, yaml.YAMLError) as err:
            raise ConfigError(f"{path}: unreadable rig file ({err})") from None
        if not isinstance(cfg, Mapping):
            raise ConfigError(f"{path}: a rig file is a mapping of keys")
        return cls.from_config({"name": path.stem, **cfg})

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


def _unit(v: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), eps)


def _triad(u1: np.ndarray, u2: np.ndarray, w1: np.ndarray, w2: np.ndarray) -> np.ndarray:
    """The rotation that maps u1 onto w1 exactly and u2 onto w2's side of that axis."""

    def basis(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        e1 = _unit(a)
        e2 = _unit(b - e1 * (e1 @ b))
        return np.stack([e1, e2, np.cross(e1, e2)], axis=1)

    return basis(w1, w2) @ basis(u1, u2).T


class _Posed:
    """The world frames of a BVH motion's joints that the rig maps, in the project's axes
    and metres, by SMPL joint name (the file's other joints are not computed)."""

    def __init__(self, motion: BvhMotion, rig: Rig) -> None:
        rot, pos = motion.world_transforms([motion.index(b) for b in rig.joints.values()])
        frame = rig.frame
        self.rot = np.einsum("ij,tkjl->tkil", frame, rot)
        self.pos = np.einsum("ij,tkj->tki", frame, pos) * rig.unit_m
        self.bvh = {smpl: k for k, smpl in enumerate(rig.joints)}
        self.path = motion.path

    def has(self, *names: str) -> bool:
        return all(n in self.bvh for n in names)

    def at(self, name: str) -> np.ndarray:
        return self.pos[:, self.bvh[name]]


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


def calibrate(posed: _Posed, index: Mapping[str, int]) -> dict[str, np.ndarray]:
    """The constant rotation ``C`` (3, 3) per calibrated SMPL joint: ``G(t) = R(t) @ C``."""
    rest = smpl_skeleton().rest_joints().double().numpy()
    out: dict[str, np.ndarray] = {}
    for joint, (primaries, secondaries) in SEGMENTS.items():
        primary = next((p for p in primaries if posed.has(*p)), None)
        if primary is None or not posed.has(joint):
            continue
        local = posed.rot[:, posed.bvh[joint]]  # (T, 3, 3) the BVH joint's world frame
        bone = np.einsum("tji,tj->ti", local, posed.at(primary[1]) - posed.at(primary[0]))
        u1 = rest[index[primary[1]]] - rest[index[primary[0]]]
        w1 = _unit(bone).mean(0)
        spec = next((s for s in secondaries if posed.has(*_spec_joints(s))), None)
        if spec is None:
            continue
        u2, v2 = _vectors(spec, rest, posed, index)
        w2 = np.einsum("tji,tj->ti", local, v2)
        w2 = w2 - _unit(w1) * (w2 @ _unit(w1))[:, None]
        total = w2.sum(0)
        if np.linalg.norm(total) < MIN_TWIST_WEIGHT * len(w2):
            continue  # the twist is not defined by this clip (e.g. a limb never bends)
        out[joint] = _triad(u1, u2, w1, total)
    return out


def world_rotations(posed: _Posed, rig: Rig) -> np.ndarray:
    """SMPL world rotations (T, 24, 3, 3) of the motion, in the project's frame.

    Calibrated joints follow their BVH joint (``R(t) @ C``); the head, wrists and toes take
    the ``C`` of the joint before them; every other joint (no source, or a twist the clip
    does not define) keeps its parent's world rotation (identity local rotation).
    """
    if rig.calibrate == "rest":
        # The file's rest frames are SMPL's, written in the file's axes: G = F R F^T.
        constants = {name: rig.frame.T for name in posed.bvh}
    else:
        constants = calibrate(posed, SMPL_INDEX)
    skeleton = smpl_skeleton()
    out = np.empty((len(posed.pos), skeleton.num_joints, 3, 3))
    for j, name in enumerate(skeleton.joint_names):
        source = constants.get(name, constants.get(FOLLOWS.get(name, "")))
        if name in posed.bvh and source is not None:
            out[:, j] = posed.rot[:, posed.bvh[name]] @ source
        elif skeleton.parents[j] >= 0:
            out[:, j] = out[:, skeleton.parents[j]]
        else:
            raise BadInputError(
                f"{posed.path}: rig {rig.name!r}: the pelvis cannot be calibrated (it needs "
                "spine1 and both hips mapped, and hips that are apart)"
            )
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


def retarget(motion: BvhMotion, rig: Rig) -> tuple[np.ndarray, np.ndarray]:
    """SMPL poses (T, 72) axis-angle and root translation (T, 3) in metres, in the
    project's frame, of a BVH motion, at its own frame rate (see the module docstring)."""
    rig.check(motion)
    if motion.num_frames == 0:
        raise BadInputError(f"{motion.path}: no frames")
    skeleton = smpl_skeleton()
    posed = _Posed(motion, rig)
    world = world_rotations(posed, rig)
    local = world.copy()
    parents = np.array(skeleton.parents[1:])
    local[:, 1:] = np.einsum("tjki,tjkl->tjil", world[:, parents], world[:, 1:])
    bvh_positions = posed.pos[:, [posed.bvh[n] for n in REQUIRED]]
    bvh_index = {n: i for i, n in enumerate(REQUIRED)}
    rest = skeleton.rest_joints().double().numpy()[None]
    scale = leg_length(rest, SMPL_INDEX) / leg_length(bvh_positions, bvh_index)
    trans = posed.at("pelvis") * scale - rest[0, 0]
    rotmat = torch.from_numpy(local)
    joints = forward_kinematics_matrix(rotmat, torch.from_numpy(trans)).numpy()
    trans[:, 1] -= joints[..., 1].min()
    poses = matrix_to_axis_angle(rotmat).reshape(motion.num_frames, -1).numpy()
    return poses.astype(np.float32), trans.astype(np.float32)
