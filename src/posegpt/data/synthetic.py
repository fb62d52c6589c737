"""The synthetic dataset: procedurally generated SMPL motions of 12 action classes.

Deterministic from ``gen_seed``; built in seconds on first use and cached as a compact npz
under ``cache_dir`` (named by a fingerprint of the settings, so changing them rebuilds).
It goes through the same :class:`MotionDataModule` path as the real datasets. With
``data.transitions`` each clip is two or three actions in a row, blended over
``data.transition_frames`` frames, with a label per frame
(:mod:`posegpt.data.synthetic_transitions`).
"""

from __future__ import annotations

import hashlib
import logging
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from posegpt.data.clips import (
    Clip,
    check_split_fractions,
    fingerprint,
    load_clips,
    save_clips,
    split_counts,
)
from posegpt.data.datamodule import MotionDataModule
from posegpt.data.segments import Segment, segments_to_frames
from posegpt.data.synthetic_motions import ACTIONS, draw_style, make_motion, tempo_of
from posegpt.data.synthetic_transitions import make_sequence
from posegpt.errors import ConfigError

log = logging.getLogger(__name__)

GENERATOR_VERSION = 1


def _generator_digest(module: str = "synthetic_motions") -> str:
    """Hash of a generator module's source (by default the motion programs'), so editing
    it invalidates cached clips."""
    path = Path(__file__).with_name(f"{module}.py")
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def _transition_clip(
    label: int, frames: int, fps: float, blend: int, rng: np.random.Generator, index: int
) -> Clip:
    """A clip of 2 or 3 actions, the first ``label``, each next one another than the one
    before, of random durations (each at least twice ``blend`` frames); its clip label
    is the first action's, its frame labels the action in force."""
    count = int(rng.integers(2, 4))
    count = min(count, frames // (2 * blend))
    labels = [label]
    for _ in range(count - 1):
        others = [c for c in range(len(ACTIONS)) if c != labels[-1]]
        labels.append(int(rng.choice(others)))
    spare = frames - count * 2 * blend
    cuts = np.sort(rng.integers(0, spare + 1, size=count - 1))
    durations = 2 * blend + np.diff(np.concatenate([[0], cuts, [spare]]))
    names = [ACTIONS[c] for c in labels]
    poses, trans = make_sequence(names, durations.tolist(), fps, blend, rng)
    bounds = np.concatenate([[0], np.cumsum(durations)])
    segments = [
        Segment(int(a), int(b), c) for a, b, c in zip(bounds[:-1], bounds[1:], labels, strict=True)
    ]
    return Clip(
        f"{'+'.join(names)}_{index:04d}",
        poses,
        trans,
        label,
        fps,
        frame_labels=segments_to_frames(segments, frames),
    )


def generate_clips(
    num_clips: int,
    seed: int,
    fps: float,
    min_frames: int,
    max_frames: int,
    split_fractions: Sequence[float],
    transition_frames: int | None = None,
) -> tuple[list[Clip], list[str]]:
    """Clips balanced over the actions, with a per-class stratified split assignment.

    With ``transition_frames``, each clip is 2 or 3 actions blended over that many frames
    (see :func:`_transition_clip`), balanced and split by its first action."""
    if num_clips < len(ACTIONS):
        raise ConfigError(f"data.num_clips must be at least {len(ACTIONS)}, got {num_clips}")
    check_split_fractions(split_fractions)
    if not 1 <= min_frames <= max_frames:
        raise ConfigError(
            f"data.clip_frames must satisfy 1 <= min <= max, got [{min_frames}, {max_frames}]"
        )
    if transition_frames is not None and not 1 <= 4 * transition_frames <= min_frames:
        raise ConfigError(
            f"data.transition_frames={transition_frames} must be at least 1 and at most a "
            f"quarter of the shortest clip (data.clip_frames min {min_frames}): each of the "
            "2 or 3 actions of a clip lasts at least twice the blend"
        )
    root = np.random.SeedSequence(seed)
    clips, splits = [], []
    per_class = [
        num_clips // len(ACTIONS) + (c < num_clips % len(ACTIONS)) for c in range(len(ACTIONS))
    ]
    for label, (action, count, class_seq) in enumerate(
        zip(ACTIONS, per_class, root.spawn(len(ACTIONS)), strict=True)
    ):
        class_rng = np.random.default_rng(class_seq)
        order = class_rng.permutation(count)
        n_train, n_val, _ = split_counts(count, split_fractions)
        clip_seqs = class_seq.spawn(count)
        for i in range(count):
            rng = np.random.default_rng(clip_seqs[i])
            frames = int(rng.integers(min_frames, max_frames + 1))
            if transition_frames is None:
                style = draw_style(rng)
                poses, trans = make_motion(action, frames, fps, rng, style)
                tags = {"tempo": tempo_of(style)}
                clips.append(Clip(f"{action}_{i:04d}", poses, trans, label, fps, tags=tags))
            else:
                clips.append(_transition_clip(label, frames, fps, transition_frames, rng, i))
            rank = order[i]
            splits.append(
                "train" if rank < n_train else "val" if rank < n_train + n_val else "test"
            )
    return clips, splits


class SyntheticDataModule(MotionDataModule):
    """``data=synthetic``: the embedded default dataset (no download, no licence).

    ``transitions``: clips of 2 or 3 actions blended over ``transition_frames`` frames,
    with per-frame labels (the clip label is the first action's); false (the default)
    gives one action per clip, exactly as without these options. Single-action clips
    carry the tag ``tempo`` (slow or fast, :data:`~posegpt.data.synthetic_motions.TEMPOS`):
    ``data.style_from=tempo`` makes it their style.
    """

    def __init__(
        self,
        *,
        cache_dir: str,
        num_clips: int = 1200,
        gen_seed: int = 0,
        gen_fps: float = 20.0,
        clip_frames: Sequence[int] = (40, 120),
        split_fractions: Sequence[float] = (0.8, 0.1, 0.1),
        num_classes: int = len(ACTIONS),
        class_names: Sequence[str] = ACTIONS,
        transitions: bool = False,
        transition_frames: int = 6,
        **kwargs,
    ) -> None:
        if list(class_names) != list(ACTIONS) or num_classes != len(ACTIONS):
            raise ConfigError(
                f"data=synthetic has the {len(ACTIONS)} classes {', '.join(ACTIONS)}; "
                "data.num_classes and data.class_names must match them"
            )
        super().__init__(num_classes=num_classes, class_names=class_names, **kwargs)
        self.settings = {
            "version": GENERATOR_VERSION,
            "programs": _generator_digest(),
            "num_clips": int(num_clips),
            "seed": int(gen_seed),
            "fps": float(gen_fps),
            "clip_frames": [int(f) for f in clip_frames],
            "split_fractions": [float(f) for f in split_fractions],
        }
        if not isinstance(transitions, bool):
            raise ConfigError(f"data.transitions must be true or false, got {transitions!r}")
        if transitions:  # only then, so single-action caches keep their names
            self.settings["transitions"] = {
                "frames": int(transition_frames),
                "code": _generator_digest("synthetic_transitions"),
                "join": _generator_digest("transitions"),
            }
        self.cache_path = Path(cache_dir) / f"synthetic-{fingerprint(self.settings)}.npz"

    def prepare_data(self) -> None:
        """Generate and cache the clips once (Lightning calls this on rank 0 only)."""
        if self.cache_path.exists():
            return
        start = time.perf_counter()
        s = self.settings
        clips, splits = generate_clips(
            s["num_clips"],
            s["seed"],
            s["fps"],
            *s["clip_frames"],
            s["split_fractions"],
            transition_frames=s["transitions"]["frames"] if "transitions" in s else None,
        )
        save_clips(
            self.cache_path, clips, splits, {"dataset": "synthetic", **s, "actions": list(ACTIONS)}
        )
        log.info(
            "synthetic: generated %d clips (%d with per-frame labels) in %.1f s -> %s",
            len(clips),
            sum(c.frame_labels is not None for c in clips),
            time.perf_counter() - start,
            self.cache_path,
        )

    def load_split(self, split: str) -> list[Clip]:
        self.prepare_data()
        return load_clips(self.cache_path, split)
