"""Clips, the unit every dataset produces, their validation and their compact on-disk cache.

A :class:`Clip` is one motion in the common representation: SMPL axis-angle poses
(T, 72), root translation (T, 3) in metres (y-up), a label (an int, or a multi-hot vector
for multi-label datasets) and its frame rate. Every dataset, synthetic or real, ends as a
list of clips; the datamodule does the rest, so all datasets share one path.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import zipfile
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from posegpt.errors import BadInputError, ConfigError

NUM_POSE_PARAMS = 72


@dataclass
class Clip:
    """One motion: poses (T, 72) axis-angle, trans (T, 3), label, fps, and a name."""

    name: str
    poses: np.ndarray
    trans: np.ndarray
    label: int | np.ndarray
    fps: float

    @property
    def num_frames(self) -> int:
        return int(self.poses.shape[0])


@dataclass
class SkipReport:
    """Clips refused during loading, counted by reason, with a few example names."""

    counts: Counter = field(default_factory=Counter)
    examples: dict[str, list[str]] = field(default_factory=dict)

    def add(self, reason: str, name: str) -> None:
        """Count one skipped clip."""
        self.counts[reason] += 1
        self.examples.setdefault(reason, [])
        if len(self.examples[reason]) < 3:
            self.examples[reason].append(name)

    def merge(self, other: SkipReport) -> None:
        """Add another report's counts and examples to this one."""
        self.counts.update(other.counts)
        for reason, names in other.examples.items():
            kept = self.examples.setdefault(reason, [])
            kept.extend(names[: max(0, 3 - len(kept))])

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def summary(self) -> str:
        """One line: how many clips were skipped, by reason, with example names."""
        if not self.counts:
            return "no clips skipped"
        parts = [
            f"{n} {reason} (e.g. {', '.join(self.examples[reason])})"
            for reason, n in self.counts.most_common()
        ]
        return f"skipped {self.total} clips: " + "; ".join(parts)


def check_clip(clip: Clip, num_classes: int, min_frames: int, multi_label: bool) -> str | None:
    """Why ``clip`` is unusable, or None when it is fine."""
    poses, trans = clip.poses, clip.trans
    if poses.ndim != 2 or poses.shape[1] != NUM_POSE_PARAMS:
        return f"poses shape {poses.shape}, expected (T, {NUM_POSE_PARAMS})"
    if trans.shape != (poses.shape[0], 3):
        return f"trans shape {trans.shape}, expected ({poses.shape[0]}, 3)"
    if poses.shape[0] == 0:
        return "zero-length clip"
    if poses.shape[0] < min_frames:
        return f"too short ({poses.shape[0]} < {min_frames} frames)"
    if not (np.isfinite(poses).all() and np.isfinite(trans).all()):
        return "NaN or inf values"
    if not np.isfinite(clip.fps) or clip.fps <= 0:
        return f"invalid fps {clip.fps}"
    if multi_label:
        label = np.asarray(clip.label)
        if label.shape != (num_classes,) or not np.isin(label, (0, 1)).all() or not label.any():
            return f"multi-hot label of shape {label.shape} (expected ({num_classes},) of 0/1 with a class set)"
    elif not (isinstance(clip.label, int | np.integer) and 0 <= clip.label < num_classes):
        return f"unknown label {clip.label!r} (expected 0..{num_classes - 1})"
    return None


_REASONS = {
    "poses shape": "wrong shape",
    "trans shape": "wrong shape",
    "zero-length": "zero-length",
    "too short": "too short",
    "NaN": "NaN/inf",
    "invalid fps": "invalid fps",
    "multi-hot": "unknown label",
    "unknown label": "unknown label",
}


def _reason_key(problem: str) -> str:
    return next((key for prefix, key in _REASONS.items() if problem.startswith(prefix)), problem)


def validate_clips(
    clips: Iterable[Clip],
    *,
    num_classes: int,
    min_frames: int,
    multi_label: bool,
    on_bad: str,
    source: str,
) -> tuple[list[Clip], SkipReport]:
    """Keep the usable clips; raise (on_bad='error') or count (on_bad='skip') the others."""
    if on_bad not in ("error", "skip"):
        raise ConfigError(f"data.on_bad must be 'error' or 'skip', got {on_bad!r}")
    kept, report = [], SkipReport()
    for clip in clips:
        problem = check_clip(clip, num_classes, min_frames, multi_label)
        if problem is None:
            kept.append(clip)
        elif on_bad == "error":
            raise BadInputError(
                f"{source}: clip {clip.name!r}: {problem} (set data.on_bad=skip to skip and count such clips)"
            )
        else:
            report.add(_reason_key(problem), clip.name)
    return kept, report


def fingerprint(settings: dict) -> str:
    """A short stable hash of JSON-able settings, used to name and invalidate caches."""
    blob = json.dumps(settings, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def save_clips(path: str | Path, clips: list[Clip], splits: list[str], meta: dict) -> Path:
    """Write clips to one compressed npz, atomically (an interrupted write leaves nothing)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    offsets = np.cumsum([0] + [c.num_frames for c in clips])
    labels = np.stack([np.asarray(c.label) for c in clips])
    arrays = {
        "poses": np.concatenate([c.poses for c in clips]).astype(np.float32),
        "trans": np.concatenate([c.trans for c in clips]).astype(np.float32),
        "offsets": offsets.astype(np.int64),
        "labels": labels,
        "fps": np.array([c.fps for c in clips], dtype=np.float64),
        "names": np.array([c.name for c in clips]),
        "splits": np.array(splits),
        "meta": np.array(json.dumps(meta)),
    }
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    os.close(fd)
    try:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def load_clips(path: str | Path, split: str | None = None) -> list[Clip]:
    """Read clips written by :func:`save_clips` (optionally one split), with no pickle."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {key: data[key] for key in data.files}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as err:
        raise BadInputError(f"{path}: unreadable clip cache ({err}); delete it to rebuild") from err
    missing = {"poses", "trans", "offsets", "labels", "fps", "names", "splits"} - arrays.keys()
    if missing:
        raise BadInputError(f"{path}: clip cache lacks {sorted(missing)}; delete it to rebuild")
    offsets, splits = arrays["offsets"], arrays["splits"]
    clips = []
    for i in range(len(offsets) - 1):
        if split is not None and splits[i] != split:
            continue
        lo, hi = offsets[i], offsets[i + 1]
        label = arrays["labels"][i]
        clips.append(
            Clip(
                name=str(arrays["names"][i]),
                poses=arrays["poses"][lo:hi],
                trans=arrays["trans"][lo:hi],
                label=int(label) if label.ndim == 0 else label,
                fps=float(arrays["fps"][i]),
            )
        )
    return clips
