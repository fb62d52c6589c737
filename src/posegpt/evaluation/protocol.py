"""The evaluation protocol of action-conditioned motion generation, and of forecasting.

Generation (the protocol HumanAct12 results are reported with, from Action2Motion to
ACTOR and MDM; README.md, "Evaluation"), one repetition with seed r:

1. draw ``num_samples`` real clips (labels, lengths and random crops from seed (r, 0));
2. get as many generated motions: a model generates them for the labels and lengths of
   that draw (:class:`MotionGenerator`), or they are drawn from a file of motions made
   by any model;
3. draw a second, independent set of real clips (seed (r, 1)): the "real" row;
4. score both against the first draw with the evaluator: FID, accuracy (and mean
   average precision for multi-label data), diversity and multimodality; and both on
   their joints alone: the motion quality of :mod:`posegpt.metrics.motion_quality` (the
   foot skating ratio, foot sliding, floating, penetration, acceleration, jerk); and, given
   the training clips (:class:`NoveltyReference`), both sets' median distance to their
   nearest training clip (:mod:`posegpt.metrics.novelty`), so that a generator replaying
   its training data shows beside the held-out real clips.

``repetitions`` repetitions with seeds 0..n-1 give mean and 1.96 * std / sqrt(n) (std
over repetitions, ddof 0, as the reference tables compute it).

Forecasting: every held-out clip longer than ``observed_frames`` is cut after them; a
model proposes ``samples_per_input`` continuations (:class:`Forecaster`), scored by
best-of-N ADE and FDE and by APD (:mod:`posegpt.metrics.forecast`).

The model side is two seams a generating stage implements (:class:`GeneratingStage`,
:class:`ForecastingStage`); everything here works on joint positions only.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch

from posegpt.body.skeleton import NUM_JOINTS
from posegpt.data.batch import MotionBatch, collate_motion
from posegpt.data.datamodule import MotionDataModule, MotionDataset
from posegpt.errors import BadInputError, ConfigError
from posegpt.evaluation.motion_set import (
    MotionSet,
    RealClips,
    Seed,
    pad_after_length,
    read_motion_set,
)
from posegpt.evaluation.styles import cell_table, style_scores
from posegpt.metrics.classification import MeanAveragePrecision, label_accuracy
from posegpt.metrics.diversity import Diversity, Multimodality, expand_multi_label
from posegpt.metrics.fid import FrechetDistance
from posegpt.metrics.forecast import ForecastMetrics
from posegpt.metrics.motion_quality import QUALITY_KEYS, motion_quality
from posegpt.metrics.novelty import (
    NOVELTY_KEYS,
    canonical_windows,
    first_windows,
    nearest_distances,
    sliding_windows,
)
from posegpt.models.evaluator import MotionEvaluator

log = logging.getLogger(__name__)


class MotionGenerator(Protocol):
    """Generates motions for given labels and lengths.

    ``action`` (N,) class ids or (N, C) multi-hot, ``length`` (N,) frames, ``seed`` an int
    that fixes every random draw -> joints (N, T, 24, 3), T >= max(length), metres, in our
    frame (y up, facing +z); frames past a motion's length are ignored. Inputs come on the
    CPU; the output may be on any device. Where the real clips have styles, the keyword
    ``style`` (N,) gives the styles asked for (a generator without a style condition
    ignores it; the protocol scores its motions against them all the same).
    """

    def __call__(
        self, action: torch.Tensor, length: torch.Tensor, seed: int, **style: torch.Tensor
    ) -> torch.Tensor: ...


class Forecaster(Protocol):
    """Continues observed motions.

    ``observed``: a MotionBatch of the first K frames of B clips (rot6d (B, K, 24, 6),
    trans (B, K, 3), action, length = K); ``length`` (B,) the total frames wanted (K plus
    the future); ``num_samples`` N; ``seed`` an int that fixes every random draw ->
    joints (B, N, T, 24, 3), T >= max(length): whole motions, the observed frames
    included, in the world frame of ``observed.joints()``. Inputs come on the CPU; the
    output may be on any device.
    """

    def __call__(
        self, observed: MotionBatch, length: torch.Tensor, num_samples: int, seed: int
    ) -> torch.Tensor: ...


@runtime_checkable
class GeneratingStage(Protocol):
    """A stage whose checkpoints ``eval.py ckpt=...`` scores by the generation protocol.

    ``sampling``: eval.py's ``sampling:`` block, a
    :class:`posegpt.sampling.settings.SamplingSettings`. A prior stage generates through
    its sampler (``PriorStage.sampler()``), which is one."""

    def motion_generator(self, sampling: Any) -> MotionGenerator: ...


@runtime_checkable
class ForecastingStage(Protocol):
    """A stage whose checkpoints ``eval.py ckpt=... eval.task=forecast`` scores."""

    def forecaster(self, sampling: Any) -> Forecaster: ...


class MotionPool(Protocol):
    """Where the real motions come from: a :class:`~posegpt.evaluation.motion_set.RealClips`
    or a :class:`~posegpt.evaluation.motion_set.MotionSet` (a reference file)."""

    def __len__(self) -> int: ...

    def draw(self, num: int, seed: Seed) -> MotionSet: ...


# One repetition's generated set, from the real draw whose labels and lengths it copies.
GeneratedSource = Callable[[MotionSet, int], MotionSet]


@dataclass
class ProtocolSettings:
    """The protocol's numbers (``eval.*``).

    num_samples: motions per set and repetition (1000 in MDM).
    repetitions: repetitions with seeds 0..n-1 (20).
    diversity_pairs: S_d (200). multimodality_pairs: S_l per class (20).
    batch_size: motions per evaluator (and generator) call.
    pad_short: the evaluator reads every motion at the end of the set's T frames, short
        ones padded with their last pose (what the reference implementations do with
        60-frame crops); false reads each at its own last frame.
    """

    num_samples: int = 1000
    repetitions: int = 20
    diversity_pairs: int = 200
    multimodality_pairs: int = 20
    batch_size: int = 256
    pad_short: bool = True

    def __post_init__(self) -> None:
        for key in (
            "num_samples",
            "repetitions",
            "diversity_pairs",
            "multimodality_pairs",
            "batch_size",
        ):
            if getattr(self, key) < 1:
                raise ConfigError(f"eval.{key} must be at least 1, got {getattr(self, key)}")
        if self.num_samples < 2:
            raise ConfigError(
                f"eval.num_samples must be at least 2 (FID needs two), got {self.num_samples}"
            )

    @classmethod
    def from_config(
        cls, node: Mapping[str, Any], num_samples: int | None = None
    ) -> ProtocolSettings:
        """The settings of eval.py's ``eval`` node (``num_samples`` overrides its own)."""
        return cls(
            num_samples=num_samples if num_samples is not None else int(node["num_samples"]),
            repetitions=int(node["repetitions"]),
            diversity_pairs=int(node["diversity_pairs"]),
            multimodality_pairs=int(node["multimodality_pairs"]),
            batch_size=int(node["batch_size"]),
            pad_short=bool(node["pad_short"]),
        )


def summarize(values: Sequence[float]) -> dict[str, float]:
    """Mean and 95% interval 1.96 * std / sqrt(n) (std with ddof 0) of repeated values."""
    arr = np.asarray(values, dtype=np.float64)
    return {"mean": float(arr.mean()), "ci95": float(1.96 * arr.std() / np.sqrt(len(arr)))}


def _chunks(num: int, size: int) -> Iterator[slice]:
    for start in range(0, num, size):
        yield slice(start, min(start + size, num))


def chunk_seed(seed: int, chunk: int) -> int:
    """The seed of one chunk of a repetition's calls to a model (a 31-bit int)."""
    return int(np.random.SeedSequence([seed, chunk]).generate_state(1)[0] >> 1)


def evaluate_features(
    evaluator: MotionEvaluator, motions: MotionSet, batch_size: int, pad_short: bool
) -> tuple[torch.Tensor, torch.Tensor]:
    """Features (N, D) and logits (N, C) of a set, in chunks of ``batch_size``."""
    if (
        motions.fps is not None
        and evaluator.fps is not None
        and abs(motions.fps - evaluator.fps) > 1e-6
    ):
        raise ConfigError(
            f"motions at {motions.fps:g} fps, but the evaluator ({evaluator.description}) "
            f"expects {evaluator.fps:g} fps"
        )
    device = evaluator.rotation.device
    features, logits = [], []
    for part in _chunks(len(motions), batch_size):
        joints = motions.joints[part].to(device)
        length = motions.length[part].to(device)
        if pad_short:
            length = torch.full_like(length, joints.shape[1])
        out = evaluator(joints, length)
        features.append(out.features.cpu())
        logits.append(out.logits.cpu())
    return torch.cat(features), torch.cat(logits)


def score_set(
    features: torch.Tensor,
    logits: torch.Tensor,
    action: torch.Tensor,
    reference: torch.Tensor,
    settings: ProtocolSettings,
    seed: int,
) -> dict[str, float]:
    """FID against the reference features, accuracy (and ``map`` for multi-hot labels),
    diversity and multimodality of one set. Diversity is over motions (one feature each);
    only multimodality, a per-class figure, repeats a multi-hot motion once per label."""
    multi_label = action.ndim == 2
    num_classes = logits.shape[1]
    fid = FrechetDistance(num_features=features.shape[1])
    fid.update(reference, real=True)
    fid.update(features, real=False)
    accuracy = label_accuracy(num_classes, multi_label)
    accuracy.update(logits, action)
    scores = {"fid": float(fid.compute()), "accuracy": float(accuracy.compute())}
    if multi_label:
        ap = MeanAveragePrecision(num_labels=num_classes)
        ap.update(logits, action)
        scores["map"] = float(ap.compute())
    diversity = Diversity(num_pairs=settings.diversity_pairs, seed=seed)
    diversity.update(features)  # one feature per motion, whatever its labels
    # multi-hot: a motion counts in every class it has
    per_class, labels, _ = (
        expand_multi_label(features, action) if multi_label else (features, action, None)
    )
    multimodality = Multimodality(num_classes, settings.multimodality_pairs, seed=seed)
    multimodality.update(per_class, labels)
    scores["diversity"] = float(diversity.compute())
    scores["multimodality"] = float(multimodality.compute())
    scores["multimodality_classes"] = multimodality.classes_scored
    return scores


def set_quality(motions: MotionSet, fps: float | None = None) -> dict[str, float]:
    """The motion quality (:data:`~posegpt.metrics.motion_quality.QUALITY_KEYS`) of a set
    within each motion's length, at the set's frame rate, else ``fps`` (nothing when
    neither is known)."""
    rate = motions.fps if motions.fps is not None else fps
    if rate is None:
        return {}
    valid = torch.arange(motions.joints.shape[1])[None] < motions.length[:, None]
    return motion_quality(motions.joints, valid, rate)


# Novelty: windows of this many frames (1.6 s at 20 fps), every second frame of them, at
# every NOVELTY_STRIDE frames of the training clips (wider when more than
# NOVELTY_MAX_WINDOWS would be kept: about 180 MB); NOVELTY_COPIES random crops of each
# training clip for the features.
NOVELTY_FRAMES = 32
NOVELTY_STEP = 2
NOVELTY_STRIDE = 2
NOVELTY_MAX_WINDOWS = 40_000
NOVELTY_COPIES = 4


@dataclass
class NoveltyReference:
    """The training clips a protocol's motions are compared with: their canonicalised
    windows (M, frames * 72) and the evaluator's features of their crops (K, D)."""

    windows: torch.Tensor
    features: torch.Tensor
    frames: int


def novelty_reference(
    train: MotionDataset,
    fps: float,
    evaluator: MotionEvaluator,
    settings: ProtocolSettings,
    frames: int = NOVELTY_FRAMES,
) -> NoveltyReference:
    """The :class:`NoveltyReference` of a training split: the windows of ``frames`` frames
    of its whole clips, every :data:`NOVELTY_STRIDE` frames (or wider, to keep at most
    :data:`NOVELTY_MAX_WINDOWS`), and the features of :data:`NOVELTY_COPIES` seeded crops
    of each clip, read as the protocol reads a set. Clips go through forward kinematics
    a few at a time, shortest first, so padding stays small."""
    if len(train) == 0:
        raise BadInputError("novelty: the training split has no clips")
    lengths = [c.num_frames for c in train.clips]
    possible = sum(max(0, n - frames + 1) for n in lengths)
    stride = max(NOVELTY_STRIDE, -(-possible // NOVELTY_MAX_WINDOWS))
    order = sorted(range(len(lengths)), key=lengths.__getitem__)
    whole = MotionDataset(train.clips, max(lengths), canonical=train.canonical)
    windows = []
    for part in _chunks(len(order), 64):
        batch = collate_motion([whole[order[i]] for i in range(part.start, part.stop)])
        with torch.no_grad():
            joints = batch.joints().float()
        found = sliding_windows(joints, batch.length, frames, stride)
        if len(found):
            windows.append(canonical_windows(found, frames, NOVELTY_STEP))
    crops = RealClips(train, fps)
    features = [
        evaluate_features(
            evaluator, crops.draw(len(crops), [10_000, c]), settings.batch_size, settings.pad_short
        )[0]
        for c in range(NOVELTY_COPIES)
    ]
    empty = torch.zeros(0, 1, dtype=torch.float32)
    return NoveltyReference(torch.cat(windows) if windows else empty, torch.cat(features), frames)


def set_novelty(
    motions: MotionSet, features: torch.Tensor, reference: NoveltyReference
) -> dict[str, float]:
    """The median distance of a set's motions to their nearest training clip: in the
    evaluator's features (``novelty_features``) and in canonicalised joints over the
    first ``reference.frames`` frames (``novelty_joints_m``, RMS joint distance in metres;
    motions shorter than that are left out of it)."""
    out = {"novelty_features": float(nearest_distances(features, reference.features).median())}
    starts = first_windows(motions.joints, motions.length, reference.frames)
    if len(starts) and len(reference.windows):
        queries = canonical_windows(starts, reference.frames, NOVELTY_STEP)
        out["novelty_joints_m"] = float(nearest_distances(queries, reference.windows).median())
    return out


def from_generator(generator: MotionGenerator, batch_size: int) -> GeneratedSource:
    """Generated sets from a model: the labels and lengths of the real draw, generated in
    chunks of ``batch_size`` (chunk c of repetition r gets seed ``chunk_seed(r, c)``)."""

    def generate(condition: MotionSet, seed: int) -> MotionSet:
        frames = condition.joints.shape[1]
        parts = []
        for c, part in enumerate(_chunks(len(condition), batch_size)):
            length = condition.length[part]
            style = {} if condition.style is None else {"style": condition.style[part]}
            joints = generator(condition.action[part], length, chunk_seed(seed, c), **style)
            if (
                joints.ndim != 4
                or joints.shape[0] != length.shape[0]
                or joints.shape[2:] != (NUM_JOINTS, 3)
            ):
                raise ValueError(
                    f"the generator returned joints of shape {tuple(joints.shape)} for "
                    f"{length.shape[0]} motions; expected ({length.shape[0]}, T, 24, 3)"
                )
            if joints.shape[1] < int(length.max()):
                raise ValueError(
                    f"the generator returned {joints.shape[1]} frames for lengths up to {int(length.max())}"
                )
            joints = joints[:, :frames].float().cpu()
            if joints.shape[1] < frames:  # pad to the real draw's frames with the last pose
                joints = torch.cat(
                    [joints, joints[:, -1:].expand(-1, frames - joints.shape[1], -1, -1)], 1
                )
            parts.append(pad_after_length(joints, length))
        return MotionSet(
            torch.cat(parts), condition.action, condition.length, condition.fps, condition.style
        )

    return generate


def from_motion_set(motions: MotionSet) -> GeneratedSource:
    """Generated sets drawn from a file of motions made by any model (as many as the real
    draw; labels and lengths are the file's own)."""

    def draw(condition: MotionSet, seed: int) -> MotionSet:
        return motions.draw(len(condition), [seed, 2])

    return draw


@dataclass
class ProtocolResult:
    """Per-metric ``{"mean", "ci95"}`` of the generated set (``metrics``), the real row
    (``real``) and of every extra generated row (``extra``, by name: e.g. the same motions
    with foot locking), and every repetition's values. With a style evaluator, ``styles``
    holds per row name (``generated``, ``real``, the extra rows) the FID per style
    (``per_style_fid``: style name -> ``{"mean", "ci95"}``) and the (action, style) cells
    (``cells``: :func:`posegpt.evaluation.styles.cell_table`, counts over all repetitions)."""

    metrics: dict[str, dict[str, float]]
    real: dict[str, dict[str, float]]
    repetitions: list[dict[str, dict[str, float]]] = field(default_factory=list)
    num_samples: int = 0
    extra: dict[str, dict[str, dict[str, float]]] = field(default_factory=dict)
    styles: dict[str, dict[str, Any]] = field(default_factory=dict)


SUMMARIZED = (
    "fid",
    "accuracy",
    "map",
    "diversity",
    "multimodality",
    "style_accuracy",
    "style_fid",
    *QUALITY_KEYS,
    *NOVELTY_KEYS,
)


def _summaries(rows: list[dict[str, float]]) -> dict[str, dict[str, float]]:
    """Each figure over the repetitions that have it (novelty: the first alone)."""
    return {
        key: summarize([r[key] for r in rows if key in r])
        for key in SUMMARIZED
        if any(key in r for r in rows)
    }


def run_generation_protocol(
    evaluator: MotionEvaluator,
    real: MotionPool,
    settings: ProtocolSettings,
    generated: GeneratedSource | None = None,
    novelty: NoveltyReference | None = None,
    extra: Mapping[str, GeneratedSource] | None = None,
    style_evaluator: MotionEvaluator | None = None,
) -> ProtocolResult:
    """The protocol (see the module docstring); ``generated=None`` computes the real row
    only; ``novelty``: the training clips to measure both rows' novelty against (on the
    first repetition's sets); ``extra``: more generated rows, by name, scored as the
    generated one (a clean-up beside the model's own figures); ``style_evaluator``: a style
    classifier that scores every row's style against the styles of the real draw
    (:mod:`posegpt.evaluation.styles`; real clips with styles needed). The evaluator's
    random start states are drawn from torch's global generator, seeded with r at each
    repetition (the style evaluator's from a generator of its own, so the action figures
    are the same with it or without)."""
    extra = dict(extra or {})
    rows = []
    styles = _StyleTally(evaluator, style_evaluator) if style_evaluator is not None else None
    for r in range(settings.repetitions):
        condition = real.draw(settings.num_samples, [r, 0])
        second = real.draw(settings.num_samples, [r, 1])
        gen = generated(condition, r) if generated is not None else None
        if r == 0 and gen is not None and gen.joints.shape[1] != condition.joints.shape[1]:
            log.warning(
                "generated motions have %d frames, the real ones %d: the evaluator reads "
                "each set at %s",
                gen.joints.shape[1],
                condition.joints.shape[1],
                "its own last frame" if settings.pad_short else "each motion's length",
            )
        torch.manual_seed(r)
        reference, _ = evaluate_features(
            evaluator, condition, settings.batch_size, settings.pad_short
        )
        row = {}
        sets = [("real", second), ("generated", gen)]
        sets += [(name, source(condition, r)) for name, source in extra.items()]
        scored = []
        for name, motions in sets:
            if motions is None:
                continue
            features, logits = evaluate_features(
                evaluator, motions, settings.batch_size, settings.pad_short
            )
            row[name] = score_set(features, logits, motions.action, reference, settings, r)
            row[name] |= set_quality(motions, condition.fps)
            if novelty is not None and r == 0 and name in ("real", "generated"):  # once
                row[name] |= set_novelty(motions, features, novelty)
            scored.append((name, motions, logits))
        if styles is not None:
            styles.add(row, condition, scored, settings, r)
        rows.append(row)
        shown = row.get("generated", row["real"])
        log.info(
            "repetition %d/%d: %s",
            r + 1,
            settings.repetitions,
            ", ".join(f"{k} {shown[k]:.4f}" for k in SUMMARIZED if k in shown),
        )
    return ProtocolResult(
        metrics=_summaries([row["generated"] for row in rows]) if generated is not None else {},
        real=_summaries([row["real"] for row in rows]),
        repetitions=rows,
        num_samples=settings.num_samples,
        extra={name: _summaries([row[name] for row in rows]) for name in extra},
        styles=styles.result() if styles is not None else {},
    )


class _StyleTally:
    """The style figures of every repetition's rows, gathered for the result."""

    def __init__(self, evaluator: MotionEvaluator, style_evaluator: MotionEvaluator) -> None:
        self.evaluator, self.style_evaluator = evaluator, style_evaluator
        self.per_style: dict[str, dict[int, list[float]]] = {}
        self.cells: dict[str, np.ndarray] = {}

    def add(
        self,
        row: dict[str, dict[str, float]],
        condition: MotionSet,
        scored: list[tuple[str, MotionSet, torch.Tensor]],
        settings: ProtocolSettings,
        repetition: int,
    ) -> None:
        """Score the style of each set of one repetition (``scored``: name, motions and
        the action evaluator's logits) against the first real draw's."""
        if condition.style is None:
            raise ConfigError(
                "a style evaluator (style_evaluator.ckpt) needs real clips with styles: "
                "data.style_from (e.g. data.style_from=style on Bandai-Namco)"
            )
        device = self.style_evaluator.rotation.device
        with torch.random.fork_rng(devices=[device] if device.type == "cuda" else []):
            torch.manual_seed(10_000 + repetition)
            reference, _ = evaluate_features(
                self.style_evaluator, condition, settings.batch_size, settings.pad_short
            )
            num_styles = self.style_evaluator.num_classes
            for name, motions, action_logits in scored:
                if motions.style is None or not bool((motions.style >= 0).any()):
                    if repetition == 0:
                        log.warning("%s: no motion has a style to score; no style figures", name)
                    continue
                if int(motions.style.max()) >= num_styles:
                    raise BadInputError(
                        f"{name}: style ids up to {int(motions.style.max())}, outside the style "
                        f"evaluator's 0..{num_styles - 1}"
                    )
                features, logits = evaluate_features(
                    self.style_evaluator, motions, settings.batch_size, settings.pad_short
                )
                scores, per_style, cells = style_scores(
                    features,
                    logits,
                    motions.style,
                    reference,
                    condition.style,
                    motions.action,
                    action_logits,
                    self.evaluator.num_classes,
                )
                row[name] |= scores
                for s, value in per_style.items():
                    self.per_style.setdefault(name, {}).setdefault(s, []).append(value)
                self.cells[name] = self.cells.get(name, 0) + cells

    def result(self) -> dict[str, dict[str, Any]]:
        """Per row name: the FID per style (mean and interval over the repetitions) and
        the (action, style) cells."""
        actions = _names(self.evaluator)
        style_names = _names(self.style_evaluator)
        return {
            name: {
                "per_style_fid": {
                    style_names[s]: summarize(values)
                    for s, values in sorted(self.per_style.get(name, {}).items())
                },
                "cells": cell_table(cells, actions, style_names),
            }
            for name, cells in self.cells.items()
        }


def _names(evaluator: MotionEvaluator) -> list[str]:
    """An evaluator's class names (their ids where it has none)."""
    return list(evaluator.class_names or [str(i) for i in range(evaluator.num_classes)])


@dataclass
class ForecastResult:
    """``{"ade", "fde", "apd"}`` as ``{"mean", "ci95"}``, every repetition's values, the
    inputs scored and those skipped (no frame after the observed ones)."""

    metrics: dict[str, dict[str, float]]
    repetitions: list[dict[str, float]]
    num_inputs: int
    skipped: int


def run_forecast_protocol(
    forecaster: Forecaster,
    dataset: MotionDataset,
    observed_frames: int,
    samples_per_input: int,
    repetitions: int,
    batch_size: int,
    distance: str = "joint",
) -> ForecastResult:
    """Best-of-N ADE / FDE and APD over the clips of ``dataset`` (centre crops), with
    seeds 0..repetitions-1 (batch b of repetition r gets ``chunk_seed(r, b)``)."""
    if observed_frames < 1:
        raise ConfigError(f"eval.observed_frames must be at least 1, got {observed_frames}")
    if samples_per_input < 1 or repetitions < 1 or batch_size < 1:
        raise ConfigError(
            "eval.samples_per_input, eval.repetitions and eval.batch_size must be at least 1"
        )
    lengths = [min(clip.num_frames, dataset.seq_len) for clip in dataset.clips]
    usable = [i for i, n in enumerate(lengths) if n > observed_frames]
    skipped = len(lengths) - len(usable)
    if skipped:
        log.warning(
            "forecasting: %d of %d clips have no frame after the %d observed ones; skipped",
            skipped,
            len(lengths),
            observed_frames,
        )
    if not usable:
        raise BadInputError(
            f"forecasting: no clip is longer than eval.observed_frames={observed_frames}"
        )
    rows = []
    for r in range(repetitions):
        metric = ForecastMetrics(distance=distance)
        for b, part in enumerate(_chunks(len(usable), batch_size)):
            batch = collate_motion([dataset[i] for i in usable[part]])
            if batch.rot6d is None:
                raise ConfigError("forecasting needs data with SMPL rotations, not joints only")
            observed = MotionBatch(
                rot6d=batch.rot6d[:, :observed_frames],
                trans=batch.trans[:, :observed_frames],
                mask=batch.mask[:, :observed_frames],
                action=batch.action,
                length=torch.full_like(batch.length, observed_frames),
                index=batch.index,
                fps=batch.fps,
                style=batch.style,
            )
            pred = forecaster(observed, batch.length, samples_per_input, chunk_seed(r, b))
            expected = (batch.batch_size, samples_per_input)
            if pred.ndim != 5 or pred.shape[:2] != expected or pred.shape[2] < batch.num_frames:
                raise ValueError(
                    f"the forecaster returned joints of shape {tuple(pred.shape)}; expected "
                    f"({expected[0]}, {expected[1]}, T >= {batch.num_frames}, 24, 3)"
                )
            with torch.no_grad():
                target = batch.joints()
            future = batch.mask & (torch.arange(batch.num_frames) >= observed_frames)[None]
            metric.update(pred[:, :, : batch.num_frames].float().cpu(), target, future)
        rows.append({k: float(v) for k, v in metric.compute().items()})
        log.info(
            "repetition %d/%d: %s",
            r + 1,
            repetitions,
            ", ".join(f"{k} {v:.4f}" for k, v in rows[-1].items()),
        )
    metrics = {key: summarize([row[key] for row in rows]) for key in ("ade", "fde", "apd")}
    return ForecastResult(metrics, rows, num_inputs=len(usable), skipped=skipped)


def check_labels(
    evaluator: MotionEvaluator, num_classes: int, multi_label: bool, what: str
) -> None:
    """Refuse data (named ``what``) whose label set the evaluator cannot score."""
    if num_classes != evaluator.num_classes:
        raise ConfigError(
            f"{what} has {num_classes} classes, the evaluator ({evaluator.description}) "
            f"{evaluator.num_classes}"
        )
    if evaluator.class_names is not None and multi_label != evaluator.multi_label:
        raise ConfigError(f"{what} and the evaluator disagree on multi-label classes")


def real_motions(
    evaluator: MotionEvaluator,
    datamodule: MotionDataModule | None,
    split: str,
    reference: str | None = None,
    frame: str = "posegpt",
) -> tuple[MotionPool, str]:
    """The protocol's real motions and their description: a ``reference`` motion file (in
    ``frame``), or the clips of ``split`` of ``datamodule`` (prepared: see
    :func:`posegpt.data.datamodule.prepared_datamodule`)."""
    if reference:
        pool = read_motion_set(reference, "reference", frame, evaluator.num_classes)
        return pool, f"reference={reference}"
    if datamodule is None:
        raise ValueError("real_motions: give a datamodule or a reference motion file")
    name = type(datamodule).__name__
    check_labels(evaluator, datamodule.num_classes, datamodule.multi_label, f"data ({name})")
    if evaluator.class_names is not None and list(evaluator.class_names) != datamodule.class_names:
        log.warning(
            "the evaluator's classes (%s) differ from the data's (%s)",
            ", ".join(evaluator.class_names),
            ", ".join(datamodule.class_names),
        )
    pool = RealClips(datamodule.dataset(split), datamodule.fps)
    return pool, f"{name} {split} split ({len(pool)} clips)"
