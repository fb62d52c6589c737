"""Scores of long motions made from a sequence of actions (``eval.task=sequence``).

- Per-segment recognition: each segment (start, end, action) of a motion is cut out, less
  ``margin`` frames on each side that borders another segment (the transition itself
  belongs to neither action), and the evaluator classifies it; the score is the fraction
  of segments whose top class is their action.
- Transition smoothness: the joint acceleration |p(t+1) - 2 p(t) + p(t-1)| * fps², in
  m/s², of the fastest joint in each frame; a boundary's peak is its largest value within
  ``window`` frames of the switch. Peaks are compared with the same per-frame acceleration
  of real clips, through a high percentile of it (99th): a transition is smooth when its
  peak stays within a small multiple of what real motion reaches anyway.

Joints are (B, T, 24, 3) metres with valid lengths (B,); segments are given per motion as
lists of (start, end, action) with ``end`` exclusive (``posegpt.sampling.actions``
builds them from a request, ``posegpt.data.segments`` from per-frame labels).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Protocol

import torch
from torchmetrics import Metric
from torchmetrics.utilities import dim_zero_cat

from posegpt.body import NUM_JOINTS
from posegpt.errors import ConfigError
from posegpt.metrics.protocol import MotionPool
from posegpt.models.evaluator import MotionEvaluator

SMOOTHNESS_WINDOW = 5  # frames on each side of a switch
REAL_PERCENTILE = 99.0
REAL_CLIPS = 256  # real clips drawn for the reference percentile
Segments = Sequence[tuple[int, int, int]]


def frame_acceleration(joints: torch.Tensor, length: torch.Tensor, fps: float) -> torch.Tensor:
    """(B, T) the largest joint acceleration (m/s²) at every frame; NaN where it is not
    defined (the first and last valid frames, and padding)."""
    if joints.ndim != 4 or joints.shape[2:] != (NUM_JOINTS, 3):
        raise ValueError(f"joints must be (B, T, {NUM_JOINTS}, 3), got {tuple(joints.shape)}")
    x = joints.double()
    acc = (x[:, 2:] - 2 * x[:, 1:-1] + x[:, :-2]).norm(dim=-1).amax(-1) * fps**2
    out = torch.full(joints.shape[:2], float("nan"), dtype=torch.float64, device=joints.device)
    out[:, 1:-1] = acc
    t = torch.arange(joints.shape[1], device=joints.device)
    inside = (t[None] >= 1) & (t[None] < length.to(joints.device)[:, None] - 1)
    return out.masked_fill(~inside, float("nan"))


def acceleration_percentile(
    joints: torch.Tensor, length: torch.Tensor, fps: float, q: float = REAL_PERCENTILE
) -> float:
    """The ``q``-th percentile of :func:`frame_acceleration` over every defined frame (the
    reference of real clips)."""
    acc = frame_acceleration(joints, length, fps)
    values = acc[~acc.isnan()]
    if values.numel() == 0:
        raise ValueError("no frame with a defined acceleration (clips under three frames)")
    return float(torch.quantile(values, q / 100.0))


def boundaries(segments: Segments) -> list[int]:
    """The frames where the action switches (the start of every segment but the first)."""
    return [start for start, _, _ in segments[1:]]


class SequenceScore(Metric):
    """Per-segment recognition and the peak accelerations at switches, over motions
    updated in batches (states summed and gathered across processes).

    Args:
        evaluator: the classifier that recognises each segment.
        fps: the motions' frame rate.
        margin: frames left out of a segment on each side bordering another segment.
        window: frames on each side of a switch searched for its peak acceleration.
    """

    full_state_update = False

    def __init__(
        self,
        evaluator: MotionEvaluator,
        fps: float,
        margin: int = SMOOTHNESS_WINDOW,
        window: int = SMOOTHNESS_WINDOW,
        **kwargs,
    ) -> None:
        super().__init__(**kwargs)
        self.evaluator = evaluator
        self.fps = fps
        self.margin = margin
        self.window = window
        self.add_state("correct", torch.zeros((), dtype=torch.long), dist_reduce_fx="sum")
        self.add_state("segments", torch.zeros((), dtype=torch.long), dist_reduce_fx="sum")
        self.add_state("peaks", [], dist_reduce_fx="cat")

    def _crops(
        self, joints: torch.Tensor, segments: Sequence[Segments]
    ) -> tuple[list[torch.Tensor], list[int]]:
        crops, actions = [], []
        for motion, parts in zip(joints, segments, strict=True):
            last = len(parts) - 1
            for i, (start, end, action) in enumerate(parts):
                lo = start + (self.margin if i > 0 else 0)
                hi = end - (self.margin if i < last else 0)
                if hi - lo < 2:  # too short once its transitions are cut: keep it whole
                    lo, hi = start, end
                crops.append(motion[lo:hi])
                actions.append(action)
        return crops, actions

    def update(
        self, joints: torch.Tensor, length: torch.Tensor, segments: Sequence[Segments]
    ) -> None:
        """Motions (B, T, 24, 3) with lengths (B,) and their segments (B lists)."""
        crops, actions = self._crops(joints, segments)
        if crops:
            frames = torch.tensor([c.shape[0] for c in crops], device=joints.device)
            padded = torch.zeros(len(crops), int(frames.max()), NUM_JOINTS, 3, device=joints.device)
            for i, crop in enumerate(crops):
                padded[i, : crop.shape[0]] = crop
                padded[i, crop.shape[0] :] = crop[-1]
            predicted = self.evaluator(padded, frames).logits.argmax(-1)
            target = torch.tensor(actions, device=predicted.device)
            self.correct += (predicted == target).sum()
            self.segments += len(actions)
        acc = frame_acceleration(joints, length, self.fps)
        peaks = []
        for row, parts in zip(acc, segments, strict=True):
            for switch in boundaries(parts):
                near = row[max(0, switch - self.window) : switch + self.window + 1]
                near = near[~near.isnan()]
                if near.numel():
                    peaks.append(near.max())
        if peaks:
            self.peaks.append(torch.stack(peaks))

    def compute(self) -> dict[str, torch.Tensor]:
        """``segment_accuracy`` and the boundary peaks (m/s²): their number, mean and max,
        and all of them (``peaks``) for comparisons with a real reference."""
        peaks = dim_zero_cat(self.peaks) if self.peaks else torch.zeros(0, dtype=torch.float64)
        nan = torch.tensor(float("nan"), dtype=torch.float64)
        return {
            "segment_accuracy": self.correct.double() / self.segments if self.segments else nan,
            "segments": self.segments,
            "boundaries": torch.tensor(peaks.numel()),
            "peak_acceleration_mean": peaks.mean() if peaks.numel() else nan,
            "peak_acceleration_max": peaks.max() if peaks.numel() else nan,
            "peaks": peaks,
        }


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
