"""stage=vq end to end on tiny settings, and the paper / official sizes on one step."""

import csv
import json
import math

import pytest
import torch
from omegaconf import OmegaConf

from posegpt.body import axis_angle_to_rot6d
from posegpt.body.kinematics import forward_kinematics_matrix
from posegpt.cli.eval import evaluate
from posegpt.cli.train import train
from posegpt.data.batch import MotionBatch
from posegpt.errors import ConfigError
from posegpt.metrics.motion_quality import motion_quality
from posegpt.metrics.reconstruction import ReconstructionError
from posegpt.stages.base import run_test_step
from posegpt.stages.loading import load_stage
from posegpt.stages.prior import PriorStage
from posegpt.stages.vq import VQStage, target_joints
from posegpt.utils.config import build_module
from tests.conftest import TINY_DATA
from tests.fixtures.smpl import write_fake_smpl
from tests.integration.test_eval_protocol import REAL_SKATING_RATIO

VQ_FAST = [
    *TINY_DATA,
    "stage=vq",
    "logger=csv",
    "trainer=cpu",
    "trainer.max_epochs=2",
    "trainer.limit_train_batches=4",
    "trainer.num_sanity_val_steps=0",
    "trainer.log_every_n_steps=1",
    "data.seq_len=32",
    "callbacks.reconstruction_videos.every_n_epochs=1",
    "callbacks.reconstruction_videos.num_samples=1",
]


def test_vq_stage_trains_logs_renders_and_round_trips(compose_cfg, tmp_path, capsys):
    metrics = train(compose_cfg("train", VQ_FAST))
    run = tmp_path / "run"
    for key in (
        "val/mpjpe_mm",
        "val/mpjpe_aligned_mm",
        "val/root_mm",
        "val/codebook_usage",
        "val/perplexity",
        "train/loss",
        "train/loss_rot",
        "train/loss_trans",
        "train/loss_joints",
        "train/loss_quant",
    ):
        assert key in metrics, key
    assert 0.0 <= metrics["val/codebook_usage"] <= 1.0 and metrics["val/mpjpe_mm"] > 0
    with open(run / "metrics.csv") as f:
        assert "train/lr" in next(csv.reader(f))
    assert sorted(p.name for p in (run / "videos").glob("*.gif")) == [
        "recon_epoch000_0.gif",
        "recon_epoch001_0.gif",
    ]
    stage, config = load_stage(run / "checkpoints" / "last.ckpt")
    assert isinstance(stage, VQStage) and bool(stage.net.stats_ready)
    assert config["model"]["vq"]["quantizer"]["num_codebooks"] == 2
    rot6d = axis_angle_to_rot6d(0.2 * torch.randn(2, 32, 24, 3))
    batch = MotionBatch(
        rot6d,
        torch.zeros(2, 32, 3),
        torch.ones(2, 32, dtype=torch.bool),
        torch.zeros(2).long(),
        torch.full((2,), 32),
        torch.arange(2),
        20.0,
    )
    indices, mask = stage.encode(batch)
    assert indices.shape == (2, 16, 2) and indices.max() < 64 and mask.all()
    rotmat, trans = stage.decode(indices, mask, 32)
    assert rotmat.shape == (2, 32, 24, 3, 3) and trans.shape == (2, 32, 3)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["best_checkpoint"].endswith(".ckpt")

    # eval.py ckpt=<vq ckpt> on the validation split gives the last epoch's val metrics
    out = tmp_path / "eval"
    last = run / "checkpoints" / "last.ckpt"
    results = evaluate(
        compose_cfg("eval", [f"ckpt={last}", "split=val", "device=cpu", f"out={out}"])
    )
    for key in ("mpjpe_mm", "mpjpe_aligned_mm", "root_mm", "codebook_usage", "perplexity"):
        assert results[key] == pytest.approx(metrics[f"val/{key}"], rel=1e-4), key
    written = json.loads((out / "metrics.json").read_text())
    assert list(written["per_class"]) == config["data"]["class_names"]
    per_class = [row for row in written["per_class"].values() if row["clips"]]
    assert sum(row["clips"] for row in per_class) == written["num_clips"] > 0
    table = (out / "metrics.md").read_text().split("\n\n")[0].splitlines()
    assert table[-1].startswith(f"| all | {written['num_clips']} | {results['mpjpe_mm']:.1f} |")
    assert written["bypass"] is False
    # motion quality of the clips and of their reconstructions, in metrics.json, .md and the csv
    assert 0 < written["real_contact_fraction"] <= 1
    assert 0 < written["real_skating_ratio"] < REAL_SKATING_RATIO
    assert written["real_acceleration_m_s2"] > 0 and written["acceleration_m_s2"] > 0
    # a VQ trained for two epochs may plant no foot: its sliding is then undefined
    assert 0 <= written["contact_fraction"] <= 1
    if written["contact_fraction"] == 0:
        assert written["foot_sliding_cm_s"] is None and math.isnan(results["foot_sliding_cm_s"])
    else:
        assert written["foot_sliding_cm_s"] >= 0
    assert "| Real clips |" in (out / "metrics.md").read_text()
    assert "Skating ratio →" in (out / "metrics.md").read_text()
    with open(out / "metrics.csv") as f:
        logged = next(csv.DictReader(f))
    assert float(logged["eval/real_skating_ratio"]) == pytest.approx(written["real_skating_ratio"])
    # other data is scored at the VQ's frame rate and within its length only; a VQ never forecasts
    other = [f"ckpt={last}", "data=synthetic", *TINY_DATA, "device=cpu", f"out={out}"]
    for extra, message in (
        ("data.fps=30", "data.fps=30 differs from the 20 fps the VQ"),
        ("data.seq_len=2000", f"exceeds the VQ's model.vq.max_frames={stage.net.max_frames}"),
        ("eval.task=forecast", "a VQStage checkpoint cannot forecast"),
    ):
        with pytest.raises(SystemExit):
            evaluate(compose_cfg("eval", [*other, extra]))
        assert message in capsys.readouterr().err, extra


def test_a_bypassed_vq_trains_and_no_prior_takes_it(compose_cfg, tmp_path):
    overrides = [*VQ_FAST, "trainer.max_epochs=1", "trainer.limit_train_batches=2"]
    metrics = train(compose_cfg("train", [*overrides, "model.vq.quantizer.bypass=true"]))
    assert metrics["train/loss_quant"] == 0.0 and metrics["val/mpjpe_mm"] > 0
    with pytest.raises(ConfigError, match=r"trained with model.vq.quantizer.bypass=true"):
        PriorStage._load_vq(str(tmp_path / "run" / "checkpoints" / "last.ckpt"))


def test_vertex_loss_with_an_smpl_model_file(compose_cfg, tmp_path):
    model = write_fake_smpl(tmp_path / "SMPL_NEUTRAL.npz")
    overrides = [
        *VQ_FAST,
        "trainer.max_epochs=1",
        "trainer.limit_train_batches=2",
        "trainer.limit_val_batches=1",
        "callbacks.reconstruction_videos.every_n_epochs=5",
        f"stage.module.smpl_model={model}",
        "stage.module.vertex_stride=2",
    ]
    metrics = train(compose_cfg("train", overrides))
    assert metrics["train/loss_vertices"] > 0
    # the checkpoint loads where the model file is gone (the vertex loss is for training)
    model.unlink()
    stage, _ = load_stage(tmp_path / "run" / "checkpoints" / "last.ckpt")
    assert stage.vertices is None


@pytest.mark.parametrize(
    "model",
    ["paper", "official", "tiny model.vq.trajectory=heading"],
    ids=["paper", "official", "heading"],
)
def test_each_model_size_and_the_heading_trajectory_take_a_training_step(compose_cfg, model):
    name, *extra = model.split()
    cfg = compose_cfg("train", ["stage=vq", f"model={name}", *extra])
    OmegaConf.resolve(cfg)
    stage = build_module(cfg.stage.module)
    stage.log = stage.log_dict = lambda *a, **k: None
    rot6d = axis_angle_to_rot6d(0.2 * torch.randn(2, 16, 24, 3))
    batch = MotionBatch(
        rot6d,
        0.1 * torch.randn(2, 16, 3),
        torch.ones(2, 16, dtype=torch.bool),
        torch.zeros(2).long(),
        torch.full((2,), 16),
        torch.arange(2),
        20.0,
    )
    loss = stage.training_step(batch, 0)
    loss.backward()
    assert torch.isfinite(loss) and stage.net.input.weight.grad is not None
    params = sum(p.numel() for p in stage.parameters())
    if name == "tiny":  # the heading read-out: one more output channel, and its gradient
        assert stage.net.conv_decoder.out[1].weight.shape[0] == 24 * 6 + 4
        assert stage.net.conv_decoder.out[1].weight.grad[-1].abs().sum() > 0
    else:
        assert params > (10_000_000 if name == "official" else 5_000_000)


@pytest.mark.slow
def test_vq_cli_tiny_run_with_the_wandb_logger(tmp_path, cache_dir):
    import os
    import subprocess
    import sys

    from tests.conftest import ROOT

    env = {**os.environ, "WANDB_MODE": "disabled", "POSEGPT_CACHE_DIR": str(cache_dir)}
    run = tmp_path / "cli"
    proc = subprocess.run(
        [
            sys.executable,
            "train.py",
            *[arg for arg in VQ_FAST if arg != "logger=csv"],
            "logger=wandb",  # WANDB_MODE=disabled: the videos go through wandb's no-op run
            "trainer.max_epochs=1",
            f"hydra.run.dir={run}",
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "val/mpjpe_mm" in json.loads((run / "summary.json").read_text())["metrics"]
    assert (run / "videos" / "recon_epoch000_0.gif").is_file() and (run / "metrics.csv").is_file()
    assert not list(run.glob("wandb/*run-*"))  # WANDB_MODE=disabled is honoured: no wandb run


def test_reconstruction_scoring_files_a_multi_hot_clip_under_its_lowest_label(compose_cfg):
    cfg = compose_cfg("train", [*TINY_DATA, "stage=vq", "model=tiny"])
    OmegaConf.resolve(cfg)
    stage = build_module(cfg.stage.module).eval()
    torch.manual_seed(0)
    rot6d = axis_angle_to_rot6d(0.2 * torch.randn(3, 16, 24, 3))
    multi_hot = torch.tensor([[0.0, 1.0, 1.0], [1.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    length = torch.tensor([16, 12, 9])
    mask = torch.arange(16) < length[:, None]
    batch = MotionBatch(
        rot6d, 0.1 * torch.randn(3, 16, 3), mask, multi_hot, length, torch.arange(3), 20.0
    )
    loader = torch.utils.data.DataLoader([batch], batch_size=None)
    results = run_test_step(stage, loader, ["a", "b", "c"], torch.device("cpu"))
    assert [results["per_class"][n]["clips"] for n in "abc"] == [1, 1, 1]
    with torch.no_grad():
        out = stage(batch)
        joints = forward_kinematics_matrix(out.rotmat, out.trans)
    for clip, name in zip((1, 0, 2), "abc", strict=True):  # clip 1 files under a, clip 0 under b
        expected = ReconstructionError(1)
        expected.update(
            joints[clip : clip + 1],
            target_joints(batch)[clip : clip + 1],
            mask[clip : clip + 1],
            torch.zeros(1, dtype=torch.long),
        )
        assert results["per_class"][name]["mpjpe_mm"] == pytest.approx(
            float(expected.compute()["mpjpe_mm"]), rel=1e-6
        )
    assert results["num_frames"] == 16 + 12 + 9 and results["bypass"] is False
    for prefix, motions in (("", joints), ("real_", target_joints(batch))):
        expected = motion_quality(motions, mask, fps=20.0)
        for key, value in expected.items():
            assert results[f"{prefix}{key}"] == pytest.approx(value, rel=1e-6, nan_ok=True), key
