"""``eval.task=sequence``: long motions of random sequences of actions, made by a
generating stage and scored per segment and at each switch
(:class:`posegpt.metrics.sequence.SequenceScore`) against real clips."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol

import torch

from posegpt.errors import ConfigError
from posegpt.evaluation.protocol import MotionPool
from posegpt.metrics.sequence import SequenceScore, acceleration_percentile
from posegpt.models.evaluator import MotionEvaluator

REAL_CLIPS = 256  # real clips drawn for the reference percentile


class SequenceGenerator(Protocol):
    """What ``eval.task=sequence`` scores: the label of every frame (N, T) and a seed ->
    joints (N, T, 24, 3) in metres (``PriorSampler.sequence_generator``)."""

    def __call__(self, frame_action: torch.Tensor, seed: int) -> torch.Tensor: ...


def random_sequences(
    num: int, num_classes: int, segments: int, segment_frames: int, seed: int
) -> torch.Tensor:
    """(num, segments * segment_frames) per-frame labels: ``segments`` actions drawn with
    ``seed``, each different from the one before, ``segment_frames`` frames each."""
    g = torch.Generator().manual_seed(seed)
    actions = torch.randint(0, num_classes, (num, 1), generator=g)
    for _ in range(segments - 1):
        step = torch.randint(1, num_classes, (num, 1), generator=g)  # never the same again
        actions = torch.cat([actions, (actions[:, -1:] + step) % num_classes], 1)
    return actions.repeat_interleave(segment_frames, dim=1)


def run_sequence_protocol(
    generate: SequenceGenerator,
    evaluator: MotionEvaluator,
    real: MotionPool,
    fps: float,
    settings: Mapping[str, Any],
    batch_size: int,
    seed: int = 0,
) -> dict[str, Any]:
    """Generate ``settings["num_sequences"]`` motions of ``settings["segments"]`` random
    actions of ``settings["segment_frames"]`` frames each, and score them: per-segment
    recognition by the evaluator and the peak accelerations at the switches against up to
    :data:`REAL_CLIPS` clips drawn from ``real``, whose 99th percentile of per-frame
    acceleration is the reference (``peak_ratio_*``: peaks over it)."""
    num_sequences = int(settings["num_sequences"])
    segments, segment_frames = int(settings["segments"]), int(settings["segment_frames"])
    if evaluator.num_classes < 2 and segments > 1:
        raise ConfigError("eval.task=sequence needs at least two classes")
    if segments < 1 or segment_frames < 3 or num_sequences < 1:
        raise ConfigError(
            "eval.sequence: segments >= 1, segment_frames >= 3 and eval.num_samples >= 1"
        )
    drawn = real.draw(min(len(real), REAL_CLIPS), [seed, 3])
    reference = acceleration_percentile(drawn.joints, drawn.length, fps)
    labels = random_sequences(num_sequences, evaluator.num_classes, segments, segment_frames, seed)
    table = [(i * segment_frames, (i + 1) * segment_frames) for i in range(segments)]
    score = SequenceScore(evaluator, fps)
    for start in range(0, num_sequences, batch_size):
        chunk = labels[start : start + batch_size]
        joints = generate(chunk, seed + start).float()
        parts = [[(a, b, int(row[a])) for a, b in table] for row in chunk]
        score.update(joints.to(chunk.device), torch.full((len(chunk),), chunk.shape[1]), parts)
    result = score.compute()
    peaks = result.pop("peaks")
    ratios = peaks / reference
    return {
        **{k: float(v) for k, v in result.items()},
        "real_acceleration_p99": reference,
        "peak_ratio_mean": float(ratios.mean()) if ratios.numel() else float("nan"),
        "peak_ratio_max": float(ratios.max()) if ratios.numel() else float("nan"),
        "within_2x": float((ratios <= 2).double().mean()) if ratios.numel() else float("nan"),
        "num_sequences": num_sequences,
        "segments_per_sequence": segments,
        "segment_frames": segment_frames,
    }
