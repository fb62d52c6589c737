"""train(), resume, eval and sample end to end on tiny settings (through the Python API)."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from posegpt.cli.eval import evaluate
from posegpt.cli.sample import sample
from posegpt.cli.train import train
from posegpt.errors import CheckpointError, ConfigError
from posegpt.export.npz import read_samples
from posegpt.utils.checkpoint_io import checkpoint_config, read_checkpoint
from tests.conftest import TINY_DATA

FAST = [
    *TINY_DATA,
    "logger=csv",
    "trainer=cpu",
    "trainer.num_sanity_val_steps=0",
    "trainer.log_every_n_steps=1",
]


def test_classifier_trains_and_writes_its_run_dir(compose_cfg, tmp_path):
    cfg = compose_cfg("train", [*FAST, "stage=classifier", "trainer.max_epochs=2", "test=true"])
    metrics = train(cfg)
    run = tmp_path / "run"
    assert (run / "checkpoints" / "last.ckpt").is_file()
    best = list((run / "checkpoints").glob("best-*.ckpt"))
    assert len(best) == 1
    with open(run / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    columns = set(rows[0])
    assert {"train/loss", "val/loss", "val/accuracy", "epoch", "step"} <= columns
    assert 0.0 <= metrics["val/accuracy"] <= 1.0 and "test/accuracy" in metrics
    summary = json.loads((run / "summary.json").read_text())
    assert summary["best_checkpoint"] == str(best[0])
    stored = checkpoint_config(best[0])
    assert stored["stage"]["name"] == "classifier" and stored["data"]["num_clips"] == 120
    saved = OmegaConf.load(run / "config.yaml")  # the resolved config beside the run
    assert saved.stage.name == "classifier" and saved.paths.output_dir == str(run)

    # eval.py on the checkpoint, with its own stored data config
    ecfg = compose_cfg("eval", [f"ckpt={best[0]}", "split=val"], run="eval")
    results = evaluate(ecfg)
    assert results["num_clips"] == 12 and set(results["per_class_accuracy"]) == set(
        stored["data"]["class_names"]
    )
    assert (
        json.loads((tmp_path / "eval" / "metrics.json").read_text())["accuracy"]
        == results["accuracy"]
    )
    assert np.array(results["confusion"]).sum() == 12

    # a classifier cannot generate: sample.py says so
    scfg = compose_cfg("sample", [f"ckpt={best[0]}"], run="sample")
    with pytest.raises(SystemExit):
        sample(scfg)


def _weights(path):
    return read_checkpoint(path)["state_dict"]


def test_interrupted_and_resumed_run_matches_an_uninterrupted_one(compose_cfg, tmp_path):
    common = [
        *FAST,
        "stage=classifier",
        "seed=7",
        "data.augment.random_yaw=true",
        "data.augment.mirror_prob=0.5",
        "trainer.limit_train_batches=3",
        "trainer.limit_val_batches=1",
        "trainer.max_epochs=4",
    ]
    train(compose_cfg("train", common, run="full"))
    interrupted = compose_cfg(
        "train",
        [
            *common,
            "+callbacks.interrupt._target_=tests.helpers.Interrupt",
            "+callbacks.interrupt.epoch=2",
        ],
        run="part",
    )
    with pytest.raises(RuntimeError, match="interrupted by the test"):
        train(interrupted)
    part_ckpt = tmp_path / "part/checkpoints/last.ckpt"
    assert read_checkpoint(part_ckpt)["epoch"] == 1  # the last finished epoch
    resumed = compose_cfg("train", [*common, f"ckpt_path={part_ckpt}"], run="resumed")
    train(resumed)
    with open(tmp_path / "resumed" / "metrics.csv") as f:
        epochs = {int(r["epoch"]) for r in csv.DictReader(f) if r["epoch"]}
    assert epochs == {2, 3}  # it continued, it did not start over
    a, b = (
        _weights(tmp_path / "full/checkpoints/last.ckpt"),
        _weights(tmp_path / "resumed/checkpoints/last.ckpt"),
    )
    assert read_checkpoint(tmp_path / "resumed/checkpoints/last.ckpt")["global_step"] == 12
    for key in a:
        assert torch.allclose(a[key], b[key], atol=1e-6), key
    c = _weights(part_ckpt)
    assert any(not torch.allclose(a[k], c[k]) for k in a)  # training did move the weights
    # the resumed run knows the best score so far, wherever that checkpoint lives
    summary = json.loads((tmp_path / "resumed" / "summary.json").read_text())
    full = json.loads((tmp_path / "full" / "summary.json").read_text())
    assert Path(summary["best_checkpoint"]).name == Path(full["best_checkpoint"]).name
    assert summary["resumed_from"] == str(part_ckpt)


def test_resume_refuses_a_different_config_or_a_missing_checkpoint(compose_cfg, tmp_path):
    cfg = compose_cfg(
        "train", [*FAST, "trainer.max_epochs=1", "trainer.limit_train_batches=2"], run="first"
    )
    train(cfg)
    last = tmp_path / "first/checkpoints/last.ckpt"
    changed = compose_cfg("train", [*FAST, "data.batch_size=8", f"ckpt_path={last}"], run="second")
    with pytest.raises(ConfigError, match=r"data.batch_size: 16 -> 8"):
        train(changed)
    missing = compose_cfg("train", [*FAST, f"ckpt_path={tmp_path / 'nope.ckpt'}"], run="third")
    with pytest.raises(CheckpointError, match="ckpt_path=.*nope.ckpt: no such file"):
        train(missing)


def test_sample_writes_reference_motions_and_gifs(compose_cfg, tmp_path):
    cfg = compose_cfg(
        "sample", [*TINY_DATA, "num_samples=2", "action=jump", "split=val"], run="samples"
    )
    path = sample(cfg)
    data = read_samples(path)
    n, t = data["joints"].shape[:2]
    assert n == 2 and data["joints"].shape == (2, t, 24, 3) and data["joints"].dtype == np.float32
    assert data["poses"].shape == (2, t, 72) and data["trans"].shape == (2, t, 3)
    assert data["action"].tolist() == [2, 2] and float(data["fps"]) == 20.0
    assert (data["length"] <= t).all() and list(data["class_names"])[2] == "jump"
    gifs = sorted((tmp_path / "samples").glob("*.gif"))
    assert len(gifs) == 2 and all(g.stat().st_size > 1000 for g in gifs)
    bad = compose_cfg("sample", [*TINY_DATA, "action=fly"], run="bad")
    with pytest.raises(SystemExit):
        sample(bad)
