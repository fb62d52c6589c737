"""eval.py's protocol modes end to end on tiny settings: motions files, a reference file,
the real row, a generating and a forecasting checkpoint (through the stage seams), the
published evaluator from the command line, and the user errors."""

import csv
import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from posegpt.cli.eval import evaluate
from posegpt.cli.sample import sample
from posegpt.cli.train import train
from posegpt.metrics.motion_quality import QUALITY_KEYS
from posegpt.models.classifier import ActionClassifier
from posegpt.utils.config import to_primitive
from tests.conftest import ROOT, TINY_DATA
from tests.evaluation_helpers import NoiseStage, write_stage_checkpoint

PROTOCOL = ["eval.repetitions=2", "eval.num_samples=24", "split=train", "logger=csv"]
SCORES = {"fid", "accuracy", "diversity", "multimodality", *QUALITY_KEYS}
# The synthetic data's real clips (measured on its validation split): skating ratio 0.067,
# planted toes sliding at 11 cm/s (its feet pivot in place), acceleration 13.5 m/s^2.
REAL_SKATING_RATIO = 0.2
REAL_SLIDING_CM_S = 25.0


@pytest.fixture
def random_gru(tmp_path):
    """A file in the published evaluator's format (random weights, 12 classes)."""
    torch.manual_seed(0)
    path = tmp_path / "gru.tar"
    torch.save({"model": ActionClassifier(num_classes=12).state_dict(), "iteration": 0}, path)
    return path


def test_motions_reference_and_real_row_with_our_classifier(compose_cfg, tmp_path):
    cfg = compose_cfg(
        "train",
        [
            *TINY_DATA,
            "logger=csv",
            "trainer=cpu",
            "trainer.max_epochs=1",
            "trainer.limit_train_batches=2",
            "trainer.log_every_n_steps=1",
        ],
    )
    train(cfg)
    ckpt = tmp_path / "run" / "checkpoints" / "last.ckpt"
    samples = sample(
        compose_cfg(
            "sample",
            [*TINY_DATA, "split=train", "num_samples=24", "render=none", f"out={tmp_path / 's'}"],
        )
    )
    evaluator = ["evaluator=classifier", f"evaluator.ckpt={ckpt}", "evaluator.hidden_init=zeros"]

    out = tmp_path / "motions"
    results = evaluate(
        compose_cfg("eval", [f"motions={samples}", *evaluator, *PROTOCOL, f"out={out}"])
    )
    stored = json.loads((out / "metrics.json").read_text())
    for section in ("metrics", "real"):
        assert set(stored[section]) == SCORES
        assert all(set(v) == {"mean", "ci95"} for v in stored[section].values())
        assert 0 < stored[section]["contact_fraction"]["mean"] <= 1
        assert 0 < stored[section]["skating_ratio"]["mean"] < REAL_SKATING_RATIO
        assert 0 < stored[section]["foot_sliding_cm_s"]["mean"] < REAL_SLIDING_CM_S
    assert stored["config"]["motions"] == str(samples) and stored["num_samples"] == 24
    assert len(stored["per_repetition"]) == 2 and results["metrics"] == stored["metrics"]
    assert (
        "classifier's data" not in stored["real_motions"]
        and "train split" in stored["real_motions"]
    )
    table = (out / "metrics.md").read_text()
    assert "| Real |" in table and "| samples |" in table and "FID ↓" in table
    assert "Skating ratio →" in table and "Acceleration (m/s²) →" in table
    with open(out / "metrics.csv") as f:
        row = next(csv.DictReader(f))
    assert float(row["eval/fid"]) == pytest.approx(stored["metrics"]["fid"]["mean"])
    assert "eval/real/accuracy_ci95" in row
    assert float(row["eval/real/skating_ratio"]) == pytest.approx(
        stored["real"]["skating_ratio"]["mean"]
    )

    # the same motions as reference: identical sets, FID 0 (zeros start state)
    out = tmp_path / "reference"
    results = evaluate(
        compose_cfg(
            "eval",
            [f"motions={samples}", f"reference={samples}", *evaluator, *PROTOCOL, f"out={out}"],
        )
    )
    assert results["metrics"]["fid"]["mean"] == pytest.approx(0.0, abs=1e-6)
    assert results["real_motions"] == f"reference={samples}"
    skating = [results[s]["skating_ratio"]["mean"] for s in ("metrics", "real")]
    assert skating[0] == pytest.approx(skating[1])  # the same motions, drawn in another order

    # the real row alone, on the classifier's own data
    out = tmp_path / "real"
    results = evaluate(compose_cfg("eval", [*evaluator, *PROTOCOL, f"out={out}"]))
    assert results["metrics"] == {} and results["real"]["fid"]["mean"] > 0
    assert "| Real |" in (out / "metrics.md").read_text()


def test_generating_and_forecasting_checkpoints_through_the_stage_seams(
    compose_cfg, tmp_path, random_gru
):
    data = to_primitive(compose_cfg("train", TINY_DATA).data)
    ckpt = write_stage_checkpoint(
        tmp_path / "noise.ckpt",
        NoiseStage(),
        {
            "stage": {
                "name": "noise",
                "module": {"_target_": "tests.evaluation_helpers.NoiseStage"},
            },
            "data": data,
        },
    )
    evaluator = ["evaluator=a2m_humanact12", f"evaluator.ckpt={random_gru}"]
    out = tmp_path / "gen"
    results = evaluate(
        compose_cfg(
            "eval",
            [f"ckpt={ckpt}", *evaluator, *PROTOCOL, "sampling.temperature=0.5", f"out={out}"],
        )
    )
    assert results["metrics"]["fid"]["mean"] > results["real"]["fid"]["mean"]
    assert "| noise |" in (out / "metrics.md").read_text()
    # noise jitters every joint: far more skating and acceleration than the real clips
    real_skating = results["real"]["skating_ratio"]["mean"]
    assert 0 < real_skating < REAL_SKATING_RATIO
    assert results["metrics"]["skating_ratio"]["mean"] > 3 * real_skating
    real_acceleration = results["real"]["acceleration_m_s2"]["mean"]
    assert results["metrics"]["acceleration_m_s2"]["mean"] > 10 * real_acceleration
    louder = evaluate(
        compose_cfg(
            "eval",
            [f"ckpt={ckpt}", *evaluator, *PROTOCOL, "sampling.temperature=2.0"],
            run="gen2",
        )
    )
    assert louder["metrics"]["diversity"]["mean"] > results["metrics"]["diversity"]["mean"]

    out = tmp_path / "forecast"
    results = evaluate(
        compose_cfg(
            "eval",
            [
                f"ckpt={ckpt}",
                "eval.task=forecast",
                "eval.observed_frames=10",
                "eval.samples_per_input=2",
                "eval.repetitions=1",
                f"out={out}",
            ],
        )
    )
    stored = json.loads((out / "metrics.json").read_text())
    assert set(stored["metrics"]) == {"ade", "fde", "apd"} and stored["num_inputs"] == 12
    assert stored["metrics"]["ade"]["mean"] > 0 and stored["metrics"]["apd"]["mean"] == 0
    assert "ADE ↓" in (out / "metrics.md").read_text()


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["motions={npz}"], "the protocol needs an evaluator: evaluator=classifier"),
        (["motions={npz}", "evaluator=a2m_humanact12"], "evaluator.ckpt is required"),
        (
            ["motions={npz}", "evaluator=a2m_humanact12", "evaluator.ckpt={gru}"],
            "which real clips? give data=<name>",
        ),
        (
            [
                "motions={npz}",
                "evaluator=a2m_humanact12",
                "evaluator.ckpt={gru}",
                "data=synthetic",
                "motions_frame=zup",
            ],
            "motions_frame='zup'",
        ),
        (
            ["motions={bad}", "evaluator=a2m_humanact12", "evaluator.ckpt={gru}"],
            "outside the evaluator's 0..11",
        ),
        (
            ["eval.task=forecast", "evaluator=a2m_humanact12", "evaluator.ckpt={gru}"],
            "eval.task=forecast scores a model",
        ),
        (["eval.task=sample"], "eval.task must be one of generation, forecast"),
        (["ckpt={gru}"], "not a posegpt checkpoint"),
        (
            [
                "motions={npz}",
                "evaluator=a2m_humanact12",
                "evaluator.ckpt={gru}",
                "evaluator.hidden_init=ones",
            ],
            "hidden_init must be randn or zeros",
        ),
        (
            [
                "motions={npz}",
                "evaluator=a2m_humanact12",
                "evaluator.ckpt={gru}",
                "data=synthetic",
                "eval.num_samples=1",
            ],
            "at least 2",
        ),
    ],
)
def test_user_errors_name_the_key(compose_cfg, tmp_path, random_gru, capsys, overrides, message):
    npz = tmp_path / "m.npz"
    np.savez(npz, joints=np.zeros((4, 10, 24, 3), np.float32), action=np.arange(4))
    bad = tmp_path / "bad.npz"
    np.savez(bad, joints=np.zeros((2, 10, 24, 3), np.float32), action=np.array([0, 12]))
    args = [o.format(npz=npz, bad=bad, gru=random_gru) for o in overrides]
    with pytest.raises(SystemExit) as exit_info:
        evaluate(compose_cfg("eval", args))
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


def test_published_evaluator_from_the_command_line(shared_data, tmp_path):
    folder = shared_data / "action2motion"
    npz = tmp_path / "a2m.npz"  # the 20 shared motions, stored in HumanAct12's frame
    np.savez(
        npz,
        joints=np.load(folder / "generated_joints.npy").reshape(20, 60, 24, 3),
        action=np.load(folder / "generated_labels.npy").astype(np.int64),
        fps=20.0,
    )
    out = tmp_path / "out"
    proc = subprocess.run(
        [
            sys.executable,
            "eval.py",
            f"motions={npz}",
            f"reference={npz}",
            "motions_frame=a2m",
            "evaluator=a2m_humanact12",
            f"evaluator.ckpt={folder / 'humanact12_gru.tar'}",
            "evaluator.hidden_init=zeros",
            "eval.repetitions=2",
            f"out={out}",
            f"hydra.run.dir={tmp_path / 'run'}",
        ],
        cwd=ROOT,
        env={**os.environ, "WANDB_MODE": "disabled", "POSEGPT_LOG_DIR": str(tmp_path / "logs")},
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    results = json.loads((out / "metrics.json").read_text())
    assert results["metrics"]["accuracy"] == {"mean": 0.75, "ci95": 0.0}  # 15 of 20
    assert results["real"]["accuracy"]["mean"] == 0.75
    assert results["metrics"]["fid"]["mean"] == pytest.approx(0.0, abs=1e-6)
    assert results["num_samples"] == 20
