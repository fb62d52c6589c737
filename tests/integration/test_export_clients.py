"""Our BVH and glTF files in real clients: Blender (headless, its bundled importers) plays
them back to our joints within 1 mm, and the Khronos glTF validator finds no error.

Skipped where Blender or the validator is absent, unless POSEGPT_REQUIRE_BLENDER=1 or
POSEGPT_REQUIRE_GLTF_VALIDATOR=1 (set by .ci/run, which installs both), where that fails."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from posegpt.body import axis_angle_to_matrix, forward_kinematics_matrix, smpl_skeleton
from posegpt.export.bvh import write_bvh
from posegpt.export.gltf import Clip, write_glb
from tests.clients import require_client
from tests.clients.blender import Import, blender_joint_positions, missing_blender
from tests.clients.gltf_validator import missing_validator, validate_gltf

FPS = 20.0
MM = 1e-3


def motion(frames: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """A short random motion (large rotations, a joint at ZXY's gimbal lock) that walks."""
    generator = torch.Generator().manual_seed(seed)
    aa = 0.8 * torch.randn(frames, 24, 3, generator=generator)
    aa[1, 3] = torch.tensor([math.pi / 2, 0.0, 0.0])
    trans = torch.cumsum(0.05 * torch.randn(frames, 3, generator=generator), 0)
    return axis_angle_to_matrix(aa), trans


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """Two motions, as a BVH, a .glb each and one .glb holding both."""
    folder = tmp_path_factory.mktemp("clients")
    first, second = motion(12, 0), motion(7, 1)
    return {
        "motions": (first, second),
        "bvh": write_bvh(folder / "first.bvh", *first, FPS),
        "glb": write_glb(folder / "first.glb", [Clip("first", *first)], FPS),
        "both": write_glb(
            folder / "both.glb", [Clip("first", *first), Clip("second", *second)], FPS
        ),
    }


@pytest.fixture(scope="module")
def blender(files: dict) -> list[dict[str, np.ndarray]]:
    """Blender's joints of the BVH, the glb, and the second animation of the two-motion
    glb: one Blender process for the module."""
    require_client(missing_blender(), "POSEGPT_REQUIRE_BLENDER")
    imports = [
        Import(files["bvh"]),
        Import(files["glb"], FPS),
        Import(files["both"], FPS, "second"),
    ]
    return blender_joint_positions(imports)


def max_error(played: dict[str, np.ndarray], rotmat: torch.Tensor, trans: torch.Tensor) -> float:
    """The largest distance (metres) between a client's joints and our forward kinematics."""
    ours = forward_kinematics_matrix(rotmat.double(), trans.double()).numpy()
    names = smpl_skeleton().joint_names
    assert set(played) == set(names)
    assert all(played[name].shape == ours[:, 0].shape for name in names)
    return max(np.linalg.norm(played[n] - ours[:, j], axis=-1).max() for j, n in enumerate(names))


def test_blender_plays_our_bvh_to_our_joints(blender, files):
    assert max_error(blender[0], *files["motions"][0]) < MM


def test_blender_plays_our_glb_to_our_joints(blender, files):
    assert max_error(blender[1], *files["motions"][0]) < MM
    assert max_error(blender[2], *files["motions"][1]) < MM


@pytest.mark.parametrize("name", ["glb", "both"])
def test_the_khronos_validator_finds_no_issue(files, name):
    require_client(missing_validator(), "POSEGPT_REQUIRE_GLTF_VALIDATOR")
    report = validate_gltf(files[name])
    issues = report["issues"]
    assert issues["numErrors"] == 0, issues["messages"]
    assert issues["numWarnings"] == issues["numInfos"] == issues["numHints"] == 0, issues
    assert report["info"]["animationCount"] == (2 if name == "both" else 1)
    assert report["info"]["hasSkins"] and report["info"]["drawCallCount"] == 3
