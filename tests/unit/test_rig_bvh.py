"""Writing SMPL motion onto a rig (posegpt.export.rig_bvh): BVH -> SMPL -> the same rig's
BVH lands every mapped joint where it was, on the shared Bandai-Namco clips and on the
CMU-style fixture; the file keeps the reference's skeleton and parses with bvhio; the
choice of rig, reference and calibration (posegpt.export.rig_choice) and its errors."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from posegpt.body import axis_angle_to_matrix
from posegpt.data.bvh import BvhError, BvhMotion, read_bvh
from posegpt.data.calibration import RigCalibration
from posegpt.data.retarget import CalibrationSums, Rig, calibrate, retarget
from posegpt.errors import BadInputError, ConfigError
from posegpt.export.bvh import write_bvh
from posegpt.export.rig_bvh import RigTarget, mapped_agreement
from posegpt.export.rig_choice import RIG_DIR, rig_keys, rig_target
from tests.fixtures.cmu import write_cmu_bvh
from tests.unit.test_bvh_reader import bvhio_world_positions, random_smpl_motion

CM, DEGREES = 0.01, 1.0  # the round trip's tolerances: 1 cm, 1 degree


def to_smpl(motion: BvhMotion, rig: Rig, calibration: RigCalibration | None):
    """SMPL local rotations (T, 24, 3, 3) and root translation (T, 3) of a BVH motion."""
    poses, trans = retarget(motion, rig, calibration)
    rotmat = axis_angle_to_matrix(torch.from_numpy(poses).double().view(-1, 24, 3))
    return rotmat, torch.from_numpy(trans).double()


def round_trip(motion: BvhMotion, target: RigTarget, path: Path, calibration) -> BvhMotion:
    """``motion`` to SMPL and back onto ``target``'s rig, written to ``path`` and read back."""
    rotmat, trans = to_smpl(motion, target.rig, calibration)
    return read_bvh(target.write(path, rotmat, trans, motion.fps))


def assert_same_skeleton(written: BvhMotion, reference: BvhMotion) -> None:
    assert written.joint_names == reference.joint_names
    assert written.parents == reference.parents
    assert written.channels == reference.channels
    np.testing.assert_allclose(written.offsets, reference.offsets, atol=1e-6)
    assert written.end_sites.keys() == reference.end_sites.keys()


@pytest.fixture(scope="module")
def cmu_rig() -> Rig:
    return Rig.from_config(rig_keys("cmu"))


@pytest.fixture(scope="module")
def cmu(tmp_path_factory: pytest.TempPathFactory) -> BvhMotion:
    return read_bvh(write_cmu_bvh(tmp_path_factory.mktemp("cmu") / "cmu.bvh", frames=90))


def test_cmu_round_trip_lands_every_mapped_joint(cmu, cmu_rig, tmp_path):
    calibration = calibrate(cmu, cmu_rig)
    target = RigTarget(cmu_rig, cmu, calibration)
    written = round_trip(cmu, target, tmp_path / "out.bvh", calibration)
    assert_same_skeleton(written, cmu)
    assert written.num_frames == cmu.num_frames and written.fps == pytest.approx(cmu.fps)
    positions, bones = mapped_agreement(cmu, written, cmu_rig)
    assert positions.shape == (90, len(cmu_rig.joints))
    assert positions.max() < CM and bones.max() < DEGREES
    # the joints SMPL does not drive (hip joints, Neck1, fingers) keep the reference's pose
    for name in ("LHipJoint", "Neck1", "LThumb", "RightFingerBase"):
        j = cmu.index(name)
        np.testing.assert_allclose(
            written.local_transforms([j])[0], cmu.local_transforms([j])[0][:1].repeat(90, 0)
        )
    # an independent parser reads it, with the joints where ours puts them
    theirs = bvhio_world_positions(tmp_path / "out.bvh", [0, 45, 89])
    np.testing.assert_allclose(theirs, written.world_transforms()[1][[0, 45, 89]], atol=1e-3)


def test_a_rest_calibrated_rig_round_trips_our_smpl_export(tmp_path):
    # rig=smpl (calibrate: rest) takes no calibration: C is the file's axes
    rotmat, trans = random_smpl_motion(20, seed=2)
    source = read_bvh(write_bvh(tmp_path / "smpl.bvh", rotmat, trans, fps=30))
    rig = Rig.from_config(rig_keys("smpl"))
    written = round_trip(source, RigTarget(rig, source), tmp_path / "out.bvh", None)
    assert_same_skeleton(written, source)
    positions, bones = mapped_agreement(source, written, rig)
    assert positions.max() < CM and bones.max() < DEGREES


def test_unmapped_joints_keep_a_posed_reference_and_the_mapped_ones_compensate(
    cmu, cmu_rig, tmp_path
):
    # a reference whose hip joints and Neck1 are turned: the mapped joints below them are
    # solved against those frames, so every mapped joint still gets its world rotation
    values = cmu.values.copy()
    first = np.cumsum([0, *(len(c) for c in cmu.channels)])
    for name, angles in (("LHipJoint", (20, -10, 5)), ("Neck1", (0, 15, -25))):
        j = cmu.index(name)
        values[0, first[j] : first[j] + 3] = angles
    reference = dataclasses.replace(cmu, values=values[:1])
    calibration = calibrate(cmu, cmu_rig)
    written = round_trip(cmu, RigTarget(cmu_rig, reference, calibration), tmp_path / "o.bvh", None)
    mapped = [cmu.index(b) for b in cmu_rig.joints.values()]
    np.testing.assert_allclose(
        written.world_transforms(mapped)[0], cmu.world_transforms(mapped)[0], atol=1e-6
    )
    j = cmu.index("LHipJoint")
    np.testing.assert_allclose(written.values[:, first[j] : first[j] + 3], [[20, -10, 5]] * 90)


@pytest.fixture(scope="module")
def bandai(shared_data: Path) -> tuple[Rig, list[BvhMotion], RigCalibration]:
    """The Bandai rig, the 30 shared clips and the calibration pooled over them."""
    folder = shared_data / "bandai_namco_2" / "data"
    if not folder.is_dir():
        pytest.skip(f"the shared Bandai-Namco sample is absent ({folder})")
    rig = Rig.from_config(rig_keys("bandai_namco"))
    clips = [read_bvh(p) for p in sorted(folder.glob("*.bvh"))]
    sums = CalibrationSums(rig)
    for clip in clips:
        sums.add(clip)
    return rig, clips, sums.calibration("the shared Bandai-Namco clips")


@pytest.mark.parametrize("reference", ["itself", "the first clip"])
def test_bandai_round_trip_lands_every_mapped_joint(bandai, tmp_path, reference):
    rig, clips, calibration = bandai
    assert len(clips) == 30
    worst_cm, worst_degrees = 0.0, 0.0
    for clip in clips:
        target = RigTarget(rig, clip if reference == "itself" else clips[0], calibration)
        written = round_trip(clip, target, tmp_path / "out.bvh", calibration)
        assert_same_skeleton(written, target.reference)
        positions, bones = mapped_agreement(clip, written, rig)
        worst_cm = max(worst_cm, positions.max() / CM)
        worst_degrees = max(worst_degrees, bones.max())
    assert worst_cm < 1.0 and worst_degrees < DEGREES, (worst_cm, worst_degrees)


def test_bvhio_reads_a_bandai_file(bandai, tmp_path):
    rig, clips, calibration = bandai
    written = round_trip(clips[0], RigTarget(rig, clips[0], calibration), tmp_path / "b.bvh", None)
    theirs = bvhio_world_positions(tmp_path / "b.bvh", [0, 10])
    np.testing.assert_allclose(theirs, written.world_transforms()[1][[0, 10]], atol=1e-3)


def test_a_reference_without_a_mapped_joint_or_pelvis_positions_is_refused(cmu, cmu_rig):
    calibration = calibrate(cmu, cmu_rig)
    renamed = dataclasses.replace(
        cmu, joint_names=tuple("Knee" if n == "LeftLeg" else n for n in cmu.joint_names)
    )
    with pytest.raises(BadInputError, match=r"joints \['LeftLeg'\] of rig 'cmu' are not in"):
        RigTarget(cmu_rig, renamed, calibration)
    columns = cmu.channels[0][3:]
    no_positions = dataclasses.replace(
        cmu, channels=(columns, *cmu.channels[1:]), values=cmu.values[:, 3:]
    )
    with pytest.raises(BadInputError, match="Hips drives the pelvis but has no Xposition"):
        RigTarget(cmu_rig, no_positions, calibration)


def library_data(root: Path, cache: Path) -> dict:
    """A data=bvh config of a CMU-rig library under ``root`` (as a checkpoint stores it)."""
    return {
        "_target_": "posegpt.data.bvh_library.BvhDataModule",
        "root": str(root),
        "cache_dir": str(cache),
        "rig": rig_keys("cmu"),
        "class_names": ["walk"],
        "fps": 20.0,
        "seq_len": 16,
        "label_pattern": "(?P<label>[^_]+)(_.*)?",
    }


def test_the_trained_rig_takes_its_library_calibration(tmp_path, cmu_rig):
    root = tmp_path / "library"
    for seed in range(2):
        write_cmu_bvh(root / f"walk_{seed}.bvh", frames=40, seed=seed)
    data = library_data(root, tmp_path / "cache")
    pooled = rig_target("cmu", None, data)  # no stored calibration yet: pooled, stored
    stored = tmp_path / "cache" / "calibration-cmu.json"
    assert stored.is_file() and pooled.reference.path == str(root / "walk_0.bvh")
    library = RigCalibration.read(stored)
    assert library.clips == 2
    for name, c in library.constants.items():
        np.testing.assert_array_equal(pooled.constants[name], c)
    for path in root.iterdir():  # the library gone, its stored calibration still serves
        path.unlink()
    reference = write_cmu_bvh(tmp_path / "ref.bvh", frames=20, seed=5)
    kept = rig_target("cmu", str(reference), data)
    for name, c in library.constants.items():
        np.testing.assert_array_equal(kept.constants[name], c)
    stored.unlink()
    with pytest.raises(ConfigError, match="the calibration of rig 'cmu' the prior was trained"):
        rig_target("cmu", str(reference), data)
    # the calibration a checkpoint stores serves with neither the library nor the cache
    from_ckpt = rig_target("cmu", str(reference), data, calibration=library.to_json())
    for name, c in library.constants.items():
        np.testing.assert_array_equal(from_ckpt.constants[name], c)
    other_rig = {**library.to_json(), "rig_key": "0" * 16}
    with pytest.raises(ConfigError, match="the checkpoint.s calibration: made for rig"):
        rig_target("cmu", str(reference), data, calibration=other_rig)
    # another rig than the prior's: calibrated from its reference alone
    alone = rig_target("cmu", str(reference), None)
    expected = calibrate(read_bvh(reference), cmu_rig).constants
    for name, c in expected.items():
        np.testing.assert_array_equal(alone.constants[name], c)


def test_sample_refuses_bad_rig_requests_in_one_line(compose_cfg, tmp_path, user_error, cmu):
    from posegpt.cli.sample import sample

    broken = tmp_path / "broken.bvh"
    text = Path(cmu.path).read_text().splitlines()
    assert text[4].strip().startswith("CHANNELS 6")
    text[4] = text[4].replace("CHANNELS 6", "CHANNELS 5")
    broken.write_text("\n".join(text) + "\n")
    cases = (
        (["rig=cmu", f"rig_reference={broken}"], f"{broken}:5: CHANNELS says 5 but names 6"),
        (["rig=bandai_namco", f"rig_reference={cmu.path}"], "of rig 'bandai_namco' are not in"),
        (["rig=nonesuch"], "rig=nonesuch: no such rig (a rig of conf/data/rig/: bandai_namco"),
        (["rig=cmu"], "rig=cmu: no reference BVH of the rig"),
    )
    for overrides, message in cases:
        cfg = compose_cfg("sample", ["format=bvh", "render=none", *overrides])
        lines = user_error(sample, cfg).strip().splitlines()
        assert len(lines) == 1 and message in lines[0], lines
    cfg = compose_cfg("sample", ["rig=cmu", "render=none"])
    lines = user_error(sample, cfg).strip().splitlines()
    assert len(lines) == 1 and "rig=cmu writes BVH files of the rig: set format=bvh" in lines[0]


def test_a_rig_name_that_is_no_file_name_is_refused(cmu_rig):
    keys = {**dataclasses.asdict(cmu_rig), "name": "../up"}
    with pytest.raises(ConfigError, match="rig '../up': name must be letters"):
        Rig.from_config(keys)


def test_a_relative_reference_is_the_rig_files_neighbour(tmp_path):
    rig_file = tmp_path / "rigs" / "mine.yaml"
    rig_file.parent.mkdir()
    rig_file.write_text((RIG_DIR / "cmu.yaml").read_text() + "reference: clips/one.bvh\n")
    assert rig_keys(str(rig_file))["reference"] == str(tmp_path / "rigs" / "clips" / "one.bvh")


def test_a_broken_reference_names_its_file_and_line(tmp_path):
    path = tmp_path / "bad.bvh"
    path.write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n")
    with pytest.raises(BvhError, match=rf"^{path}:4: OFFSET needs 3 numbers"):
        rig_target("cmu", str(path), None)


def test_the_demo_offers_the_rig_of_a_bvh_library_prior(compose_cfg, tmp_path, caplog):
    from posegpt.cli.demo import demo_rig

    cfg = compose_cfg("demo")
    assert demo_rig(cfg, None) is None  # a prior of SMPL data: the SMPL skeleton only
    root = tmp_path / "library"
    write_cmu_bvh(root / "walk_0.bvh", frames=30)
    data = library_data(root, tmp_path / "cache")
    target = demo_rig(cfg, data)
    assert target.rig.name == "cmu" and target.reference.path == str(root / "walk_0.bvh")
    (tmp_path / "cache" / "calibration-cmu.json").unlink()
    (root / "walk_0.bvh").unlink()
    assert demo_rig(cfg, data) is None
    assert (
        "demo: no BVH downloads of the prior's rig: demo.rig=cmu: no reference BVH" in caplog.text
    )
