"""Our BVH and glTF files in real clients: Blender (headless, its bundled importers) plays
them back to our joints within 1 mm, and the Khronos glTF validator finds no error.

Skipped where Blender or the validator is absent, unless POSEGPT_REQUIRE_BLENDER=1 or
POSEGPT_REQUIRE_GLTF_VALIDATOR=1 (set by .ci/run, which installs both), where that fails.
The slow test renders three frames of a sample's .glb in Blender beside its GIF's
(``pytest -m slow -k renders``; POSEGPT_RENDER_DIR=<folder> keeps the PNGs)."""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
import torch

from posegpt.body import axis_angle_to_matrix, forward_kinematics_matrix, smpl_skeleton
from posegpt.data.bvh import read_bvh
from posegpt.data.retarget import Rig, calibrate
from posegpt.export.bvh import write_bvh
from posegpt.export.gltf import Clip, write_glb
from posegpt.export.rig_bvh import RigTarget
from posegpt.export.rig_choice import rig_keys
from tests.clients import require_client
from tests.clients.blender import (
    Import,
    blender_joint_positions,
    blender_render_glb,
    missing_blender,
)
from tests.clients.gltf_validator import missing_validator, validate_gltf
from tests.conftest import TINY_DATA
from tests.fixtures.cmu import UNIT_M, write_cmu_bvh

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
    """Two motions, as a BVH, a .glb each and one .glb holding both; and a BVH of another
    rig (CMU's layout: other names, Euler order and unit, bones of no length)."""
    folder = tmp_path_factory.mktemp("clients")
    first, second = motion(12, 0), motion(7, 1)
    return {
        "motions": (first, second),
        "bvh": write_bvh(folder / "first.bvh", *first, FPS),
        "cmu": write_cmu_bvh(folder / "cmu.bvh", frames=10),
        "rig": rig_target().write(folder / "first.cmu.bvh", *first, FPS),
        "glb": write_glb(folder / "first.glb", [Clip("first", *first)], FPS),
        "both": write_glb(
            folder / "both.glb", [Clip("first", *first), Clip("second", *second)], FPS
        ),
    }


@pytest.fixture(scope="module")
def blender(files: dict) -> list[dict[str, np.ndarray]]:
    """Blender's joints of the BVH, the glb, the second animation of the two-motion glb
    and the CMU BVH: one Blender process for the module."""
    require_client(missing_blender(), "POSEGPT_REQUIRE_BLENDER")
    imports = [
        Import(files["bvh"]),
        Import(files["glb"], FPS),
        Import(files["both"], FPS, "second"),
        Import(files["cmu"]),
        Import(files["rig"]),
    ]
    return blender_joint_positions(imports)


def rig_target() -> RigTarget:
    """The CMU-style rig (conf/data/rig/cmu.yaml) with a fixture clip as its reference."""
    with tempfile.TemporaryDirectory() as tmp:
        reference = read_bvh(write_cmu_bvh(Path(tmp) / "reference.bvh", frames=40, seed=3))
    rig = Rig.from_config(rig_keys("cmu"))
    return RigTarget(rig, reference, calibrate(reference, rig))


def flexion(upper: np.ndarray, hinge: np.ndarray, lower: np.ndarray) -> np.ndarray:
    """Degrees between the bones upper -> hinge and hinge -> lower (0: straight)."""
    a, b = hinge - upper, lower - hinge
    cos = (a * b).sum(-1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def max_error(played: dict[str, np.ndarray], rotmat: torch.Tensor, trans: torch.Tensor) -> float:
    """The largest distance (metres) between a client's joints and our forward kinematics."""
    ours = forward_kinematics_matrix(rotmat.double(), trans.double()).numpy()
    names = smpl_skeleton().joint_names
    assert set(played) == set(names)
    assert all(played[name].shape == ours[:, 0].shape for name in names)
    return max(np.linalg.norm(played[n] - ours[:, j], axis=-1).max() for j, n in enumerate(names))


def test_blender_plays_our_bvh_to_our_joints(blender, files):
    assert max_error(blender[0], *files["motions"][0]) < MM


def test_blender_plays_another_rigs_bvh_to_its_joints(blender, files):
    """The harness reads any BVH: a CMU-style rig's joints as our BVH reader places them."""
    motion = read_bvh(files["cmu"])
    _, positions = motion.world_transforms()
    played = blender[3]
    assert set(played) == set(motion.joint_names)
    worst = max(
        np.linalg.norm(played[name] - positions[:, j], axis=-1).max()
        for j, name in enumerate(motion.joint_names)
    )
    assert worst * UNIT_M < MM


def test_blender_plays_motion_written_onto_a_rig_with_its_knees_and_elbows(blender, files):
    """SMPL motion written onto the CMU-style rig (export.rig_bvh): Blender plays it to the
    joints our reader gives it within 1 mm, and its knee and elbow flexion is the SMPL
    motion's within 1 degree."""
    written = read_bvh(files["rig"])
    _, positions = written.world_transforms()
    played = blender[4]
    assert set(played) == set(written.joint_names)
    for j, name in enumerate(written.joint_names):
        assert np.linalg.norm(played[name] - positions[:, j], axis=-1).max() * UNIT_M < MM
    rig = Rig.from_config(rig_keys("cmu"))
    world = {s: played[b] @ rig.frame.T * rig.unit_m for s, b in rig.joints.items()}
    rotmat, trans = files["motions"][0]
    smpl = forward_kinematics_matrix(rotmat.double(), trans.double()).numpy()
    index = {n: j for j, n in enumerate(smpl_skeleton().joint_names)}
    for side in ("left", "right"):
        for upper, hinge, lower in (("hip", "knee", "ankle"), ("shoulder", "elbow", "wrist")):
            names = [f"{side}_{n}" for n in (upper, hinge, lower)]
            ours = flexion(*(smpl[:, index[n]] for n in names))
            theirs = flexion(*(world[n] for n in names))
            assert np.abs(ours - theirs).max() < 1.0, names[1]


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


def side_pixels(image: np.ndarray) -> tuple[int, int]:
    """Pixels of the left (blue) and right (red) colours of the body in an RGB image."""
    r, g, b = (image[..., k].astype(int) for k in range(3))
    return int(((b > r + 60) & (b > g + 10)).sum()), int(((r > b + 60) & (r > g + 60)).sum())


@pytest.mark.slow
def test_blender_renders_the_body_as_the_gif_shows_it(compose_cfg, tmp_path):
    """sample.py format=glb render=gif; three frames of its .glb rendered by Blender
    (Workbench) from the GIF's view, beside the GIF's own frames."""
    require_client(missing_blender(), "POSEGPT_REQUIRE_BLENDER")
    from posegpt.cli.sample import sample

    out = Path(os.environ.get("POSEGPT_RENDER_DIR") or tmp_path / "render")
    overrides = [*TINY_DATA, "num_samples=1", "action=walk", "format=glb", "render=gif"]
    with np.load(sample(compose_cfg("sample", [*overrides, f"out={out}"]))) as data:
        joints, fps = data["joints"][0, : int(data["length"][0])], float(data["fps"])
    frames = [0, len(joints) // 2, len(joints) - 1]
    # The GIF's framing (posegpt.viz.skeleton.SkeletonRenderer): the ground the motion
    # covers, at least 2 m across, and its height.
    ground = joints[..., [0, 2]].reshape(-1, 2)
    middle = (ground.max(0) + ground.min(0)) / 2
    half = max(1.0, float(np.abs(ground - middle).max()) + 0.2)
    height = max(2.0, float(joints[..., 1].max()) + 0.1)
    centre = [middle[0], height / 2, middle[1]]
    pngs = blender_render_glb(
        out / "sample_000_walk.glb", fps, frames, out, centre, max(2 * half, height)
    )
    gif = iio.imread(out / "sample_000_walk.gif", index=None)
    rendered = [iio.imread(png)[..., :3] for png in pngs]
    for index, image in zip(frames, rendered, strict=True):
        iio.imwrite(out / f"gif_frame_{index:03d}.png", gif[index][..., :3])
        left, right = side_pixels(image)
        assert left > 100 and right > 100, (index, left, right)
    assert not np.array_equal(rendered[0], rendered[-1]), "the body did not move"
