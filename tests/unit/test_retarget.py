"""Retargeting BVH rigs to SMPL: checked against the BVH's own forward kinematics on the
shared Bandai-Namco clips, and exactly on BVH files of SMPL motions our exporter writes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from posegpt.body import axis_angle_to_matrix, forward_kinematics_matrix, smpl_skeleton
from posegpt.data.bvh import read_bvh
from posegpt.data.retarget import Rig, retarget
from posegpt.data.retarget import _Posed as Posed
from posegpt.errors import BadInputError, ConfigError
from posegpt.export.bvh import write_bvh

ROOT = Path(__file__).resolve().parents[2]
RIGS = ROOT / "conf" / "data" / "rig"
BANDAI = ROOT.parent / "shared" / "data" / "bandai_namco_2" / "data"
needs_bandai = pytest.mark.skipif(
    not BANDAI.is_dir(), reason=f"the shared Bandai-Namco sample is absent ({BANDAI})"
)
SKELETON = smpl_skeleton()

# Bones that are offsets fixed by the body's proportions, not segments a joint rotates:
# the pelvis to the hips and the chest to the collars. Bandai's hips sit 2 cm below its
# pelvis joint, SMPL's 9 cm, so these point differently by a constant angle (about 35
# degrees at the hips) that no rotation of the pelvis can remove without tilting the spine.
PROPORTION_BONES = {
    ("pelvis", "left_hip"),
    ("pelvis", "right_hip"),
    ("spine2", "left_collar"),
    ("spine2", "right_collar"),
}


def joints_of(poses: np.ndarray, trans: np.ndarray) -> np.ndarray:
    rot = axis_angle_to_matrix(torch.from_numpy(poses).double().view(-1, 24, 3))
    return forward_kinematics_matrix(rot, torch.from_numpy(trans).double()).numpy()


def mapped_bones(rig: Rig) -> list[tuple[str, str]]:
    """(parent, child) SMPL joints, both mapped: the parent is the nearest mapped ancestor."""
    bones = []
    for j, name in enumerate(SKELETON.joint_names):
        parent = SKELETON.parents[j]
        while parent >= 0 and SKELETON.joint_names[parent] not in rig.joints:
            parent = SKELETON.parents[parent]
        if parent >= 0 and name in rig.joints:
            bones.append((SKELETON.joint_names[parent], name))
    return bones


def angles(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    cos = (a * b).sum(-1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


@pytest.fixture(scope="module")
def bandai_rig() -> Rig:
    return Rig.from_file(RIGS / "bandai_namco.yaml")


@pytest.fixture(scope="module")
def bandai_clips(bandai_rig: Rig) -> list[tuple]:
    """(motion, poses, trans) of every shared clip."""
    if not BANDAI.is_dir():
        pytest.skip(f"the shared Bandai-Namco sample is absent ({BANDAI})")
    out = []
    for path in sorted(BANDAI.glob("*.bvh")):
        motion = read_bvh(path)
        out.append((motion, *retarget(motion, bandai_rig)))
    assert len(out) == 30
    return out


@needs_bandai
def test_bandai_bones_follow_the_bvh(bandai_clips: list, bandai_rig: Rig) -> None:
    """Every mapped SMPL bone points along its BVH bone (mean <= 5, p99 <= 15 degrees over
    all frames of the 30 clips); the proportion bones keep one constant angle."""
    segment, proportion = [], {bone: [] for bone in PROPORTION_BONES}
    for motion, poses, trans in bandai_clips:
        joints = joints_of(poses, trans)
        posed = Posed(motion, bandai_rig)
        for parent, child in mapped_bones(bandai_rig):
            ours = joints[:, SKELETON.index(child)] - joints[:, SKELETON.index(parent)]
            theirs = posed.at(child) - posed.at(parent)
            if np.linalg.norm(theirs, axis=-1).min() < 1e-6:
                continue  # an End Site joint at its parent: no bone
            if (parent, child) in PROPORTION_BONES:
                proportion[(parent, child)].append(angles(ours, theirs))
            else:
                segment.append(angles(ours, theirs))
    segment = np.concatenate(segment)
    assert len(segment) > 30 * 100 * 12
    assert segment.mean() <= 5.0 and np.percentile(segment, 99) <= 15.0
    for bone, values in proportion.items():
        per_clip_spread = max(float(v.std()) for v in values)
        assert per_clip_spread < 0.5, bone


@needs_bandai
def test_bandai_feet_on_the_floor_and_no_flips(bandai_clips: list, bandai_rig: Rig) -> None:
    """In the frames where the BVH's toes are planted (within 3 cm of their lowest and
    slower than 0.2 m/s), the lowest SMPL foot joint is within 3 cm of the floor; the root
    never turns more than 30 degrees between two frames."""
    feet = [SKELETON.index(n) for n in ("left_ankle", "right_ankle", "left_foot", "right_foot")]
    heights, jumps = [], []
    for motion, poses, trans in bandai_clips:
        joints = joints_of(poses, trans)
        toes = np.stack([Posed(motion, bandai_rig).at(n) for n in ("left_foot", "right_foot")], 1)
        lift = toes[..., 1] - toes[..., 1].min(0)
        speed = np.linalg.norm(np.diff(toes[..., [0, 2]], axis=0), axis=-1) * motion.fps
        planted = ((lift[1:] < 0.03) & (speed < 0.2)).any(1)
        heights.append(joints[1:][planted][:, feet, 1].min(-1))
        root = axis_angle_to_matrix(torch.from_numpy(poses[:, :3]).double()).numpy()
        rel = np.einsum("tji,tjk->tik", root[:-1], root[1:])
        jumps.append(
            np.degrees(np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)))
        )
    heights = np.concatenate(heights)
    assert len(heights) > 1000
    assert heights.min() >= -1e-6 and heights.max() <= 0.03
    assert np.concatenate(jumps).max() <= 30.0


@needs_bandai
def test_bandai_sides_and_turns(bandai_clips: list) -> None:
    """Left stays left: the left-hand contents raise the left wrist, turning left raises
    the heading (towards +x, the actor's left), walking goes forward (+z when facing +z)."""
    for motion, poses, trans in bandai_clips:
        name = Path(motion.path).stem
        joints = joints_of(poses, trans)
        left, right = (joints[:, SKELETON.index(f"{s}_wrist"), 1].mean() for s in ("left", "right"))
        if "left-hand" in name:
            assert left > right + 0.2, name
        if "right-hand" in name:
            assert right > left + 0.2, name
        facing = axis_angle_to_matrix(torch.from_numpy(poses[:, :3]).double()).numpy()[:, :, 2]
        heading = np.unwrap(np.arctan2(facing[:, 0], facing[:, 2]))
        if "turn-left" in name:
            assert heading[-1] - heading[0] > np.radians(45), name
        if "turn-right" in name:
            assert heading[-1] - heading[0] < -np.radians(45), name
        if name.startswith(("dataset-2_walk_", "dataset-2_run_")):
            step = np.diff(joints[:, 0], axis=0) * motion.fps
            forward = (step[:, [0, 2]] * facing[1:, [0, 2]]).sum(-1)
            assert forward.mean() > 0.5, name  # m/s along the facing direction


def smpl_motion(frames: int = 40, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """A smooth random SMPL motion: local rotations (T, 24, 3, 3) and translation."""
    g = torch.Generator().manual_seed(seed)
    t = torch.linspace(0, 1, frames, dtype=torch.float64)[:, None, None]
    amp, phase = torch.rand(2, 1, 24, 3, generator=g, dtype=torch.float64)
    aa = 0.6 * amp * torch.sin(2 * np.pi * t + 6 * phase)
    trans = torch.cat([t[:, 0] * 0.5, 0.1 * torch.sin(4 * t[:, 0]), t[:, 0]], -1)
    return axis_angle_to_matrix(aa), trans


def test_smpl_rig_round_trip_is_exact(tmp_path: Path) -> None:
    """A BVH our exporter writes, read back and retargeted with the SMPL rig, gives the
    same joints (up to the per-clip floor), in metres, from the rest calibration."""
    rotmat, trans = smpl_motion()
    path = write_bvh(tmp_path / "m.bvh", rotmat, trans, fps=20.0, scale=100.0)
    rig = Rig.from_config({**Rig.from_file(RIGS / "smpl.yaml").__dict__, "unit_m": 0.01})
    poses, out_trans = retarget(read_bvh(path), rig)
    expected = forward_kinematics_matrix(rotmat, trans).numpy()
    got = joints_of(poses, out_trans)
    shift = got - expected
    assert np.abs(shift - shift[:1, :1]).max() < 1e-4
    assert np.allclose(shift[..., [0, 2]], 0.0, atol=1e-4)
    assert abs(got[..., 1].min()) < 1e-6


def test_motion_calibration_on_the_smpl_rig(tmp_path: Path) -> None:
    """Calibrating from the motion (the method for rigs like Bandai's) on an SMPL BVH puts
    every bone where it was; the joints come back to a few millimetres."""
    rotmat, trans = smpl_motion(frames=60, seed=1)
    path = write_bvh(tmp_path / "m.bvh", rotmat, trans, fps=20.0)
    rig = Rig.from_config({**Rig.from_file(RIGS / "smpl.yaml").__dict__, "calibrate": "motion"})
    poses, out_trans = retarget(read_bvh(path), rig)
    expected = forward_kinematics_matrix(rotmat, trans).numpy()
    got = joints_of(poses, out_trans)
    for parent, child in mapped_bones(rig):
        p, c = SKELETON.index(parent), SKELETON.index(child)
        assert angles(got[:, c] - got[:, p], expected[:, c] - expected[:, p]).max() < 0.5
    rel = (got - got[:, :1]) - (expected - expected[:, :1])
    assert np.linalg.norm(rel, axis=-1).mean() < 0.005


class Turned:
    """The same motion as a file written in other axes and units: every joint's frame and
    position expressed in them (what a z-up exporter of the same rig would write)."""

    def __init__(self, motion, turn: np.ndarray, scale: float) -> None:
        self.motion, self.turn, self.scale = motion, turn, scale

    def __getattr__(self, name: str):
        return getattr(self.motion, name)

    def world_transforms(self, joints=None) -> tuple[np.ndarray, np.ndarray]:
        rot, pos = self.motion.world_transforms(joints)
        turned = np.einsum("ij,tkjl,ml->tkim", self.turn, rot, self.turn)
        return turned, pos @ self.turn.T * self.scale


@pytest.mark.parametrize("calibrate", ["rest", "motion"])
def test_rig_axes_and_units_change_the_frame(tmp_path: Path, calibrate: str) -> None:
    """A rig's up/forward axes and unit turn the file's frame into ours: the motion written
    z-up, facing -y, in millimetres gives the same SMPL motion as y-up, facing +z, metres."""
    rotmat, trans = smpl_motion(frames=20, seed=2)
    motion = read_bvh(write_bvh(tmp_path / "m.bvh", rotmat, trans, fps=20.0))
    rig = Rig.from_config({**Rig.from_file(RIGS / "smpl.yaml").__dict__, "calibrate": calibrate})
    to_zup = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # y -> z, z -> -y
    zup = Rig.from_config({**rig.__dict__, "up": "z", "forward": "-y", "unit_m": 0.001})
    poses_a, trans_a = retarget(motion, rig)
    poses_b, trans_b = retarget(Turned(motion, to_zup, 1000.0), zup)
    assert np.abs(joints_of(poses_a, trans_a) - joints_of(poses_b, trans_b)).max() < 1e-6
    assert np.allclose(zup.frame @ to_zup, np.eye(3))


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"joints": {"pelvis": "Hips"}}, "joints must map left_hip"),
        ({"joints": {"tail": "Tail"}}, "unknown SMPL joints ['tail']"),
        ({"up": "w"}, "up='w'"),
        ({"up": "y", "forward": "-y"}, "not orthogonal"),
        ({"unit_m": -1}, "unit_m must be a positive number"),
        ({"calibrate": "guess"}, "calibrate='guess'"),
        ({"scale": 2}, "unknown keys ['scale']"),
        ({"unit_m": "abc"}, "unit_m must be a positive number, got 'abc'"),
        ({"unit_m": None}, "unit_m must be a positive number, got None"),
        ({"joints": {"neck": ["Neck", "Head"]}}, "neck must name one BVH joint each"),
        ({"joints": {"spine1": None}}, "joints must map spine1"),
    ],
)
def test_bad_rig_files_name_the_key(change: dict, message: str) -> None:
    cfg = {k: v for k, v in Rig.from_file(RIGS / "bandai_namco.yaml").__dict__.items()}
    cfg.update(change)
    if "joints" in change and "pelvis" not in change["joints"]:
        cfg["joints"] = {**Rig.from_file(RIGS / "bandai_namco.yaml").joints, **change["joints"]}
    with pytest.raises(ConfigError, match="rig 'bandai_namco'") as err:
        Rig.from_config(cfg)
    assert message in str(err.value)


def test_a_bvh_without_the_rigs_joints_is_refused(tmp_path: Path) -> None:
    rotmat, trans = smpl_motion(frames=5)
    motion = read_bvh(write_bvh(tmp_path / "smpl.bvh", rotmat, trans, fps=20.0))
    with pytest.raises(
        BadInputError, match=r"smpl\.bvh: joints \[.*'Hips'.*\] of rig 'bandai_namco'"
    ):
        retarget(motion, Rig.from_file(RIGS / "bandai_namco.yaml"))
