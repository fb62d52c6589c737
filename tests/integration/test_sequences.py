"""Sequences of actions end to end: a prior trained on per-step labels of transition clips
(data.transitions=true, stage.module.per_step_labels=true), eval.py's eval.task=sequence,
and a motion past the trained length without a seam at its window shifts."""

from __future__ import annotations

import json

import pytest
import torch

from posegpt.body.kinematics import forward_kinematics_matrix
from posegpt.cli.eval import evaluate
from posegpt.cli.train import train
from posegpt.errors import ConfigError
from posegpt.sampling.long import window_plan
from posegpt.stages.loading import load_stage
from tests.conftest import TINY_DATA, prior_overrides


def test_a_prior_trains_on_per_step_labels_of_transition_clips(compose_cfg, tiny_vq_ckpt):
    overrides = [
        *prior_overrides(tiny_vq_ckpt),
        "logger=none",
        "trainer.max_epochs=1",
        "data.transitions=true",
        "data.tokens=online",
        "stage.module.per_step_labels=true",
    ]
    metrics = train(compose_cfg("train", overrides))
    assert metrics["val/loss"] > 0
    cached = [o for o in overrides if o != "data.tokens=online"]
    with pytest.raises(ConfigError, match="per_step_labels=true needs data.tokens=online"):
        train(compose_cfg("train", cached, run="cached"))


def test_a_prior_trains_on_transition_crops_of_single_action_clips(compose_cfg, tiny_vq_ckpt):
    transitions = ["data.augment.transition_prob=0.5", "data.augment.transition_frames=4"]
    overrides = [
        *prior_overrides(tiny_vq_ckpt),
        "logger=none",
        "trainer.max_epochs=1",
        *transitions,
        "data.tokens=online",
        "stage.module.per_step_labels=true",
    ]
    assert train(compose_cfg("train", overrides))["val/loss"] > 0
    # a stage that learns one label per crop refuses crops of two actions
    one_label = [o for o in overrides if o != "stage.module.per_step_labels=true"]
    with pytest.raises(ConfigError, match="PriorStage trains on one label per crop"):
        train(compose_cfg("train", one_label, run="one_label"))
    classifier = [*TINY_DATA, "stage=classifier", "trainer=cpu", "logger=none", *transitions]
    with pytest.raises(ConfigError, match="ClassifierStage trains on one label per crop"):
        train(compose_cfg("train", classifier, run="classifier"))


def test_eval_py_scores_sequences_and_long_motion_has_no_seam(
    compose_cfg, tmp_path, scored_prior, tiny_classifier_ckpt
):
    run, _ = scored_prior
    ckpt = run / "checkpoints" / "last.ckpt"
    out = tmp_path / "sequence"
    evaluate(
        compose_cfg(
            "eval",
            [
                f"ckpt={ckpt}",
                "evaluator=classifier",
                f"evaluator.ckpt={tiny_classifier_ckpt}",
                "evaluator.hidden_init=zeros",
                "eval.task=sequence",
                "eval.sequence.num_sequences=6",
                "eval.sequence.segment_frames=24",
                f"out={out}",
            ],
        )
    )
    metrics = json.loads((out / "metrics.json").read_text())["metrics"]
    assert metrics["segments"] == 18 and metrics["boundaries"] == 12
    assert 0 <= metrics["segment_accuracy"] <= 1 and metrics["real_acceleration_p99"] > 0
    assert metrics["peak_ratio_mean"] > 0
    assert "Segment accuracy" in (out / "metrics.md").read_text()

    # one action for 200 frames from a prior trained on 32-frame crops: windows of 32 with
    # 16 context frames; the motion's joints never jump at a shift more than within windows
    prior = load_stage(ckpt)[0].sampler()
    labels = torch.zeros(2, 200, dtype=torch.long)
    motion = prior.sample_sequence(labels, 200, generator=torch.Generator().manual_seed(0))
    joints = forward_kinematics_matrix(motion.rotmat, motion.trans)
    jump = (joints[:, 1:] - joints[:, :-1]).norm(dim=-1).amax(-1)  # (B, T - 1)
    window, context = prior.windows()
    shifts = [begin for begin, _ in window_plan(200, window, context, [])[1:]]
    at_shifts = jump[:, [s - 1 for s in shifts]]
    inside = jump[:, [t for t in range(199) if t + 1 not in shifts]]
    assert torch.isfinite(joints).all() and len(shifts) >= 10
    assert at_shifts.max() <= inside.max()


def test_eval_py_refuses_sequences_of_a_vq(compose_cfg, tiny_vq_ckpt, capsys):
    with pytest.raises(SystemExit):
        evaluate(compose_cfg("eval", [f"ckpt={tiny_vq_ckpt}", "eval.task=sequence"]))
    assert "cannot make sequences (eval.task=sequence needs a prior)" in capsys.readouterr().err
