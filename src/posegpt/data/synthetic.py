"""The synthetic dataset: procedurally generated SMPL motions of 12 action classes.

Deterministic from ``gen_seed``; built in seconds on first use and cached as a compact npz
under ``cache_dir`` (named by a fingerprint of the settings, so changing them rebuilds).
It goes through the same :class:`MotionDataModule` path as the real datasets.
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
from posegpt.data.synthetic_motions import ACTIONS, make_motion
from posegpt.errors import ConfigError

log = logging.getLogger(__name__)

GENERATOR_VERSION = 1


def _generator_digest() -> str:
    """Hash of the motion programs' source, so editing them invalidates cached clips."""
    from posegpt.data import synthetic_motions

    return hashlib.sha256(Path(synthetic_motions.__file__).read_bytes()).hexdigest()[:16]


def generate_clips(
    num_clips: int,
    seed: int,
    fps: float,
    min_frames: int,
    max_frames: int,
    split_fractions: Sequence[float],
) -> tuple[list[Clip], list[str]]:
    """Clips balanced over the actions, with a per-class stratified split assignment."""
    if num_clips < len(ACTIONS):
        raise ConfigError(f"data.num_clips must be at least {len(ACTIONS)}, got {num_clips}")
    check_split_fractions(split_fractions)
    if not 1 <= min_frames <= max_frames:
        raise ConfigError(
            f"data.clip_frames must satisfy 1 <= min <= max, got [{min_frames}, {max_frames}]"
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
            poses, trans = make_motion(action, frames, fps, rng)
            clips.append(Clip(f"{action}_{i:04d}", poses, trans, label, fps))
            rank = order[i]
            splits.append(
                "train" if rank < n_train else "val" if rank < n_train + n_val else "test"
            )
    return clips, splits


class SyntheticDataModule(MotionDataModule):
    """``data=synthetic``: the embedded default dataset (no download, no licence)."""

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
        self.cache_path = Path(cache_dir) / f"synthetic-{fingerprint(self.settings)}.npz"

    def prepare_data(self) -> None:
        """Generate and cache the clips once (Lightning calls this on rank 0 only)."""
        if self.cache_path.exists():
            return
        start = time.perf_counter()
        s = self.settings
        clips, splits = generate_clips(
            s["num_clips"], s["seed"], s["fps"], *s["clip_frames"], s["split_fractions"]
        )
        save_clips(
            self.cache_path, clips, splits, {"dataset": "synthetic", **s, "actions": list(ACTIONS)}
        )
        log.info(
            "synthetic: generated %d clips in %.1f s -> %s",
            len(clips),
            time.perf_counter() - start,
            self.cache_path,
        )

    def load_split(self, split: str) -> list[Clip]:
        self.prepare_data()
        return load_clips(self.cache_path, split)
