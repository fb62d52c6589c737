"""Action x style end to end on the synthetic set's tempo tag (data.style_from=tempo): a
style classifier (data.target=style), a prior conditioned on action and style, sample.py's
style=, per-segment styles and their bad input, and eval.py's style figures."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from posegpt.cli.eval import evaluate
from posegpt.cli.sample import sample
from posegpt.cli.train import train
from posegpt.errors import ConfigError
from posegpt.stages.loading import load_stage
from tests.conftest import TINY_CLASSIFIER, TINY_DATA, prior_overrides

STYLED = ["data.style_from=tempo"]


@pytest.fixture(scope="module")
def styled_runs(tmp_path_factory, cache_dir, tiny_vq_ckpt, tiny_classifier_ckpt):
    """A style classifier and a style prior (scored in training by the action
    classifier) on the tiny synthetic set: their last checkpoints."""
    from tests.conftest import train_in

    root = tmp_path_factory.mktemp("styled")
    style_classifier = [*TINY_CLASSIFIER, *STYLED, "data.target=style"]
    train_in(root / "style_classifier", cache_dir, style_classifier)
    prior = [
        *prior_overrides(tiny_vq_ckpt, tiny_classifier_ckpt),
        *STYLED,
        "logger=none",
        "trainer.max_epochs=2",
        f"stage.module.token_cache_dir={root / 'tokens'}",
    ]
    metrics = train_in(root / "prior", cache_dir, prior)
    assert np.isfinite(metrics["val/fid"]) and metrics["val/loss"] > 0
    return {
        "style_classifier": root / "style_classifier" / "run" / "checkpoints" / "last.ckpt",
        "prior": root / "prior" / "run" / "checkpoints" / "last.ckpt",
    }


def test_the_style_classifier_learns_the_styles(styled_runs):
    module, stored = load_stage(styled_runs["style_classifier"])
    assert module.hparams.class_names == ["slow", "fast"]
    assert module.hparams.num_classes == 2
    assert stored["data"]["target"] == "style"


def test_the_style_prior_keeps_its_styles_and_samples_them(styled_runs, compose_cfg, tmp_path):
    module, _ = load_stage(styled_runs["prior"])
    assert module.style_names == ["slow", "fast"]
    assert module.gpt.num_styles == 2 and module.gpt.style_dropout > 0
    out = tmp_path / "walk_fast"
    path = sample(
        compose_cfg(
            "sample",
            [
                f"ckpt={styled_runs['prior']}",
                "action=walk",
                "style=fast",
                "num_samples=2",
                "render=none",
                f"out={out}",
            ],
        )
    )
    with np.load(path) as data:
        assert data["style"].tolist() == [1, 1]
        assert data["style_names"].tolist() == ["slow", "fast"]
    # the style changes what is drawn: the same seed, another style
    fast = np.load(path)["joints"]
    slow_path = sample(
        compose_cfg(
            "sample",
            [
                f"ckpt={styled_runs['prior']}",
                "action=walk",
                "style=slow",
                "num_samples=2",
                "render=none",
                f"out={tmp_path / 'walk_slow'}",
            ],
        )
    )
    assert not np.allclose(fast, np.load(slow_path)["joints"])


def test_a_sequence_takes_a_style_per_segment(styled_runs, compose_cfg, tmp_path):
    common = [f"ckpt={styled_runs['prior']}", "num_samples=1", "render=none"]
    path = sample(
        compose_cfg(
            "sample",
            [*common, "actions=[walk/slow:20,run/fast:20,wave:10]", f"out={tmp_path / 'a'}"],
        )
    )
    with np.load(path) as data:
        frames = data["frame_style"][0]
        assert frames[:20].tolist() == [0] * 20
        assert frames[20:40].tolist() == [1] * 20
        assert frames[40:50].tolist() == [-1] * 10  # no style named: any
        assert data["style"].tolist() == [0]
    listed = sample(
        compose_cfg(
            "sample",
            [*common, "actions=[walk:20,run:20]", "styles=[fast,slow]", f"out={tmp_path / 'b'}"],
        )
    )
    with np.load(listed) as data:
        assert data["frame_style"][0, [0, 19, 20, 39]].tolist() == [1, 1, 0, 0]


def test_bad_style_requests_are_one_line_and_exit_2(
    styled_runs, scored_prior, compose_cfg, tmp_path, capsys
):
    styled, plain = styled_runs["prior"], scored_prior[0] / "checkpoints" / "last.ckpt"
    for overrides, message in (
        ([f"ckpt={styled}", "style=tired"], "style='tired': unknown; styles: slow, fast"),
        ([f"ckpt={styled}", "style=5"], "style=5: ids are 0..1"),
        ([f"ckpt={plain}", "style=fast"], "this prior is not conditioned on a style"),
        ([f"ckpt={plain}", "actions=[walk/fast:20]"], "this prior is not conditioned on a style"),
        (
            [f"ckpt={styled}", "actions=[walk:20,run:20]", "styles=[fast]"],
            "styles: 1 styles for the 2 segments of actions=",
        ),
        (
            [f"ckpt={styled}", "actions=[walk/slow:20,run:20]", "styles=[fast,slow]"],
            "not both",
        ),
        ([f"ckpt={styled}", "styles=[fast]"], "styles=[...] gives each segment"),
        (
            [f"ckpt={styled}", "style=fast", "actions=[walk:20]", "styles=[slow]"],
            "give style= (every segment) or styles=[...] (one per segment), not both",
        ),
        ([f"ckpt={styled}", "sampling.guidance_style=2"], "guides the motion towards a style"),
        (["style=fast"], "style= and styles= pick a prior's style: give ckpt="),
    ):
        with pytest.raises(SystemExit) as stop:
            sample(compose_cfg("sample", [*overrides, "render=none", f"out={tmp_path / 'x'}"]))
        assert stop.value.code == 2
        err = capsys.readouterr().err
        assert message in err, (message, err)
        assert err.count("\n") == 1


def test_eval_py_reports_style_figures(
    styled_runs, scored_prior, tiny_classifier_ckpt, compose_cfg, tmp_path
):
    common = [
        "data=synthetic",
        *TINY_DATA,
        *STYLED,
        "evaluator=classifier",
        f"evaluator.ckpt={tiny_classifier_ckpt}",
        f"style_evaluator.ckpt={styled_runs['style_classifier']}",
        "eval.num_samples=40",
        "eval.repetitions=2",
        "eval.foot_lock_row=false",
        "eval.novelty=false",
        "data.seq_len=32",
    ]
    out = tmp_path / "styled"
    evaluate(compose_cfg("eval", [*common, f"ckpt={styled_runs['prior']}", f"out={out}"]))
    results = json.loads((out / "metrics.json").read_text())
    for row in ("metrics", "real"):
        assert 0 <= results[row]["style_accuracy"]["mean"] <= 1
        assert results[row]["style_fid"]["mean"] >= 0
    cells = results["styles"]["generated"]["cells"]
    counted = sum(c["motions"] for styles in cells.values() for c in styles.values())
    assert counted == 40 * 2  # every generated motion of both repetitions, in one cell
    assert set(results["styles"]["real"]["per_style_fid"]) <= {"slow", "fast"}
    markdown = (out / "metrics.md").read_text()
    assert "## Style" in markdown and "Style accuracy per (action, style) cell" in markdown
    # a prior without styles is scored against the styles all the same (the ablation)
    plain = tmp_path / "plain"
    ckpt = scored_prior[0] / "checkpoints" / "last.ckpt"
    evaluate(compose_cfg("eval", [*common, f"ckpt={ckpt}", f"out={plain}"]))
    assert "style_accuracy" in json.loads((plain / "metrics.json").read_text())["metrics"]
    # a style evaluator needs real clips with styles, and a classifier of those styles
    unstyled = [o for o in common if o not in STYLED]
    with pytest.raises(ConfigError, match="scores styles against real clips that have them"):
        evaluate.__wrapped__(compose_cfg("eval", [*unstyled, f"ckpt={ckpt}", f"out={plain}"]))
    wrong = [*common, f"style_evaluator.ckpt={tiny_classifier_ckpt}"]
    with pytest.raises(ConfigError, match="the data's styles are slow, fast"):
        evaluate.__wrapped__(compose_cfg("eval", [*wrong, f"ckpt={ckpt}", f"out={plain}"]))


def test_guidance_on_each_condition_runs_and_is_refused_without_styles(styled_runs, scored_prior):
    from posegpt.sampling.settings import SamplingSettings

    module, _ = load_stage(styled_runs["prior"])
    sampler = module.sampler()
    action, length = torch.tensor([0, 1]), torch.tensor([32, 32])
    style = torch.tensor([0, 1])
    draws = {}
    for guidance, guidance_style in ((1.0, 1.0), (1.0, 2.0), (2.0, 2.0)):
        settings = SamplingSettings(guidance=guidance, guidance_style=guidance_style)
        motion = sampler.sample_motions(
            action,
            length,
            style=style,
            sampling=settings,
            generator=torch.Generator().manual_seed(0),
        )
        draws[(guidance, guidance_style)] = motion.indices
    assert not torch.equal(draws[(1.0, 1.0)], draws[(1.0, 2.0)])
    plain, _ = load_stage(scored_prior[0] / "checkpoints" / "last.ckpt")
    with pytest.raises(ConfigError, match="guidance_style needs a prior conditioned on a style"):
        plain.sampler().sample_motions(
            action, length, sampling=SamplingSettings(guidance_style=2.0)
        )


def test_a_style_prior_trains_on_transition_crops_with_per_step_styles(compose_cfg, tiny_vq_ckpt):
    overrides = [
        *prior_overrides(tiny_vq_ckpt),
        *STYLED,
        "logger=none",
        "trainer.max_epochs=1",
        "data.augment.transition_prob=0.5",
        "data.augment.transition_frames=4",
        "data.tokens=online",
        "stage.module.per_step_labels=true",
    ]
    assert train(compose_cfg("train", overrides))["val/loss"] > 0


def test_a_style_prior_refuses_data_without_its_styles(styled_runs, compose_cfg, tiny_vq_ckpt):
    overrides = [*prior_overrides(tiny_vq_ckpt), *STYLED, "logger=none", "data.target=style"]
    with pytest.raises(ConfigError, match="data.target must be action"):
        train(compose_cfg("train", overrides))
