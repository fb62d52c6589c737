"""``train.py test=true`` for the VQ and the prior: their test steps log test/... metrics,
the VQ's the very numbers eval.py reports on its checkpoint, the prior's through its
validation code (generated motions scored against the test clips)."""

import json
import math

import lightning as L
import pytest
import torch

from posegpt.cli.eval import evaluate
from posegpt.cli.train import train
from posegpt.data.datamodule import build_datamodule
from posegpt.metrics.generated import GeneratedMotionScore
from posegpt.metrics.reconstruction import reconstruction_scalars
from posegpt.stages.loading import load_stage
from posegpt.stages.prior import PriorStage
from posegpt.stages.vq import VQStage
from posegpt.utils.checkpoint_io import read_checkpoint
from posegpt.utils.optim import OptimSettings
from posegpt.viz.curves import read_metrics_csv
from tests.conftest import TINY_DATA, prior_overrides
from tests.evaluation_helpers import count_scored_motions, tiny_evaluator
from tests.integration.test_prior_stage import TINY_PRIOR

VQ_TEST = [
    *TINY_DATA,
    "stage=vq",
    "model=tiny",
    "logger=csv",
    "trainer=cpu",
    "trainer.max_epochs=1",
    "trainer.limit_train_batches=3",
    "trainer.num_sanity_val_steps=0",
    "trainer.log_every_n_steps=1",
    "data.seq_len=32",
    "callbacks.reconstruction_videos.every_n_epochs=0",
    "test=true",
]
VQ_TEST_KEYS = {
    "test/mpjpe_mm",
    "test/mpjpe_aligned_mm",
    "test/root_mm",
    "test/codebook_usage",
    "test/perplexity",
    "test/real_contact_fraction",
}
PRIOR_TEST_KEYS = {"test/loss", "test/token_accuracy", "test/perplexity"}
SCORED_TEST_KEYS = {"test/fid", "test/accuracy_generated"}


def _logged_keys(run) -> set[str]:
    """The metric names of a run's metrics.csv."""
    return {key for row in read_metrics_csv(run / "metrics.csv") for key in row}


def test_vq_test_step_logs_what_eval_py_reports(compose_cfg, tmp_path):
    metrics = train(compose_cfg("train", VQ_TEST))
    run = tmp_path / "run"
    summary = json.loads((run / "summary.json").read_text())
    assert set(metrics) >= VQ_TEST_KEYS and set(summary["metrics"]) >= set(metrics)
    assert _logged_keys(run) >= VQ_TEST_KEYS
    assert 0 <= metrics["test/codebook_usage"] <= 1 and metrics["test/mpjpe_mm"] > 0
    # eval.py on the checkpoint that was tested, on the same split: the same numbers
    best = summary["best_checkpoint"]
    results = evaluate(compose_cfg("eval", [f"ckpt={best}", "split=test"], run="eval"))
    scalars = reconstruction_scalars(results)
    assert {f"test/{k}" for k in scalars} == {k for k in metrics if k.startswith("test/")}
    for key, value in scalars.items():
        assert metrics[f"test/{key}"] == pytest.approx(value, rel=1e-5), key


def test_a_checkpoint_with_the_old_optimizer_hparams_still_loads(
    compose_cfg, tmp_path, tiny_vq_ckpt
):
    """Checkpoints from before ``stage.module.optim`` hold lr, betas, weight_decay,
    warmup_steps and schedule as hparams of their own: Lightning passes a stage only the
    hparams its ``__init__`` takes, so they load (the optimizer settings are only read to
    train) for eval.py and as a prior's VQ."""
    ckpt = read_checkpoint(tiny_vq_ckpt)
    hparams = ckpt["hyper_parameters"]
    hparams.update(hparams.pop("optim"))
    assert {"lr", "betas", "weight_decay", "warmup_steps", "schedule"} <= set(hparams)
    old = tmp_path / "old.ckpt"
    torch.save(ckpt, old)
    stage, _ = load_stage(old)
    assert isinstance(stage, VQStage) and stage.optim_settings == OptimSettings()
    for key, value in ckpt["state_dict"].items():
        assert torch.equal(stage.state_dict()[key], value), key
    results = evaluate(compose_cfg("eval", [f"ckpt={old}", "split=val"], run="eval"))
    assert results["mpjpe_mm"] > 0 and results["num_clips"] > 0
    prior = PriorStage(TINY_PRIOR, str(old), num_classes=12)
    for key, value in stage.state_dict().items():
        assert torch.equal(prior.vq.state_dict()[key], value), key


def _test_prior(compose_cfg, tmp_path, vq_ckpt, classifier_ckpt=None) -> dict[str, float]:
    """``train.py stage=prior ... trainer.max_epochs=1 test=true`` (a tiny prior, scored
    by ``classifier_ckpt`` if given); its final metrics."""
    overrides = [
        *prior_overrides(vq_ckpt, classifier_ckpt),
        "logger=csv",
        "trainer.max_epochs=1",
        f"stage.module.token_cache_dir={tmp_path / 'tokens'}",
        "test=true",
    ]
    return train(compose_cfg("train", overrides))


def test_prior_test_step_logs_token_metrics_and_generated_scores(
    compose_cfg, tmp_path, tiny_vq_ckpt, tiny_classifier_ckpt
):
    metrics = _test_prior(compose_cfg, tmp_path, tiny_vq_ckpt, tiny_classifier_ckpt)
    run = tmp_path / "run"
    summary = json.loads((run / "summary.json").read_text())
    keys = PRIOR_TEST_KEYS | SCORED_TEST_KEYS
    assert set(metrics) >= keys and set(summary["metrics"]) >= set(metrics)
    assert _logged_keys(run) >= keys
    assert metrics["test/fid"] > 0 and 0 <= metrics["test/accuracy_generated"] <= 1
    assert 0 <= metrics["test/token_accuracy"] <= 1
    assert metrics["test/perplexity"] == pytest.approx(math.exp(metrics["test/loss"]), rel=1e-4)


def test_prior_test_step_without_an_evaluator_logs_token_metrics(
    compose_cfg, tmp_path, tiny_vq_ckpt
):
    metrics = _test_prior(compose_cfg, tmp_path, tiny_vq_ckpt)
    assert set(metrics) >= PRIOR_TEST_KEYS and not SCORED_TEST_KEYS & set(metrics)


def test_prior_test_scores_against_the_test_clips_then_validation_against_its_own(tiny_vq_ckpt):
    """The real set of test/fid is the test clips, not the validation clips a fit kept;
    a validation after the test scores against the validation clips again."""
    stage = PriorStage(
        {**TINY_PRIOR, "max_frames": 64, "max_steps": 32},
        str(tiny_vq_ckpt),
        num_classes=12,
        trained_frames=32,
    )
    stage.generated_score = GeneratedMotionScore(tiny_evaluator(num_classes=12))
    counts = count_scored_motions(stage.generated_score)
    _, config = load_stage(tiny_vq_ckpt)
    datamodule = build_datamodule(config["data"])
    datamodule.prepare_data()
    datamodule.eval_batch_size = 4
    quiet = {"accelerator": "cpu", "logger": False, "enable_progress_bar": False}
    trainer = L.Trainer(**quiet, enable_model_summary=False)
    # one test batch: fewer clips than validation's, so the counts tell the sets apart
    tester = L.Trainer(**quiet, enable_model_summary=False, limit_test_batches=1)
    trainer.validate(stage, datamodule=datamodule, verbose=False)
    tested = tester.test(stage, datamodule=datamodule, verbose=False)[0]
    trainer.validate(stage, datamodule=datamodule, verbose=False)
    val = len(datamodule.dataset("val"))
    assert val > 4
    assert counts == [(val, val), (4, 4), (val, val)]
    assert set(tested) >= PRIOR_TEST_KEYS | SCORED_TEST_KEYS
