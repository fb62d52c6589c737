"""The prior stage scored by an evaluator: val/fid and val/accuracy_generated in training
(and checkpoint selection by val/fid), and its checkpoints through eval.py's generation
and forecasting protocols (the seams of posegpt.evaluation.protocol)."""

import json

import lightning as L
import pytest
import torch

from posegpt.cli.eval import evaluate
from posegpt.cli.train import train
from posegpt.data.batch import MotionBatch, collate_motion
from posegpt.data.datamodule import build_datamodule
from posegpt.errors import ConfigError
from posegpt.evaluation.protocol import ForecastingStage, GeneratingStage
from posegpt.metrics.generated import GeneratedMotionScore
from posegpt.metrics.novelty import NOVELTY_KEYS
from posegpt.sampling.settings import SamplingSettings
from posegpt.stages import inference
from posegpt.stages.inference import PriorSampler
from posegpt.stages.loading import load_stage
from posegpt.stages.prior import PriorStage
from posegpt.utils.checkpoint_io import read_checkpoint
from posegpt.viz.curves import read_metrics_csv
from tests.conftest import TINY_DATA, prior_overrides
from tests.evaluation_helpers import count_scored_motions, tiny_evaluator
from tests.integration.test_eval_protocol import REAL_SKATING_RATIO, REAL_SLIDING_CM_S, SCORES
from tests.integration.test_prior_stage import TINY_PRIOR


def test_generated_motions_are_scored_in_training_and_select_checkpoints(scored_prior):
    run, metrics = scored_prior
    assert {"val/fid", "val/accuracy_generated"} <= set(metrics)
    assert metrics["val/fid"] > 0 and 0 <= metrics["val/accuracy_generated"] <= 1
    rows = read_metrics_csv(run / "metrics.csv")
    scored = sorted(int(r["epoch"]) for r in rows if "val/fid" in r)
    assert scored == [0, 2]  # the first validation, every 2nd epoch, the last
    assert sorted(int(r["epoch"]) for r in rows if "val/loss" in r) == [0, 1, 2]
    summary = json.loads((run / "summary.json").read_text())
    best = read_checkpoint(summary["best_checkpoint"])
    assert best["epoch"] in scored
    monitor = next(v for k, v in best["callbacks"].items() if "val/fid" in k)
    fids = {int(r["epoch"]): r["val/fid"] for r in rows if "val/fid" in r}
    assert float(monitor["best_model_score"]) == pytest.approx(min(fids.values()), rel=1e-5)
    # the evaluator is not in the checkpoint, and the checkpoint loads without it
    assert not [k for k in best["state_dict"] if "evaluator" in k or "generated_score" in k]
    stage, _ = load_stage(summary["best_checkpoint"])
    assert isinstance(stage, PriorStage) and stage.generated_score is None


def test_scores_need_an_evaluator_and_sane_settings(
    compose_cfg, tiny_vq_ckpt, tiny_classifier_ckpt
):
    overrides = [*prior_overrides(tiny_vq_ckpt), "logger=none", "stage.monitor=val/fid"]
    with pytest.raises(ConfigError, match="stage.monitor=val/fid needs an evaluator"):
        train(compose_cfg("train", overrides))
    bad = [
        *prior_overrides(tiny_vq_ckpt, tiny_classifier_ckpt),
        "logger=none",
        "stage.module.score_every_n_epochs=0",
    ]
    with pytest.raises(ConfigError, match="score_every_n_epochs must be at least 1"):
        train(compose_cfg("train", bad, run="bad"))


def test_seams_generate_and_forecast(scored_prior, monkeypatch, caplog):
    run, _ = scored_prior
    stage, config = load_stage(run / "checkpoints" / "last.ckpt")
    # the VQ rebuilt from the prior's checkpoint keeps its own config (causal encoder)
    assert stage.vq.hparams.net == stage.hparams.vq_net and stage.vq.hparams.net["causal"]
    prior = stage.sampler()
    assert isinstance(prior, GeneratingStage) and isinstance(prior, ForecastingStage)
    generate = prior.motion_generator(SamplingSettings(temperature=0.9, top_k=20))
    action, length = torch.tensor([0, 4, 11]), torch.tensor([20, 32, 9])
    joints = generate(action, length, 3)
    assert joints.shape == (3, 32, 24, 3) and torch.isfinite(joints).all()
    assert torch.equal(generate(action, length, 3), joints)  # the seed fixes every draw
    assert not torch.equal(generate(action, length, 4), joints)

    dataset = build_datamodule(config["data"]).dataset("val")
    clips = collate_motion([dataset[i] for i in range(2)])
    k = 6
    observed = MotionBatch(
        clips.rot6d[:, :k],
        clips.trans[:, :k] + torch.tensor([2.0, 0.0, -1.0]),  # away from the origin
        clips.mask[:, :k],
        clips.action,
        torch.full((2,), k),
        clips.index,
        clips.fps,
    )
    total = torch.tensor([20, 25])
    monkeypatch.setattr(inference, "FORECAST_CHUNK", 2)  # chunks of 20 and 25 frames
    futures = prior.forecaster()(observed, total, 3, 0)
    assert futures.shape == (2, 3, 25, 24, 3)
    assert torch.equal(futures[0, :, 20:], futures[0, :, 19:20].expand(-1, 5, -1, -1))
    expected = observed.joints()
    for n in range(3):  # every sample starts with the observed frames, where they were
        assert torch.allclose(futures[:, n, :k], expected, atol=1e-5)
    gap = (futures[:, :, k, 0] - expected[:, None, -1, 0]).norm(dim=-1)  # pelvis
    assert gap.max() < 1.0
    assert not torch.equal(futures[:, 0, k:], futures[:, 1, k:])
    assert "not causal" not in caplog.text


def test_eval_py_scores_a_prior_checkpoint(
    compose_cfg, tmp_path, scored_prior, tiny_classifier_ckpt
):
    run, _ = scored_prior
    ckpt = run / "checkpoints" / "last.ckpt"
    out = tmp_path / "gen"
    results = evaluate(
        compose_cfg(
            "eval",
            [
                f"ckpt={ckpt}",
                "evaluator=classifier",
                f"evaluator.ckpt={tiny_classifier_ckpt}",
                "evaluator.hidden_init=zeros",
                "eval.num_samples=16",
                "eval.repetitions=2",
                "sampling.top_p=0.9",
                f"out={out}",
            ],
        )
    )
    stored = json.loads((out / "metrics.json").read_text())
    for section in ("metrics", "real"):  # the test split: novelty against the train split
        assert set(stored[section]) == SCORES | set(NOVELTY_KEYS)
        assert 0 <= stored[section]["contact_fraction"]["mean"] <= 1  # a 3-epoch prior may float
    assert stored["real"]["contact_fraction"]["mean"] > 0
    assert 0 < stored["real"]["skating_ratio"]["mean"] < REAL_SKATING_RATIO
    assert 0 <= stored["metrics"]["skating_ratio"]["mean"] <= 1
    # a set of a 3-epoch prior's motions may never plant a foot: sliding undefined there
    sliding = stored["metrics"]["foot_sliding_cm_s"]["mean"]
    assert sliding is None or sliding > 0
    assert 0 < stored["real"]["foot_sliding_cm_s"]["mean"] < REAL_SLIDING_CM_S
    assert stored["metrics"]["fid"]["mean"] > 0 and results["num_samples"] == 16
    assert "| last |" in (out / "metrics.md").read_text()
    # beside it, the same motions with foot locking (eval.foot_lock_row): its own figures
    locked = stored["extra"]["foot_locked"]
    assert (
        set(locked) == SCORES and "| last, with foot locking |" in (out / "metrics.md").read_text()
    )
    assert locked["fid"]["mean"] > 0
    assert stored["config"]["sampling"]["top_p"] == 0.9

    out = tmp_path / "forecast"
    evaluate(
        compose_cfg(
            "eval",
            [
                f"ckpt={ckpt}",
                "eval.task=forecast",
                "eval.observed_frames=8",
                "eval.samples_per_input=2",
                "eval.repetitions=1",
                f"out={out}",
            ],
            run="forecast",
        )
    )
    stored = json.loads((out / "metrics.json").read_text())
    assert set(stored["metrics"]) == {"ade", "fde", "apd"} and stored["num_inputs"] == 12
    assert stored["metrics"]["ade"]["mean"] > 0 and stored["metrics"]["apd"]["mean"] > 0


@pytest.mark.parametrize("score_batches", [None, 2])
def test_val_fid_scores_every_scored_clip_against_the_same_real_clips(tiny_vq_ckpt, score_batches):
    """val/fid: the real set is the clips the generated set copies labels and lengths from,
    all of them, and it is not added again at later scorings."""
    stage = PriorStage(
        {**TINY_PRIOR, "max_frames": 64, "max_steps": 32},
        str(tiny_vq_ckpt),
        num_classes=12,
        score_batches=score_batches,
    )
    stage.generated_score = GeneratedMotionScore(tiny_evaluator(num_classes=12))
    counts = count_scored_motions(stage.generated_score)
    _, config = load_stage(tiny_vq_ckpt)
    datamodule = build_datamodule(config["data"])
    datamodule.eval_batch_size = 4  # several batches, so the first alone would show
    trainer = L.Trainer(
        accelerator="cpu", logger=False, enable_progress_bar=False, enable_model_summary=False
    )
    for _ in range(2):
        trainer.validate(stage, datamodule=datamodule, verbose=False)
    clips = len(datamodule.dataset("val"))
    batch = datamodule.eval_batch_size
    scored = clips if score_batches is None else min(clips, score_batches * batch)
    assert clips > 2 * batch
    assert counts == [(scored, scored), (scored, scored)]


def test_the_trained_length_is_kept_and_longer_requests_are_refused(scored_prior, tmp_path):
    run, _ = scored_prior
    ckpt = run / "checkpoints" / "last.ckpt"
    assert read_checkpoint(ckpt)["hyper_parameters"]["trained_frames"] == 32  # data.seq_len
    stage, _ = load_stage(ckpt)
    assert stage.trained_frames == 32 < stage.gpt.max_frames
    action = torch.tensor([0, 3])
    prior = stage.sampler()
    motion = prior.sample_motions(action, torch.tensor([32, 20]))
    assert motion.rotmat.shape[1] == 32
    with pytest.raises(ConfigError, match="33 frames exceed the 32 the prior was trained on"):
        prior.sample_motions(action, torch.tensor([33, 20]))
    with pytest.raises(ConfigError, match="the 32 the prior was trained on"):
        prior.motion_generator()(action, torch.tensor([20, 40]), 0)

    # a checkpoint from before the length was kept loads, accepts up to max_frames, warns
    old = read_checkpoint(ckpt)
    del old["hyper_parameters"]["trained_frames"]
    torch.save(old, tmp_path / "old.ckpt")
    stage, _ = load_stage(tmp_path / "old.ckpt")
    assert stage.trained_frames is None
    with pytest.warns(UserWarning, match="no trained length"):
        motion = stage.sampler().sample_motions(action, torch.tensor([40, 20]))
    assert motion.rotmat.shape[1] == 40


def test_sample_and_eval_default_to_the_trained_length(
    compose_cfg, tmp_path, scored_prior, tiny_classifier_ckpt, monkeypatch
):
    from posegpt.cli.sample import sample

    run, _ = scored_prior
    ckpt = run / "checkpoints" / "last.ckpt"
    lengths = []
    sample_motions = PriorSampler.sample_motions

    def recording(self, action, length, **kwargs):
        lengths.append(int(length.max()))
        return sample_motions(self, action, length, **kwargs)

    monkeypatch.setattr(PriorSampler, "sample_motions", recording)
    common = [f"ckpt={ckpt}", "num_samples=2", "render=none"]
    sample(compose_cfg("sample", [*common, f"out={tmp_path / 'default'}"], run="s1"))
    assert lengths == [32]
    # longer: sliding windows of the trained 32 frames, never one call past them
    sequences = []
    sample_sequence = PriorSampler.sample_sequence

    def windows(self, frame_action, total, **kwargs):
        sequences.append(total)
        return sample_sequence(self, frame_action, total, **kwargs)

    monkeypatch.setattr(PriorSampler, "sample_sequence", windows)
    sample(compose_cfg("sample", [*common, "length=40", f"out={tmp_path / 'long'}"], run="s2"))
    assert sequences == [40] and lengths == [32]
    with pytest.raises(ConfigError, match="40 frames exceed the 32 the prior was trained on"):
        stage, _ = load_stage(ckpt)
        stage.sampler().sample_motions(torch.tensor([0]), torch.tensor([40]))

    # data=synthetic alone crops at its own seq_len (120): scored at the trained 32 instead
    lengths.clear()
    evaluate(
        compose_cfg(
            "eval",
            [
                f"ckpt={ckpt}",
                "data=synthetic",
                *TINY_DATA,
                "evaluator=classifier",
                f"evaluator.ckpt={tiny_classifier_ckpt}",
                "evaluator.hidden_init=zeros",
                "eval.num_samples=8",
                "eval.repetitions=1",
                f"out={tmp_path / 'eval'}",
            ],
            run="eval",
        )
    )
    assert lengths and max(lengths) <= 32
