"""One rig's calibration: the constant rotation ``C`` of every mapped SMPL joint.

Retargeting (:mod:`posegpt.data.retarget`) puts each SMPL joint's world frame at
``G(t) = R(t) @ C``, ``R(t)`` the world frame of the BVH joint that drives it. ``C`` is a
property of the rig (how its joints' frames sit on the body), not of a clip, so it is found
once per rig, pooled over a whole library, and every clip of that library is retargeted
with the same ``C``: the same BVH pose maps to the same SMPL rotations in every clip.

A :class:`RigCalibration` holds, per SMPL joint, ``C`` and how it was found (the clips and
frames pooled, and the ``source``: the joint's bone with a measured twist, its bone with
the twist closest to its parent's frame where no frame bends the limb, or the constant of
the joint it follows), with the key of the rig it belongs to. It goes to JSON and back
exactly (floats are written as their shortest round-trip repr).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from posegpt.errors import BadInputError, ConfigError

# A stored C further than this from orthonormal (max |C^T C - I|) is a corrupt file.
ORTHONORMAL_TOLERANCE = 1e-6


@dataclass(frozen=True, eq=False)
class JointCalibration:
    """One SMPL joint's constant rotation ``rotation`` (3, 3) and what defined it."""

    rotation: np.ndarray
    clips: int
    frames: int
    source: str


@dataclass(frozen=True, eq=False)
class RigCalibration:
    """The constant rotations of one rig (``rig``, its name; ``rig_key``, a hash of the
    rig's joints, axes and calibration mode, so it is never applied to another rig)."""

    rig: str
    rig_key: str
    joints: dict[str, JointCalibration]

    @property
    def constants(self) -> dict[str, np.ndarray]:
        """SMPL joint name -> ``C`` (3, 3)."""
        return {name: joint.rotation for name, joint in self.joints.items()}

    @property
    def clips(self) -> int:
        """The number of clips pooled (the most any joint had)."""
        return max((joint.clips for joint in self.joints.values()), default=0)

    def to_json(self) -> dict[str, Any]:
        """A JSON-able dict (``from_json`` reads it back exactly)."""
        return {
            "rig": self.rig,
            "rig_key": self.rig_key,
            "joints": {
                name: {
                    "rotation": joint.rotation.tolist(),
                    "clips": joint.clips,
                    "frames": joint.frames,
                    "source": joint.source,
                }
                for name, joint in self.joints.items()
            },
        }

    @property
    def digest(self) -> str:
        """A short hash of the calibration's content (part of the prepared cache's key)."""
        blob = json.dumps(self.to_json(), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]

    @classmethod
    def from_json(cls, data: Any, where: str) -> RigCalibration:
        """A calibration from ``to_json``'s dict; BadInputError naming ``where`` otherwise."""
        try:
            joints = {
                str(name): _joint(record)
                for name, record in _mapping(data["joints"], "joints").items()
            }
            return cls(str(data["rig"]), str(data["rig_key"]), joints)
        except (KeyError, TypeError, ValueError) as err:
            raise BadInputError(f"{where}: not a rig calibration ({err})") from None

    def write(self, path: str | Path) -> Path:
        """Write the calibration as JSON to ``path``."""
        path = Path(path)
        path.write_text(json.dumps(self.to_json(), indent=1) + "\n")
        return path

    @classmethod
    def read(cls, path: str | Path) -> RigCalibration:
        """Read a calibration file: one :meth:`write` wrote, or the one preparing a BVH
        library stores beside its cache (the calibration under ``calibration``, with the
        key and manifest of the files it pooled); BadInputError naming it when unreadable."""
        try:
            data = json.loads(Path(path).read_text())
        except (OSError, ValueError) as err:
            raise BadInputError(f"{path}: unreadable rig calibration ({err})") from None
        if isinstance(data, dict) and "joints" not in data and "calibration" in data:
            data = data["calibration"]
        return cls.from_json(data, str(path))

    def check(self, rig: str, rig_key: str, where: str = "calibration") -> None:
        """Refuse to apply this calibration to another rig than its own."""
        if rig_key != self.rig_key:
            raise ConfigError(
                f"{where}: made for rig {self.rig!r} (key {self.rig_key}), not for rig "
                f"{rig!r} (key {rig_key}): its joints, axes or calibration mode differ"
            )


def _mapping(value: Any, what: str) -> Mapping:
    if not isinstance(value, Mapping):
        raise TypeError(f"{what} must be an object")
    return value


def _joint(record: Any) -> JointCalibration:
    record = _mapping(record, "a joint")
    rotation = np.asarray(record["rotation"], dtype=np.float64)
    if rotation.shape != (3, 3) or not np.isfinite(rotation).all():
        raise ValueError("a rotation must be 3 x 3 finite numbers")
    off = np.abs(rotation.T @ rotation - np.eye(3)).max()
    if off > ORTHONORMAL_TOLERANCE or np.linalg.det(rotation) < 0:
        raise ValueError("a rotation matrix is not a rotation")
    clips, frames = record["clips"], record["frames"]
    if any(isinstance(n, bool) or not isinstance(n, int) or n < 0 for n in (clips, frames)):
        raise ValueError("clips and frames must be counts")
    return JointCalibration(rotation, clips, frames, str(record["source"]))
