"""The protocol runner against generator test doubles: conditioning, seeds, statistics."""

import numpy as np
import pytest
import torch

from posegpt.data.batch import collate_motion
from posegpt.errors import BadInputError, ConfigError
from posegpt.evaluation.motion_set import MotionSet, RealClips
from posegpt.evaluation.protocol import (
    ProtocolSettings,
    chunk_seed,
    evaluate_features,
    from_generator,
    from_motion_set,
    novelty_reference,
    run_forecast_protocol,
    run_generation_protocol,
    set_quality,
    summarize,
)
from posegpt.metrics.diversity import Diversity
from posegpt.metrics.motion_quality import QUALITY_KEYS, motion_quality
from tests.evaluation_helpers import StillForecaster, clip_dataset, motion_set, tiny_evaluator

SETTINGS = ProtocolSettings(num_samples=40, repetitions=3, batch_size=16)


class RecordingGenerator:
    """Class-shaped noise for the requested labels; records what it was asked for."""

    def __init__(self) -> None:
        self.calls = []
        self.templates = torch.randn(4, 1, 24, 3, generator=torch.Generator().manual_seed(9))

    def __call__(self, action, length, seed):
        self.calls.append((action.clone(), length.clone(), seed))
        g = torch.Generator().manual_seed(seed)
        frames = int(length.max()) + 5  # more frames than asked: the runner cuts them
        return self.templates[action] + 0.2 * torch.randn(len(action), frames, 24, 3, generator=g)


def test_summary_is_mean_and_196_std_over_sqrt_n():
    values = [1.0, 2.0, 4.0, 7.0]
    out = summarize(values)
    assert out["mean"] == pytest.approx(3.5)
    assert out["ci95"] == pytest.approx(1.96 * np.std(values) / 2)
    assert summarize([3.0]) == {"mean": 3.0, "ci95": 0.0}


def test_generator_gets_the_labels_and_lengths_of_the_real_draw_with_chunk_seeds():
    pool, evaluator, generator = motion_set(), tiny_evaluator(), RecordingGenerator()
    result = run_generation_protocol(evaluator, pool, SETTINGS, from_generator(generator, 16))
    assert len(generator.calls) == 3 * 3  # 40 motions in chunks of 16, three repetitions
    for r in range(3):
        condition = pool.draw(40, [r, 0])
        calls = generator.calls[3 * r : 3 * r + 3]
        assert torch.equal(torch.cat([c[0] for c in calls]), condition.action)
        assert torch.equal(torch.cat([c[1] for c in calls]), condition.length)
        assert [c[2] for c in calls] == [chunk_seed(r, c) for c in range(3)]
    assert len({c[2] for c in generator.calls}) == 9
    assert (
        set(result.metrics)
        == set(result.real)
        == {"fid", "accuracy", "diversity", "multimodality", *QUALITY_KEYS}
    )
    fids = [row["generated"]["fid"] for row in result.repetitions]
    assert result.metrics["fid"] == summarize(fids)
    assert result.metrics["fid"]["mean"] > 2 * result.real["fid"]["mean"]  # noise is far from real
    again = run_generation_protocol(
        evaluator, pool, SETTINGS, from_generator(RecordingGenerator(), 16)
    )
    assert again.metrics == result.metrics and again.real == result.real  # seeded throughout


def test_motion_quality_of_each_row_is_that_of_its_motions_within_their_lengths():
    pool, evaluator = motion_set(), tiny_evaluator()
    result = run_generation_protocol(evaluator, pool, SETTINGS, lambda condition, seed: condition)
    for r, row in enumerate(result.repetitions):
        for name, seed in (("generated", [r, 0]), ("real", [r, 1])):
            motions = pool.draw(40, seed)
            valid = torch.arange(motions.joints.shape[1])[None] < motions.length[:, None]
            expected = motion_quality(motions.joints, valid, fps=20.0)
            assert {k: row[name][k] for k in expected} == pytest.approx(expected, nan_ok=True)
    unknown = MotionSet(pool.joints, pool.action, pool.length)
    assert set_quality(unknown) == {}  # no frame rate: not scored
    assert set_quality(unknown, fps=20.0) == pytest.approx(set_quality(pool), nan_ok=True)


def test_generated_set_equal_to_the_real_draw_scores_as_the_real_draw():
    pool, evaluator = motion_set(), tiny_evaluator()
    result = run_generation_protocol(evaluator, pool, SETTINGS, lambda condition, seed: condition)
    condition = pool.draw(40, [2, 0])
    features, logits = evaluate_features(evaluator, condition, 16, pad_short=True)
    last = result.repetitions[2]["generated"]
    assert last["fid"] == pytest.approx(0.0, abs=1e-9)
    assert last["accuracy"] == pytest.approx(
        float((logits.argmax(-1) == condition.action).float().mean())
    )
    diversity = Diversity(seed=2)
    diversity.update(features)
    assert last["diversity"] == pytest.approx(float(diversity.compute()))
    assert result.real["fid"]["mean"] > 0  # the second draw is another set


def test_real_row_alone_and_a_motion_file_source():
    pool, evaluator = motion_set(), tiny_evaluator()
    real_only = run_generation_protocol(evaluator, pool, SETTINGS)
    assert real_only.metrics == {} and "fid" in real_only.real
    file_motions = motion_set(num=40, seed=5)
    result = run_generation_protocol(evaluator, pool, SETTINGS, from_motion_set(file_motions))
    assert result.real == real_only.real  # the real row does not depend on the generated side
    assert result.metrics["fid"]["mean"] > 0


def test_multi_label_sets_report_map_and_duplicate_per_label():
    pool = motion_set()
    hot = torch.nn.functional.one_hot(pool.action, 4).float()
    hot[::3, (pool.action[::3] + 1) % 4] = 1.0  # a second label on every third motion
    pool = MotionSet(pool.joints, hot, pool.length, pool.fps)
    result = run_generation_protocol(tiny_evaluator(), pool, SETTINGS, lambda c, s: c)
    assert {"map", "accuracy", "multimodality"} <= set(result.metrics)
    assert result.repetitions[0]["generated"]["multimodality_classes"] == 4


def test_padding_choice_reads_the_evaluator_at_the_crop_end_or_the_motion_end():
    pool, evaluator = motion_set(), tiny_evaluator()
    padded, _ = evaluate_features(evaluator, pool, 16, pad_short=True)
    own, _ = evaluate_features(evaluator, pool, 16, pad_short=False)
    full = pool.length == pool.joints.shape[1]
    assert torch.allclose(padded[full], own[full], atol=1e-6)
    assert not torch.allclose(padded[~full], own[~full], atol=1e-3)
    with pytest.raises(ConfigError, match="25 fps"):
        evaluator.fps = 20.0
        evaluate_features(
            evaluator, MotionSet(pool.joints, pool.action, pool.length, 25.0), 16, True
        )


def test_bad_generators_and_settings_are_refused():
    pool, evaluator = motion_set(), tiny_evaluator()

    def short(action, length, seed):
        return torch.zeros(len(action), 3, 24, 3)

    with pytest.raises(ValueError, match="3 frames for lengths up to"):
        run_generation_protocol(evaluator, pool, SETTINGS, from_generator(short, 16))
    with pytest.raises(ValueError, match=r"expected \(16, T, 24, 3\)"):
        run_generation_protocol(
            evaluator,
            pool,
            SETTINGS,
            from_generator(lambda a, n, s: torch.zeros(len(a), 30, 72), 16),
        )
    with pytest.raises(ConfigError, match="eval.repetitions must be at least 1"):
        ProtocolSettings(repetitions=0)
    with pytest.raises(ConfigError, match="FID needs two"):
        ProtocolSettings(num_samples=1)


def test_real_clip_draws_are_seeded_random_crops():
    dataset = clip_dataset([30, 50, 80, 25, 60, 45], seq_len=40)
    clips = RealClips(dataset, fps=20.0)
    a, b, c = clips.draw(5, [0, 0]), clips.draw(5, [0, 0]), clips.draw(5, [0, 1])
    assert torch.equal(a.joints, b.joints) and not torch.equal(a.joints, c.joints)
    assert a.joints.shape[1:] == (40, 24, 3) and (a.length <= 40).all()
    assert torch.allclose(a.joints[:, 0, 0, [0, 2]], torch.zeros(5, 2), atol=1e-5)  # canonical
    big = clips.draw(20, [1, 0])  # more than the split holds: drawn with replacement
    assert len(big) == 20 and set(big.length.tolist()) <= {30, 40, 25}
    with pytest.raises(BadInputError, match="no clips"):
        RealClips(clip_dataset([], seq_len=40), fps=20.0)


def test_forecast_protocol_scores_the_future_frames_only():
    dataset = clip_dataset([30, 50, 8, 60, 45], seq_len=40)
    forecaster = StillForecaster()
    result = run_forecast_protocol(forecaster, dataset, 10, 3, repetitions=2, batch_size=2)
    assert result.skipped == 1 and result.num_inputs == 4  # the 8-frame clip has no future
    assert [c[0] for c in forecaster.calls] == [10, 10, 10, 10]
    assert [c[3] for c in forecaster.calls] == [
        chunk_seed(r, b) for r in range(2) for b in range(2)
    ]
    errors = []
    for i in (0, 1, 3, 4):
        joints = collate_motion([dataset[i]]).joints()[0].numpy()
        future = joints[10:]
        errors.append(np.linalg.norm(future - joints[9], axis=-1).mean(-1))
    assert result.metrics["ade"]["mean"] == pytest.approx(
        np.mean([e.mean() for e in errors]), rel=1e-5
    )
    assert result.metrics["fde"]["mean"] == pytest.approx(
        np.mean([e[-1] for e in errors]), rel=1e-5
    )
    assert result.metrics["apd"]["mean"] == 0 and result.metrics["ade"]["ci95"] == 0
    with pytest.raises(BadInputError, match="no clip is longer than eval.observed_frames=60"):
        run_forecast_protocol(forecaster, dataset, 60, 3, repetitions=1, batch_size=2)
    with pytest.raises(ConfigError, match="observed_frames must be at least 1"):
        run_forecast_protocol(forecaster, dataset, 0, 3, repetitions=1, batch_size=2)
    with pytest.raises(ValueError, match="the forecaster returned"):
        run_forecast_protocol(lambda o, n, k, s: torch.zeros(2, 24, 3), dataset, 10, 3, 1, 2)


def test_novelty_sees_a_generator_that_replays_its_training_clips():
    """Both rows get their median distance to the nearest training clip; a generator that
    hands back training crops sits at about 0, held-out clips well above it."""
    train = clip_dataset([48] * 12, seq_len=40, num_classes=4, seed=1)
    held_out = clip_dataset([48] * 12, seq_len=40, num_classes=4, seed=2)
    evaluator = tiny_evaluator()
    settings = ProtocolSettings(num_samples=12, repetitions=1, batch_size=8)
    reference = novelty_reference(train, 20.0, evaluator, settings, frames=16)
    assert reference.windows.shape[1] == 8 * 72 and reference.frames == 16  # every 2nd frame
    replayed = RealClips(train, 20.0)

    def replay(condition, seed):
        return replayed.draw(len(condition), [seed, 7])

    result = run_generation_protocol(
        evaluator, RealClips(held_out, 20.0), settings, replay, reference
    )
    real, generated = result.real, result.metrics
    assert generated["novelty_joints_m"]["mean"] < 0.02 * real["novelty_joints_m"]["mean"]
    assert generated["novelty_features"]["mean"] < real["novelty_features"]["mean"]
    plain = run_generation_protocol(evaluator, RealClips(held_out, 20.0), settings, replay)
    assert "novelty_joints_m" not in plain.real  # no training clips given: not measured
