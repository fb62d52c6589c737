"""Retargeting BVH rigs to SMPL: checked against the BVH's own forward kinematics on the
shared Bandai-Namco clips and on a CMU-style file, exactly on BVH files of SMPL motions our
exporter writes; one calibration per rig, pooled over a library."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from posegpt.body import axis_angle_to_matrix, forward_kinematics_matrix, smpl_skeleton
from posegpt.data.bvh import BvhMotion, read_bvh
from posegpt.data.calibration import RigCalibration
from posegpt.data.retarget import CalibrationSums, Rig, calibrate, retarget
from posegpt.data.retarget import _closest_rotation as closest_rotation
from posegpt.data.retarget import _closest_twist as closest_twist
from posegpt.data.retarget import _Posed as Posed
from posegpt.errors import BadInputError, ConfigError
from posegpt.export.bvh import write_bvh
from tests.fixtures.cmu import write_cmu_bvh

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


# --- one calibration per rig ---------------------------------------------------------------


def local_rotations(poses: np.ndarray) -> np.ndarray:
    return axis_angle_to_matrix(torch.from_numpy(poses).double().view(-1, 24, 3)).numpy()


def rotation_angles(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Degrees of the rotation between a and b (..., 3, 3)."""
    rel = np.einsum("...ji,...jk->...ik", a, b)
    cos = (np.trace(rel, axis1=-2, axis2=-1) - 1) / 2
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def bone_errors(motion: BvhMotion, rig: Rig, poses: np.ndarray, trans: np.ndarray) -> dict:
    """(parent, child) -> degrees per frame between the SMPL bone and the BVH bone, for the
    mapped bones that have a length in the BVH and are not proportion bones."""
    joints = joints_of(poses, trans)
    posed = Posed(motion, rig)
    out = {}
    for parent, child in mapped_bones(rig):
        theirs = posed.at(child) - posed.at(parent)
        if (parent, child) in PROPORTION_BONES or np.linalg.norm(theirs, axis=-1).min() < 1e-6:
            continue
        ours = joints[:, SKELETON.index(child)] - joints[:, SKELETON.index(parent)]
        out[(parent, child)] = angles(ours, theirs)
    return out


@pytest.fixture(scope="module")
def bandai_library(bandai_clips: list, bandai_rig: Rig) -> RigCalibration:
    """The Bandai rig's calibration pooled over the 30 shared clips."""
    sums = CalibrationSums(bandai_rig)
    for motion, _, _ in bandai_clips:
        sums.add(motion)
    return sums.calibration("the shared Bandai-Namco clips")


def bandai_motion(bandai_clips: list, stem: str) -> BvhMotion:
    return next(m for m, _, _ in bandai_clips if Path(m.path).stem == stem)


@needs_bandai
def test_the_same_pose_maps_alike_in_every_clip(bandai_clips, bandai_rig, bandai_library):
    """A frame of one clip inserted into another gives the same SMPL local rotations in
    both with the library's calibration (within 0.5 degrees; here to rounding); with each
    clip calibrated alone it did not (the elbows differ by more than 10 degrees)."""
    wave = bandai_motion(bandai_clips, "dataset-2_wave-left-hand_normal_001")
    walk = bandai_motion(bandai_clips, "dataset-2_walk_active_001")
    frame, at = 40, 30
    values = np.concatenate([walk.values[:at], wave.values[frame : frame + 1], walk.values[at:]])
    mixed = dataclasses.replace(walk, values=values, path="walk with a wave frame")
    differences = {}
    for name, calibration in (("library", bandai_library), ("per clip", None)):
        alone, _ = retarget(wave, bandai_rig, calibration)
        inside, _ = retarget(mixed, bandai_rig, calibration)
        differences[name] = rotation_angles(
            local_rotations(alone)[frame], local_rotations(inside)[at]
        )
    assert differences["library"].max() < 0.5
    elbows = [SKELETON.index(f"{side}_elbow") for side in ("left", "right")]
    assert differences["per clip"][elbows].max() > 10.0


@needs_bandai
def test_a_limb_that_never_bends_takes_the_library_twist(
    bandai_clips, bandai_rig, bandai_library
) -> None:
    """A clip whose left elbow is held straight (its rotation channels zeroed) defines no
    twist for the left arm. Alone, the arm's bones still follow the BVH's (the twist is the
    one closest to the parent's frame, not the identity local rotation that pointed this
    upper arm 80 degrees off); with the library's calibration the upper arm turns exactly
    as in the clip it came from, whose elbow bends."""
    wave = bandai_motion(bandai_clips, "dataset-2_wave-left-hand_normal_001")
    elbow = wave.index("LowerArm_L")
    first = sum(len(c) for c in wave.channels[:elbow])
    columns = [first + i for i, c in enumerate(wave.channels[elbow]) if c.endswith("rotation")]
    values = wave.values.copy()
    values[:, columns] = 0.0
    straight = dataclasses.replace(wave, values=values, path="straight elbow")
    sources = calibrate(straight, bandai_rig).joints
    assert "twist closest to left_collar's frame" in sources["left_shoulder"].source
    assert "twist closest to left_shoulder's frame" in sources["left_elbow"].source
    errors = bone_errors(straight, bandai_rig, *retarget(straight, bandai_rig))
    assert ("left_shoulder", "left_elbow") in errors and ("left_elbow", "left_wrist") in errors
    assert max(e.max() for e in errors.values()) < 1.0
    shoulder = SKELETON.index("left_shoulder")
    bent = local_rotations(retarget(wave, bandai_rig, bandai_library)[0])[:, shoulder]
    held = local_rotations(retarget(straight, bandai_rig, bandai_library)[0])[:, shoulder]
    assert rotation_angles(bent, held).max() < 1e-3


def test_pooled_sums_are_the_calibration_of_the_clips_end_to_end(tmp_path: Path) -> None:
    """Pooling two clips gives the calibration of one clip holding both clips' frames."""
    rig = Rig.from_file(RIGS / "cmu.yaml")
    first, second = (read_bvh(write_cmu_bvh(tmp_path / f"{s}.bvh", seed=s)) for s in (1, 2))
    sums = CalibrationSums(rig)
    sums.add(first)
    sums.add(second)
    pooled = sums.calibration("two clips")
    both = dataclasses.replace(first, values=np.concatenate([first.values, second.values]))
    reference = calibrate(both, rig)
    assert pooled.joints.keys() == reference.joints.keys()
    for name, joint in pooled.joints.items():
        assert np.abs(joint.rotation - reference.joints[name].rotation).max() < 1e-9, name
        assert (joint.clips, joint.frames) == (2, 120)


def test_closest_twist_and_rotation_against_a_search() -> None:
    """The fallbacks' closed forms: the twist (about a bone mapped onto its target) and the
    rotation that maximize trace(m @ C), against a fine search over the same family."""
    rng = np.random.default_rng(0)
    for _ in range(5):
        m = rng.standard_normal((3, 3))
        u1, w1 = rng.standard_normal(3), rng.standard_normal(3)
        best = closest_twist(u1, w1, m)
        assert np.allclose(best @ (u1 / np.linalg.norm(u1)), w1 / np.linalg.norm(w1))
        axis = w1 / np.linalg.norm(w1)
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        searched = max(
            np.trace(m @ (np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * k @ k) @ best)
            for a in np.linspace(-np.pi, np.pi, 3601)
        )
        assert np.trace(m @ best) >= searched - 1e-9
        rotation = closest_rotation(m)
        assert np.allclose(rotation.T @ rotation, np.eye(3)) and np.linalg.det(rotation) > 0
        others = axis_angle_to_matrix(torch.from_numpy(rng.standard_normal((2000, 3)))).numpy()
        assert np.trace(m @ rotation) >= np.einsum("ij,nji->n", m, others).max()


# --- a CMU-style rig: bones of no length ---------------------------------------------------


@pytest.fixture(scope="module")
def cmu_motion(tmp_path_factory: pytest.TempPathFactory) -> BvhMotion:
    return read_bvh(write_cmu_bvh(tmp_path_factory.mktemp("cmu") / "cmu.bvh"))


def test_a_cmu_style_rig_comes_out_upright_and_exact(cmu_motion: BvhMotion) -> None:
    """The CMU rig maps spine1 to LowerBack, which sits on Hips (as Neck sits on Spine1):
    the pelvis' bone walks on to Spine. Every mapped bone with a length points along the
    BVH's within 1 degree in every frame, and the feet stay below the pelvis, the head
    above it (mapping spine1 so once turned the body upside down)."""
    rig = Rig.from_file(RIGS / "cmu.yaml")
    assert rig.joints["spine1"] == "LowerBack"
    poses, trans = retarget(cmu_motion, rig)
    errors = bone_errors(cmu_motion, rig, poses, trans)
    assert len(errors) == 17
    assert max(e.max() for e in errors.values()) < 1.0
    joints = joints_of(poses, trans)
    pelvis = joints[:, SKELETON.index("pelvis"), 1]
    feet = ("left_ankle", "right_ankle", "left_foot", "right_foot")
    assert (joints[:, [SKELETON.index(n) for n in feet], 1].max(1) < pelvis - 0.5).all()
    assert (joints[:, SKELETON.index("head"), 1] > pelvis + 0.4).all()
    assert calibrate(cmu_motion, rig).joints["pelvis"].source.startswith("bone to Spine,")


def test_a_bone_with_no_length_and_nothing_after_it_is_refused(cmu_motion: BvhMotion) -> None:
    """Mapping the hand to LeftFingerBase (on the wrist, nothing mapped after it) leaves the
    wrist's bone without a direction: one line naming the file, rig, joint and the fix."""
    cfg = {**Rig.from_file(RIGS / "cmu.yaml").__dict__}
    cfg["joints"] = {**cfg["joints"], "left_hand": "LeftFingerBase"}
    with pytest.raises(BadInputError) as err:
        retarget(cmu_motion, Rig.from_config(cfg))
    assert str(err.value) == (
        f"{cmu_motion.path}: rig 'cmu': left_wrist's bone (LeftHand -> LeftFingerBase) has "
        "no length, nor has any joint after it along the chain: map left_hand to a BVH "
        "joint away from LeftHand"
    )


def test_a_calibration_round_trips_and_belongs_to_its_rig(tmp_path, cmu_motion) -> None:
    """Written and read back, a calibration retargets exactly as before; applied to another
    rig, or read from a file that is not one, it is refused naming the file."""
    rig = Rig.from_file(RIGS / "cmu.yaml")
    calibration = calibrate(cmu_motion, rig)
    back = RigCalibration.read(calibration.write(tmp_path / "c.json"))
    assert back.digest == calibration.digest and back.rig == "cmu"
    assert all(np.array_equal(back.constants[n], c) for n, c in calibration.constants.items())
    assert np.array_equal(retarget(cmu_motion, rig, back)[0], retarget(cmu_motion, rig)[0])
    other = Rig.from_config({**rig.__dict__, "name": "cmu", "up": "z", "forward": "-y"})
    with pytest.raises(ConfigError, match=r"made for rig 'cmu' \(key \w+\), not for rig 'cmu'"):
        retarget(cmu_motion, other, back)
    (tmp_path / "bad.json").write_text('{"rig": "cmu", "rig_key": "x", "joints": {"a": 1}}')
    with pytest.raises(BadInputError, match=r"bad\.json: not a rig calibration"):
        RigCalibration.read(tmp_path / "bad.json")
