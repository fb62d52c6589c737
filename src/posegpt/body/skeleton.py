"""The SMPL 24-joint skeleton (names, parents, neutral rest offsets) from the package asset."""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache
from importlib import resources

import torch

NUM_JOINTS = 24
# The colour of each side of the body (Skeleton.side) wherever a body is drawn: the GIF
# renderings' bones and the glTF export's body.
SIDE_COLOURS = {"left": "#1f77b4", "right": "#d62728", "center": "#555555"}


@dataclass(frozen=True)
class Skeleton:
    """A kinematic tree: joint names, parent indices (-1 for the root) and rest offsets.

    ``offsets[0]`` is the absolute rest position of the root; ``offsets[j]`` for j > 0 is
    the rest position of joint j relative to its parent. Parents precede children.
    """

    joint_names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: torch.Tensor
    provenance: str

    @property
    def num_joints(self) -> int:
        return len(self.parents)

    def index(self, name: str) -> int:
        """Index of a joint by name (KeyError names the joint when unknown)."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise KeyError(
                f"unknown joint {name!r}; joints: {', '.join(self.joint_names)}"
            ) from None

    def rest_joints(self) -> torch.Tensor:
        """(J, 3) absolute rest joint positions."""
        joints = [self.offsets[0]]
        for j in range(1, self.num_joints):
            joints.append(joints[self.parents[j]] + self.offsets[j])
        return torch.stack(joints)

    def mirror_permutation(self) -> list[int]:
        """Index map that swaps every left_* joint with its right_* twin."""
        perm = []
        for name in self.joint_names:
            if name.startswith("left_"):
                twin = "right_" + name[5:]
            elif name.startswith("right_"):
                twin = "left_" + name[6:]
            else:
                twin = name
            perm.append(self.index(twin))
        return perm

    def side(self, joint: int) -> str:
        """'left', 'right' or 'center', from the joint's name."""
        name = self.joint_names[joint]
        return name.split("_")[0] if name.startswith(("left_", "right_")) else "center"


@cache
def smpl_skeleton() -> Skeleton:
    """The SMPL neutral skeleton (y-up, metres, facing +z; left is +x).

    Cached for the process, so its offsets are made outside inference mode whatever the
    first caller's mode: a sampler's first call must not leave tensors that training's
    autograd then refuses."""
    text = resources.files("posegpt.body").joinpath("assets/smpl_skeleton.json").read_text()
    data = json.loads(text)
    with torch.inference_mode(False):
        offsets = torch.tensor(data["offsets"], dtype=torch.float32)
    if offsets.shape != (NUM_JOINTS, 3) or len(data["parents"]) != NUM_JOINTS:
        raise ValueError("smpl_skeleton.json: expected 24 joints with (24, 3) offsets")
    return Skeleton(
        joint_names=tuple(data["joint_names"]),
        parents=tuple(data["parents"]),
        offsets=offsets,
        provenance=data["provenance"],
    )
