"""The real datasets on fixtures in their publishers' exact structure: preparation, clips
(labels, lengths, fps, orientation), the cache and its summary, the prepare command, and
a classifier and a VQ training a few steps on each."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from posegpt.body.kinematics import forward_kinematics_matrix
from posegpt.body.rotations import axis_angle_to_matrix
from posegpt.body.skeleton import smpl_skeleton
from posegpt.body.transforms import joints_heading, resample
from posegpt.cli.prepare import main as prepare_main
from posegpt.cli.train import train
from posegpt.data import preparation
from posegpt.data.babel import BABEL_CLASSES
from posegpt.data.datamodule import build_datamodule
from posegpt.data.humanact12 import COARSE_CLASSES, FINE_CLASSES, upright_joints
from posegpt.errors import ConfigError
from posegpt.utils.config import to_primitive
from tests.conftest import ROOT
from tests.fixtures.datasets import (
    GRAB_SEQUENCES,
    motion,
    write_babel,
    write_grab,
    write_grab_npz,
    write_humanact12,
)
from tests.helpers import raises_user_error

HEAD, PELVIS = smpl_skeleton().index("head"), smpl_skeleton().index("pelvis")


@pytest.fixture(scope="session")
def datasets(tmp_path_factory) -> dict:
    base = tmp_path_factory.mktemp("datasets")
    return {
        "babel": write_babel(base),
        "humanact12": write_humanact12(base),
        "grab": write_grab(base),
    }


def data_overrides(datasets: dict, name: str) -> list[str]:
    if name == "babel":
        b = datasets["babel"]
        return ["data=babel", f"data.root={b.root}", f"data.amass_root={b.amass_root}"]
    if name == "a2m":
        return [
            "data=humanact12",
            f"data.root={datasets['humanact12'].root}",
            "data.format=a2m_joints",
        ]
    return [f"data={name}", f"data.root={datasets[name].root}"]


def build(compose_cfg, datasets, name, *extra):
    cfg = compose_cfg("train", [*data_overrides(datasets, name), *extra])
    return build_datamodule(to_primitive(cfg.data))


def fk(clip) -> np.ndarray:
    aa = torch.from_numpy(clip.poses).view(-1, 24, 3)
    return forward_kinematics_matrix(axis_angle_to_matrix(aa), torch.from_numpy(clip.trans)).numpy()


def upright(joints: np.ndarray) -> bool:
    """A standing frame: the head well above the pelvis (y-up)."""
    return joints[0, HEAD, 1] - joints[0, PELVIS, 1] > 0.4


def resampled_joints(m, fps: float) -> np.ndarray:
    aa, trans = resample(
        torch.from_numpy(m.poses).view(-1, 24, 3), torch.from_numpy(m.trans), m.fps, fps
    )
    return forward_kinematics_matrix(axis_angle_to_matrix(aa), trans).numpy()


def on_floor(joints: np.ndarray) -> np.ndarray:
    """Joints (T, 24, 3) moved so that their lowest point is on y = 0, as prepared clips are."""
    return joints - np.array([0.0, joints[..., 1].min(), 0.0], dtype=joints.dtype)


def test_humanact12_poses_prepares_upright_labelled_clips(compose_cfg, datasets):
    dm = build(compose_cfg, datasets, "humanact12")
    dm.prepare_data()
    fixture = datasets["humanact12"]
    clips = {s: dm.load_split(s) for s in ("train", "val", "test")}
    assert [len(clips[s]) for s in clips] == [12, 12, 12]  # 3 per class: 1 / 1 / 1
    assert dm.class_names == list(COARSE_CLASSES) and dm.has_rotations
    for clip in clips["train"] + clips["val"] + clips["test"]:
        i = int(clip.name.rsplit("[", 1)[1][:-1])
        m = fixture.motions[i]
        assert clip.label == fixture.labels[i] and clip.fps == 20.0
        assert clip.num_frames == len(m.poses)
        joints = fk(clip)
        assert upright(joints)
        # the upside-down publisher frame is undone: the motion is the one written, put on
        # the floor (its lowest joint at y = 0)
        assert np.abs(joints - on_floor(m.joints())).max() < 1e-4
        assert abs(joints[..., 1].min()) < 1e-5
    summary = json.loads(dm.summary_path.read_text())
    assert summary["splits"]["train"] == {**summary["splits"]["train"], "kept": 12, "skipped": {}}


def test_humanact12_published_frame_is_turned_upright(shared_data):
    """The fixtures write HumanAct12 in the frame the code assumes; this checks that frame
    on published data: motions generated in HumanAct12's own frame (Action2Motion's VAE)
    have y down and face -z, and come out upright facing +z."""
    raw = np.load(shared_data / "action2motion" / "generated_joints.npy").reshape(-1, 24, 3)
    assert (raw[:, HEAD, 1] < raw[:, PELVIS, 1]).all()
    ours = upright_joints(raw)
    assert (ours[:, HEAD, 1] - ours[:, PELVIS, 1] > 0.3).all()
    assert (np.abs(joints_heading(torch.from_numpy(ours)).numpy()) < np.pi / 2).all()
    ankles, toes = (
        [smpl_skeleton().index(f"{s}_ankle") for s in ("left", "right")],
        [smpl_skeleton().index(f"{s}_foot") for s in ("left", "right")],
    )
    assert (ours[:, toes, 2] > ours[:, ankles, 2]).mean() > 0.95  # the feet point forward


def test_humanact12_a2m_joints_fine_classes(compose_cfg, datasets):
    dm = build(compose_cfg, datasets, "a2m", "data.num_classes=34")
    fixture = datasets["humanact12"]
    assert dm.class_names == list(FINE_CLASSES.values()) and not dm.has_rotations
    clips = [c for s in ("train", "val", "test") for c in dm.load_split(s)]
    assert len(clips) == len(fixture.motions)
    for clip in clips:
        stem = Path(clip.name).stem
        i = int(stem[stem.index("F") + 1 : stem.index("T")]) // 10  # as the fixture names them
        assert clip.label == list(FINE_CLASSES).index(fixture.codes[i]) and clip.joints_only
        assert (
            upright(clip.joints)
            and np.abs(clip.joints - on_floor(fixture.motions[i].joints())).max() < 1e-5
        )
    coarse = build(compose_cfg, datasets, "a2m")
    labels = sorted(c.label for s in ("train", "val", "test") for c in coarse.load_split(s))
    assert labels == sorted(fixture.labels)
    batch = next(iter(coarse.eval_dataloader("val")))
    assert batch.rot6d is None and batch.joints().shape[-2:] == (24, 3)
    with raises_user_error(ConfigError, "data.format=a2m_joints"):
        build(compose_cfg, datasets, "humanact12", "data.num_classes=34")


def test_babel_prepares_segments_into_multi_hot_chunks(compose_cfg, datasets):
    dm = build(compose_cfg, datasets, "babel")
    dm.prepare_data()
    fixture = datasets["babel"]
    train, val = dm.load_split("train"), dm.load_split("val")
    names = BABEL_CLASSES[:60]

    def labels(clip):
        return {names[i] for i in np.flatnonzero(clip.label)}

    got = sorted((c.name.split("#")[0], c.num_frames, tuple(sorted(labels(c)))) for c in train)
    assert got == sorted(
        [
            ("CMU/CMU/11/11_01_poses.npz", 64, ("walk",)),  # walk 0-3 s: 91 frames at 30 fps
            ("CMU/CMU/11/11_01_poses.npz", 27, ("walk",)),
            ("CMU/CMU/11/11_01_poses.npz", 43, ("turn", "walk")),  # 2.5-3.9 s
            ("KIT/KIT/3/jump01_poses.npz", 60, ("jump", "stand")),  # sequence annotation
            (
                "BioMotionLab_NTroje/BioMotionLab_NTroje/rub001/0001 treadmill_poses.npz",
                64,
                ("turn",),
            ),
            (
                "BioMotionLab_NTroje/BioMotionLab_NTroje/rub001/0001 treadmill_poses.npz",
                26,
                ("turn",),
            ),
        ]
    )
    assert all(c.fps == 30.0 and c.label.dtype == np.uint8 for c in train + val)
    assert len(val) == 3 and len(dm.load_split("test")) == 3  # test reads val.json
    # every clip is its stretch of the motion written (SMPL-H / SMPL-X, z-up, any rate)
    for clip in train + val:
        feat_p = clip.name.split("#")[0]
        lo, hi = (int(x) for x in clip.name.rsplit("[", 1)[1][:-1].split(":"))
        expected = resampled_joints(fixture.motions[feat_p], 30.0)[lo:hi]
        joints = fk(clip)
        assert np.abs(joints - expected).max() < 2e-3, clip.name
    assert upright(fk(train[0]))
    summary = json.loads(dm.summary_path.read_text())
    assert summary["splits"]["train"]["skipped"] == {"no BABEL-60 label": 1}
    assert summary["splits"]["train"]["kept"] == 6


def test_babel_120_extra_files_and_withheld_test_labels(compose_cfg, datasets, tmp_path):
    dm = build(
        compose_cfg,
        datasets,
        "babel",
        "data.num_classes=120",
        "data.files.train=[train.json,extra_train.json]",
        "data.files.test=[test.json]",
        f"data.cache_dir={tmp_path}",
    )
    assert len(dm.class_names) == 120 and dm.class_names[60] == "balance"
    dm.prepare_data()
    train = dm.load_split("train")
    # the extra file adds two annotators' copies of the jump sequence
    assert sum("jump01" in c.name for c in train) == 3 and train[0].label.shape == (120,)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["splits"]["test"]["kept"] == 0
    assert summary["splits"]["test"]["skipped"] == {
        "no annotation (BABEL withholds test labels)": 1
    }


def test_grab_prepares_intents_and_the_split_by_object(compose_cfg, datasets):
    dm = build(compose_cfg, datasets, "grab")
    dm.prepare_data()
    fixture = datasets["grab"]
    splits = {s: dm.load_split(s) for s in ("train", "val", "test")}
    objects = {
        s: sorted(Path(c.name).stem.split("_")[0] for c in clips) for s, clips in splits.items()
    }
    assert objects == {
        "train": ["airplane", "banana", "cubesmall", "cubesmall", "cup", "waterbottle"],
        "val": ["apple", "toothbrush"],
        "test": ["camera", "mug"],
    }
    intents = {
        Path(c.name).stem: dm.class_names[c.label] for clips in splits.values() for c in clips
    }
    assert intents == {
        "cubesmall_lift_1": "lift",
        "banana_pass_1": "pass",
        "cup_offhand_1": "offhand",
        "airplane_fly_1": "use",
        "cubesmall_lift_2": "lift",
        "waterbottle_pour_1": "use",
        "apple_lift": "lift",
        "toothbrush_brush_1": "use",
        "mug_pass_1": "pass",
        "camera_takepicture_1": "use",
    }
    assert len(intents) == len(GRAB_SEQUENCES)
    for clip in (c for clips in splits.values() for c in clips):
        m = fixture.motions[f"{Path(clip.name).parent.name}/{Path(clip.name).stem}"]
        assert clip.fps == 30.0 and clip.num_frames == 38  # 150 frames at 120 fps
        joints = fk(clip)
        assert upright(joints) and np.abs(joints - resampled_joints(m, 30.0)).max() < 2e-3


def test_cache_is_reused_and_rebuilt_when_sources_settings_or_code_change(
    compose_cfg, tmp_path, monkeypatch
):
    grab = write_grab(tmp_path / "src", frames=120)
    overrides = ["data=grab", f"data.root={grab.root}", f"data.cache_dir={tmp_path / 'cache'}"]
    dm = build_datamodule(to_primitive(compose_cfg("train", overrides).data))
    dm.prepare_data()
    first = dm.cache_path.stat().st_mtime_ns
    again = build_datamodule(to_primitive(compose_cfg("train", overrides).data))
    again.prepare_data()
    assert again.cache_path == dm.cache_path and again.cache_path.stat().st_mtime_ns == first
    # a source file removed: rebuilt without it
    (grab.root / "grab" / "s1" / "banana_pass_1.npz").unlink()
    again = build_datamodule(to_primitive(compose_cfg("train", overrides).data))
    assert len(again.load_split("train")) == 5
    # a subject unpacked later (GRAB comes one archive per subject): rebuilt with it
    write_grab_npz(grab.root / "grab" / "s3" / "cup_lift_1.npz", motion("bow", 120, 120.0, 9))
    again = build_datamodule(to_primitive(compose_cfg("train", overrides).data))
    assert len(again.load_split("train")) == 6
    # a setting changed: another cache beside it, and summary.json follows the one in use
    other = build_datamodule(to_primitive(compose_cfg("train", [*overrides, "data.fps=20"]).data))
    other.prepare_data()
    assert other.cache_path != dm.cache_path and dm.cache_path.exists()
    assert json.loads(other.summary_path.read_text())["cache"] == str(other.cache_path)
    assert sorted(p.name for p in (tmp_path / "cache").iterdir() if p.suffix == ".tmp") == []
    # back to the first settings: its cache is reused, and summary.json follows again
    before = dm.cache_path.stat().st_mtime_ns
    build_datamodule(to_primitive(compose_cfg("train", overrides).data)).prepare_data()
    assert dm.cache_path.stat().st_mtime_ns == before
    assert json.loads(dm.summary_path.read_text())["cache"] == str(dm.cache_path)
    # new preparation code: rebuilt in place
    monkeypatch.setattr(preparation, "_code_digest", lambda module_file: "another version")
    build_datamodule(to_primitive(compose_cfg("train", overrides).data)).prepare_data()
    assert dm.cache_path.stat().st_mtime_ns != before


def test_an_interrupted_preparation_leaves_no_cache(compose_cfg, tmp_path, monkeypatch):
    grab = write_grab(tmp_path / "src", frames=120)
    dm = build_datamodule(
        to_primitive(
            compose_cfg(
                "train", ["data=grab", f"data.root={grab.root}", f"data.cache_dir={tmp_path / 'c'}"]
            ).data
        )
    )
    import posegpt.data.clips as clips_module

    def crash(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(clips_module.np, "savez", crash)
    with pytest.raises(KeyboardInterrupt):
        dm.prepare_data()
    assert not (tmp_path / "c").exists() or list((tmp_path / "c").iterdir()) == []


def test_prepare_command_prints_the_summary_and_reports_bad_input(
    datasets, tmp_path, capsys, monkeypatch
):
    monkeypatch.chdir(ROOT)
    b = datasets["babel"]
    prepare_main(
        [
            "data=babel",
            f"data.root={b.root}",
            f"data.amass_root={b.amass_root}",
            f"paths.cache_dir={tmp_path}",
        ]
    )
    out = capsys.readouterr().out
    assert "train: 6 clips" in out and "1 no BABEL-60 label" in out
    assert (tmp_path / "babel" / "summary.json").is_file()
    # as a user runs it: one line and exit status 2
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "posegpt.cli.prepare",
            "data=grab",
            f"data.root={tmp_path / 'nowhere'}",
        ],
        cwd=ROOT,
        env={**os.environ, "POSEGPT_CACHE_DIR": str(tmp_path)},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert (
        proc.stderr.strip()
        .splitlines()[-1]
        .startswith(f"error: data.root={tmp_path / 'nowhere'}: no such folder")
    )
    assert "Traceback" not in proc.stderr


STEPS = [
    "logger=none",
    "trainer=cpu",
    "trainer.max_epochs=1",
    "trainer.limit_train_batches=2",
    "trainer.limit_val_batches=1",
    "trainer.num_sanity_val_steps=0",
    "data.batch_size=4",
    "data.eval_batch_size=8",
]
VQ = ["stage=vq", "data.seq_len=32", "~callbacks.reconstruction_videos"]


@pytest.mark.parametrize("name", ["humanact12", "a2m", "babel", "grab"])
def test_a_classifier_trains_on_each_dataset(compose_cfg, datasets, name):
    metrics = train(
        compose_cfg("train", [*data_overrides(datasets, name), *STEPS, "stage=classifier"])
    )
    assert np.isfinite(metrics["train/loss"]) and "val/accuracy" in metrics


@pytest.mark.parametrize("name", ["humanact12", "babel", "grab"])
def test_a_vq_trains_on_each_dataset(compose_cfg, datasets, name):
    metrics = train(compose_cfg("train", [*data_overrides(datasets, name), *STEPS, *VQ]))
    assert np.isfinite(metrics["train/loss"]) and metrics["val/mpjpe_mm"] > 0


def test_the_vq_refuses_joints_only_data_clearly(compose_cfg, datasets):
    with pytest.raises(ConfigError, match=r"joint positions only .* use data.format=poses"):
        train(compose_cfg("train", [*data_overrides(datasets, "a2m"), *STEPS, *VQ]))


def test_vq_evaluation_refuses_joints_only_data_clearly(compose_cfg, datasets, tmp_path, capsys):
    from posegpt.cli.eval import evaluate

    train(compose_cfg("train", [*data_overrides(datasets, "humanact12"), *STEPS, *VQ]))
    last = tmp_path / "run" / "checkpoints" / "last.ckpt"
    cfg = compose_cfg("eval", [f"ckpt={last}", *data_overrides(datasets, "a2m")], run="eval")
    with pytest.raises(SystemExit):
        evaluate(cfg)
    assert "joint positions only" in capsys.readouterr().err
    assert not (tmp_path / "eval" / "metrics.json").exists()


def test_sample_refuses_joints_only_data_clearly(compose_cfg, datasets, capsys):
    from posegpt.cli.sample import sample

    cfg = compose_cfg("sample", data_overrides(datasets, "a2m"), run="sample")
    with pytest.raises(SystemExit):
        sample(cfg)
    assert "joint positions only" in capsys.readouterr().err


def test_class_set_settings_are_checked(compose_cfg, datasets):
    with raises_user_error(ConfigError, r"data.class_names must be the names of grab's 4 classes"):
        build(compose_cfg, datasets, "grab", "data.class_names=[a,b,c,d]")
    with raises_user_error(ConfigError, r"data.num_classes for BABEL must be 60 .* or 120"):
        build(compose_cfg, datasets, "babel", "data.num_classes=7")
    with raises_user_error(ConfigError, r"data.format must be one of poses, a2m_joints"):
        build(compose_cfg, datasets, "humanact12", "data.format=joints")
    with raises_user_error(ConfigError, r"data.on_bad must be 'error' or 'skip', got 'skipp'"):
        build(compose_cfg, datasets, "grab", "data.on_bad=skipp")
