"""The command-line entry points, run as a user runs them, on tiny settings."""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pygltflib
import pytest

from posegpt.data.bvh import read_bvh
from posegpt.sampling.foot_lock import foot_lock
from tests.conftest import ROOT, TINY_DATA
from tests.fixtures.cmu import write_cmu_bvh


def cli(script: str, *args: str, env: dict, timeout: int = 240) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, script, *args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.fixture
def env(tmp_path: Path, cache_dir: Path) -> dict:
    return {
        **os.environ,
        "WANDB_MODE": "disabled",
        "POSEGPT_LOG_DIR": str(tmp_path / "logs"),
        "POSEGPT_CACHE_DIR": str(cache_dir),
    }


def test_train_eval_sample_end_to_end(tmp_path, env, compose_cfg):
    run = tmp_path / "run"
    proc = cli(
        "train.py",
        "stage=classifier",
        "data=synthetic",
        "model=tiny",
        *TINY_DATA,
        "trainer=cpu",
        "trainer.max_epochs=2",
        "trainer.limit_train_batches=3",
        f"hydra.run.dir={run}",
        env=env,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (run / "checkpoints" / "last.ckpt").is_file() and (run / "metrics.csv").is_file()
    assert "best checkpoint" in proc.stderr + proc.stdout
    summary = json.loads((run / "summary.json").read_text())
    assert "val/accuracy" in summary["metrics"]

    out = tmp_path / "eval"
    proc = cli(
        "eval.py",
        f"ckpt={run / 'checkpoints' / 'last.ckpt'}",
        "split=test",
        f"hydra.run.dir={out}",
        env=env,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert json.loads((out / "metrics.json").read_text())["split"] == "test"

    # sample.py in-process (test_vq_then_prior_then_sample_end_to_end runs it as a process)
    from posegpt.cli.sample import sample

    samples = tmp_path / "samples"
    cfg = compose_cfg(
        "sample", [*TINY_DATA, "num_samples=2", "action=wave", "render=none", f"out={samples}"]
    )
    with np.load(sample(cfg)) as data:
        assert data["joints"].shape[0] == 2 and data["action"].tolist() == [4, 4]


def test_user_errors_are_one_line_with_nonzero_exit(tmp_path, env, compose_cfg, user_error):
    """As a user sees it (a process: the last line of stderr, exit 2, no traceback), then the
    same handler in-process for train.py's and sample.py's own checks."""
    from posegpt.cli.sample import sample
    from posegpt.cli.train import train_main

    proc = cli("eval.py", f"ckpt={tmp_path / 'missing.ckpt'}", env=env)
    assert proc.returncode == 2
    assert (
        proc.stderr.strip().splitlines()[-1]
        == f"error: ckpt={tmp_path / 'missing.ckpt'}: no such file"
    )
    assert "Traceback" not in proc.stderr
    for run, cfg, message in (
        (
            train_main,
            compose_cfg("train", ["data.batch_size=0", "trainer.max_epochs=1"]),
            "error: data.batch_size must be positive, got 0",
        ),
        (
            sample,
            compose_cfg("sample", [*TINY_DATA, "action=fly", f"out={tmp_path / 'x'}"]),
            "action='fly': unknown; actions: walk, run",
        ),
    ):
        assert message in user_error(run, cfg), message


@pytest.mark.slow
def test_runs_started_in_the_same_second_get_their_own_dirs(tmp_path, env):
    args = ["train.py", "debug=fast_dev_run", *TINY_DATA]
    procs = [
        subprocess.Popen(
            [sys.executable, *args],
            cwd=ROOT,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for _ in range(2)
    ]
    started = time.time()
    errors = [p.communicate(timeout=240)[1] for p in procs]
    assert all(p.returncode == 0 for p in procs), errors
    runs = sorted((tmp_path / "logs" / "train" / "classifier").iterdir())
    assert len(runs) == 2, runs
    ids = [r.name.rsplit("-", 1)[1] for r in runs]  # <date>_<time>-<per-process id>
    assert ids[0] != ids[1] and all(len(i) == 8 for i in ids)
    assert time.time() - started < 240


@pytest.mark.slow  # 8 s; the sweeps' tests run multiruns in the default suite
def test_multirun_gives_every_job_its_own_dir(tmp_path, env):
    proc = cli("train.py", "-m", "debug=fast_dev_run", *TINY_DATA, "seed=1,2", env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    sweeps = list((tmp_path / "logs" / "train" / "classifier").glob("multirun-*"))
    assert len(sweeps) == 1
    assert sorted(p.name for p in sweeps[0].iterdir() if p.is_dir()) == ["0", "1"]
    assert (sweeps[0] / "multirun.yaml").is_file()


def test_vq_then_prior_then_sample_end_to_end(
    tmp_path, env, compose_cfg, user_error, monkeypatch, tiny_vq_ckpt
):
    """The session's tiny VQ (conftest.TINY_VQ, trained by train.py's own function), then
    train.py for a prior over it and sample.py, as processes, then sample.py in-process."""
    prior_run = tmp_path / "prior"
    proc = cli(
        "train.py",
        *TINY_DATA,
        "stage=prior",
        "model=tiny",
        f"vq_ckpt={tiny_vq_ckpt}",
        "trainer=cpu",
        "trainer.max_epochs=1",
        "trainer.limit_train_batches=3",
        "trainer.num_sanity_val_steps=0",
        "data.seq_len=32",
        "data.token_copies=2",
        "logger=csv",
        "callbacks.sample_videos.every_n_epochs=0",
        f"hydra.run.dir={prior_run}",
        env=env,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((prior_run / "summary.json").read_text())
    assert {"val/loss", "val/token_accuracy", "val/perplexity"} <= summary["metrics"].keys()

    clip = tmp_path / "clip.npz"
    rng = np.random.default_rng(0)
    poses = (0.2 * rng.standard_normal((12, 72))).astype(np.float32)
    walk = np.cumsum(0.02 * rng.standard_normal((12, 3)), 0)
    trans = (walk + np.array([0.0, 0.9, 0.0])).astype(np.float32)
    np.savez(clip, poses=poses, trans=trans)
    out = tmp_path / "samples"
    proc = cli(
        "sample.py",
        f"ckpt={prior_run / 'checkpoints' / 'last.ckpt'}",
        "action=jump",
        "num_samples=2",
        "length=23",
        f"observed={clip}",
        "observed_frames=5",
        "sampling.temperature=0.9",
        "sampling.top_k=20",
        "sampling.top_p=0.9",
        "seed=3",
        "format=bvh",
        "rig=cmu",
        f"rig_reference={write_cmu_bvh(tmp_path / 'cmu.bvh')}",
        f"out={out}",
        env=env,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    with np.load(out / "samples.npz") as data:
        assert data["joints"].shape == (2, 23, 24, 3) and data["joints"].dtype == np.float32
        assert data["poses"].shape == (2, 23, 72) and data["trans"].shape == (2, 23, 3)
        assert data["action"].tolist() == [2, 2] and data["length"].tolist() == [23, 23]
        assert float(data["fps"]) == 20.0
        assert np.array_equal(data["trans"][:, :5], np.broadcast_to(trans[:5], (2, 5, 3)))
        assert np.allclose(data["poses"][:, :5], poses[:5], atol=1e-5)
    names = sorted(p.name for p in out.iterdir())
    assert names == [
        "sample_000_jump.bvh",
        "sample_000_jump.cmu.bvh",
        "sample_000_jump.gif",
        "sample_001_jump.bvh",
        "sample_001_jump.cmu.bvh",
        "sample_001_jump.gif",
        "samples.npz",
    ]
    bvh = (out / "sample_000_jump.bvh").read_text()
    assert bvh.startswith("HIERARCHY\nROOT pelvis") and "Frames: 23" in bvh
    on_rig = read_bvh(out / "sample_000_jump.cmu.bvh")
    assert on_rig.joint_names == read_bvh(tmp_path / "cmu.bvh").joint_names
    assert on_rig.num_frames == 23
    # in process (no interpreter start-up): from scratch, every action in turn
    from posegpt.cli.sample import sample

    prior = prior_run / "checkpoints" / "last.ckpt"
    scratch = tmp_path / "scratch"
    cfg = compose_cfg("sample", [f"ckpt={prior}", "num_samples=3", "render=none", f"out={scratch}"])
    with np.load(sample(cfg)) as data:
        assert data["action"].tolist() == [0, 1, 2] and data["joints"].shape == (3, 32, 24, 3)
        plain = data["joints"]
    # foot_lock=true: the same motions through posegpt.sampling.foot_lock (spied on: this
    # briefly trained prior's motions may plant no foot), only the legs below the hips re-posed
    calls = []

    def spy(rotmat, trans, fps, **kwargs):
        calls.append((tuple(rotmat.shape), fps, kwargs))
        return foot_lock(rotmat, trans, fps, **kwargs)

    monkeypatch.setattr("posegpt.stages.generation.foot_lock", spy)
    lock = [f"ckpt={prior}", "num_samples=3", "render=none", "foot_lock=true"]
    cfg = compose_cfg("sample", [*lock, f"out={tmp_path / 'lock'}"])
    with np.load(sample(cfg)) as data:
        legs = [4, 5, 7, 8, 10, 11]  # knees, ankles, toes
        body = [j for j in range(24) if j not in legs]
        np.testing.assert_allclose(data["joints"][:, :, body], plain[:, :, body], atol=1e-5)
    assert calls == [((3, 32, 24, 3, 3), 20.0, {"fixed": 0})]
    # past the 32 trained frames: sliding windows; and a sequence of actions after 5 observed
    cfg = compose_cfg("sample", [f"ckpt={prior}", "num_samples=2", "length=100", "render=none"])
    with np.load(sample(cfg)) as data:
        assert data["joints"].shape == (2, 100, 24, 3) and np.isfinite(data["joints"]).all()
    sequence = tmp_path / "sequence"
    cfg = compose_cfg(
        "sample",
        [
            f"ckpt={prior}",
            "num_samples=2",
            "actions=[walk:40,run:1s,jump:12]",
            f"observed={clip}",
            "observed_frames=5",
            "render=none",
            "format=bvh",
            f"out={sequence}",
        ],
    )
    with np.load(sample(cfg)) as data:
        assert data["joints"].shape == (2, 77, 24, 3) and data["action"].tolist() == [0, 0]
        assert data["frame_action"].shape == (2, 77)
        assert data["frame_action"][0, :45].tolist() == [0] * 45  # observed + walk
        assert data["frame_action"][0, 45:65].tolist() == [1] * 20
        assert data["frame_action"][0, 65:].tolist() == [2] * 12
        assert data["segment_start"].tolist() == [0, 45, 65] * 2
        assert np.array_equal(data["trans"][:, :5], np.broadcast_to(trans[:5], (2, 5, 3)))
    assert "Frames: 77" in (sequence / "sample_000_walk.bvh").read_text()
    # format=glb: a .glb per motion, or one samples.glb with an animation per motion
    for layout, files in (
        ("per_motion", ["sample_000_walk.glb", "sample_001_run.glb"]),
        ("one_file", ["samples.glb"]),
    ):
        out = tmp_path / layout
        args = ["num_samples=2", "length=21", "render=none"]
        cfg = compose_cfg(
            "sample", [f"ckpt={prior}", *args, "format=glb", f"glb_layout={layout}", f"out={out}"]
        )
        sample(cfg)
        assert sorted(p.name for p in out.iterdir()) == [*files, "samples.npz"]
        animations = [
            (a.name, gltf.accessors[a.samplers[0].input].count)
            for gltf in (pygltflib.GLTF2.load(out / name) for name in files)
            for a in gltf.animations
        ]
        assert animations == [("sample_000_walk", 21), ("sample_001_run", 21)]
    for overrides, message in (
        ([f"ckpt={tiny_vq_ckpt}"], "VQStage checkpoint cannot generate"),
        ([f"ckpt={prior}", "sampling.guidance=-1"], "sampling.guidance must be non-negative"),
        ([f"ckpt={prior}", "length=20000"], "length=20000 exceeds max_length=12000 frames"),
        ([f"ckpt={prior}", "actions=[walk:10,fly:2s]"], "actions: 'fly:2s': action='fly'"),
        ([f"ckpt={prior}", "actions=[walk:0]"], "the duration must be at least one frame"),
        ([f"ckpt={prior}", "actions=[walk:10]", "length=20"], "give actions=[...] or action="),
        ([f"ckpt={prior}", "actions=[walk:10000,run:3000]"], "13000 frames in all"),
        ([f"ckpt={prior}", "observed_frames=3"], "observed_frames needs observed="),
        ([f"ckpt={prior}", "action=[walk,run]"], "this data has one label per clip"),
        ([f"ckpt={prior}", "sampling.top_p=0"], "sampling.top_p must be in"),
        # windows of the trained 32 frames with 16 of context: a switch can start from 16 at most
        (
            [f"ckpt={prior}", "actions=[walk:40,run:20]", "switch_context=24"],
            "switch_context=24 must be from 1 to the context (16 frames)",
        ),
        ([f"ckpt={prior}", "actions=[walk:40,run:20]", "switch_context=0"], "switch_context=0"),
        (
            [f"ckpt={prior}", "format=glb", "length=0"],
            "error: length must be a number of frames, at least 1 (or null); got 0\n",
        ),
        ([f"ckpt={prior}", "format=glb", "length=-3"], "length must be a number of frames"),
        ([f"ckpt={prior}", "format=glb", "glb_layout=zip"], "glb_layout must be per_motion or"),
        ([f"ckpt={prior}", "format=fbx"], "format must be npz, bvh or glb; got 'fbx'"),
    ):
        cfg = compose_cfg("sample", [*overrides, "render=none", f"out={tmp_path / 'x'}"])
        assert message in user_error(sample, cfg), message


@pytest.mark.parametrize(
    "override, message",
    [
        (
            "model.vq.trajectory=sideways",
            "model.vq.trajectory must be one of position, velocity, heading",
        ),
        ("model.vq.downsample=3", "model.vq.downsample must be 1, 2, 4 or 8, got 3"),
        ("model.vq.quantizer.update=adam", "quantizer.update must be 'ema' or 'loss'"),
    ],
)
def test_bad_model_values_are_one_line_and_exit_2(compose_cfg, user_error, override, message):
    """A model's own check of a config value (raised inside Hydra's instantiate) reaches the
    user as one line and exit status 2, not Hydra's "Error in call to target" (train.py's
    handler in-process; test_user_errors_are_one_line_with_nonzero_exit runs one as a
    process)."""
    from posegpt.cli.train import train_main

    cfg = compose_cfg("train", ["stage=vq", *TINY_DATA, override, "trainer.max_epochs=1"])
    err = user_error(train_main, cfg)
    assert err.strip().splitlines()[-1].startswith(f"error: {message}")
    assert "Error in call to target" not in err and "Traceback" not in err


class _RunsCode:
    """Pickled, it would call ``Path.touch`` on load: what a crafted checkpoint does."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def test_a_checkpoint_that_would_run_code_is_refused_in_one_line(
    tmp_path, env, compose_cfg, user_error
):
    """Refused with exit 2, one line naming the file, nothing run, and never torch's advice
    to load it with weights_only=False: sample.py as a process, demo.py's and eval.py's
    entries in-process (the same handler)."""
    import torch

    from posegpt.cli.demo import demo
    from posegpt.cli.eval import evaluate

    marker, ckpt = tmp_path / "ran", tmp_path / "crafted.ckpt"
    torch.save({"state_dict": {}, "payload": _RunsCode(marker)}, ckpt)
    proc = cli("sample.py", f"ckpt={ckpt}", env=env)
    assert proc.returncode == 2, proc.stderr[-2000:]
    outputs = [proc.stderr]
    for run, name in ((demo, "demo"), (evaluate, "eval")):
        outputs.append(user_error(run, compose_cfg(name, [f"ckpt={ckpt}"])))
    for err in outputs:
        assert (
            err.strip().splitlines()[-1].startswith(f"error: ckpt={ckpt}: not a plain checkpoint")
        )
        assert "weights_only" not in err and "Traceback" not in err
    assert not marker.exists()
