"""Clips, the unit every dataset produces, their validation and their compact on-disk cache.

A :class:`Clip` is one motion in the common representation: SMPL axis-angle poses
(T, 72), root translation (T, 3) in metres (y-up), a label (an int, or a multi-hot vector
for multi-label datasets) and its frame rate. Every dataset, synthetic or real, ends as a
list of clips; the datamodule does the rest, so all datasets share one path. A dataset
published as joint positions only (the Action2Motion HumanAct12 files) gives clips with
``joints`` (T, 24, 3) and no poses: they serve the stages that need joints only.
A clip may carry ``tags``, metadata that is not its label (a mocap clip's style, say):
the cache keeps them and preparation counts clips per tag. A clip of several actions in a
row carries ``frame_labels``, the label of every frame ((T,) class ids, or (T, C)
multi-hot); None means its one label holds for every frame.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import zipfile
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from posegpt.body.kinematics import forward_kinematics_matrix
from posegpt.body.rotations import axis_angle_to_matrix
from posegpt.body.skeleton import NUM_JOINTS
from posegpt.errors import BadInputError, ConfigError

NUM_POSE_PARAMS = 72


@dataclass
class Clip:
    """One motion: poses (T, 72) axis-angle, trans (T, 3), label, fps, and a name; or,
    for joints-only data, ``poses = trans = None`` and ``joints`` (T, 24, 3). ``tags``:
    metadata beside the label, names to values (both strings)."""

    name: str
    poses: np.ndarray | None
    trans: np.ndarray | None
    label: int | np.ndarray
    fps: float
    joints: np.ndarray | None = None
    tags: dict[str, str] = field(default_factory=dict)
    frame_labels: np.ndarray | None = None

    @property
    def joints_only(self) -> bool:
        return self.poses is None

    @property
    def num_frames(self) -> int:
        return int((self.joints if self.joints_only else self.poses).shape[0])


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
    if clip.joints_only:
        if clip.joints is None:
            return (
                f"no motion: neither poses (T, {NUM_POSE_PARAMS}) nor joints (T, {NUM_JOINTS}, 3)"
            )
        arrays = [clip.joints]
        if clip.joints.shape[1:] != (NUM_JOINTS, 3):
            return f"joints shape {clip.joints.shape}, expected (T, {NUM_JOINTS}, 3)"
    else:
        arrays = [clip.poses, clip.trans]
        if clip.poses.ndim != 2 or clip.poses.shape[1] != NUM_POSE_PARAMS:
            return f"poses shape {clip.poses.shape}, expected (T, {NUM_POSE_PARAMS})"
        if clip.trans.shape != (clip.poses.shape[0], 3):
            return f"trans shape {clip.trans.shape}, expected ({clip.poses.shape[0]}, 3)"
    if clip.num_frames == 0:
        return "zero-length clip"
    if clip.num_frames < min_frames:
        return f"too short ({clip.num_frames} < {min_frames} frames)"
    if not all(np.isfinite(a).all() for a in arrays):
        return "NaN or inf values"
    if not np.isfinite(clip.fps) or clip.fps <= 0:
        return f"invalid fps {clip.fps}"
    if multi_label:
        label = np.asarray(clip.label)
        if label.shape != (num_classes,) or not np.isin(label, (0, 1)).all() or not label.any():
            return f"multi-hot label of shape {label.shape} (expected ({num_classes},) of 0/1 with a class set)"
    elif not (isinstance(clip.label, int | np.integer) and 0 <= clip.label < num_classes):
        return f"unknown label {clip.label!r} (expected 0..{num_classes - 1})"
    if clip.frame_labels is not None:
        return _check_frame_labels(
            np.asarray(clip.frame_labels), clip.num_frames, num_classes, multi_label
        )
    return None


def _check_frame_labels(
    labels: np.ndarray, num_frames: int, num_classes: int, multi_label: bool
) -> str | None:
    """Why per-frame labels are unusable for a clip of ``num_frames``, or None."""
    shape = (num_frames, num_classes) if multi_label else (num_frames,)
    if labels.shape != shape:
        kind = "multi-hot" if multi_label else "class ids"
        return f"frame labels shape {labels.shape} for {num_frames} frames, expected {shape} {kind}"
    if labels.dtype.kind == "f" and not np.isfinite(labels).all():
        return "frame labels NaN or inf"
    if multi_label:
        if not np.isin(labels, (0, 1)).all() or not labels.any(-1).all():
            return "frame labels multi-hot not 0/1 with a class set on every frame"
    elif labels.dtype.kind not in "iu" or labels.min() < 0 or labels.max() >= num_classes:
        return f"frame labels unknown: {np.unique(labels)[:5]} (expected ints 0..{num_classes - 1})"
    return None


_REASONS = {
    "poses shape": "wrong shape",
    "trans shape": "wrong shape",
    "joints shape": "wrong shape",
    "no motion": "wrong shape",
    "zero-length": "zero-length",
    "too short": "too short",
    "NaN": "NaN/inf",
    "invalid fps": "invalid fps",
    "multi-hot": "unknown label",
    "unknown label": "unknown label",
    "frame labels shape": "wrong shape",
    "frame labels NaN": "NaN/inf",
    "frame labels": "unknown label",
}


def _reason_key(problem: str) -> str:
    return next((key for prefix, key in _REASONS.items() if problem.startswith(prefix)), problem)


def floored(clip: Clip) -> Clip:
    """The clip lifted or lowered so that its lowest joint over all frames is on the floor,
    y = 0 (the field's convention, HumanML3D's among them): the motion-quality measures read
    heights above that floor. Mocap and AMASS clips stand wherever the capture's origin
    was; retargeted and synthetic ones are floored already (then nothing moves)."""
    if clip.joints_only:
        joints = np.asarray(clip.joints)
        return replace(
            clip, joints=joints - np.array([0.0, joints[..., 1].min(), 0.0], dtype=joints.dtype)
        )
    rot = axis_angle_to_matrix(
        torch.from_numpy(np.asarray(clip.poses, dtype=np.float32)).view(-1, NUM_JOINTS, 3)
    )
    lowest = float(
        forward_kinematics_matrix(rot, torch.from_numpy(np.asarray(clip.trans, dtype=np.float32)))[
            ..., 1
        ].min()
    )
    trans = np.asarray(clip.trans).copy()
    trans[:, 1] -= lowest
    return replace(clip, trans=trans)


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
    """Write clips to one npz, atomically (an interrupted write leaves nothing).

    All clips hold poses and trans, or all hold joints only (then the npz has ``joints``).
    Tags, when any clip has some, go in ``tags``: one JSON object string per clip.
    Per-frame labels, when any clip has some, go in ``frame_labels`` (one row per frame,
    the clip label for clips without them) and ``frame_labeled`` (one bool per clip).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    offsets = np.cumsum([0] + [c.num_frames for c in clips])
    labels = np.stack([np.asarray(c.label) for c in clips])
    kinds = {c.joints_only for c in clips}
    if len(kinds) > 1:
        raise ValueError("save_clips: clips mix poses and joints-only motions")
    if kinds == {True}:
        motion = {"joints": np.concatenate([c.joints for c in clips]).astype(np.float32)}
    else:
        motion = {
            "poses": np.concatenate([c.poses for c in clips]).astype(np.float32),
            "trans": np.concatenate([c.trans for c in clips]).astype(np.float32),
        }
    arrays = {
        **motion,
        "offsets": offsets.astype(np.int64),
        "labels": labels,
        "fps": np.array([c.fps for c in clips], dtype=np.float64),
        "names": np.array([c.name for c in clips]),
        "splits": np.array(splits),
        "meta": np.array(json.dumps(meta)),
    }
    if any(c.frame_labels is not None for c in clips):
        arrays["frame_labels"] = np.concatenate([_frame_rows(c) for c in clips]).astype(
            labels.dtype
        )
        arrays["frame_labeled"] = np.array([c.frame_labels is not None for c in clips])
    if any(c.tags for c in clips):
        arrays["tags"] = np.array([json.dumps(c.tags, sort_keys=True) for c in clips])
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


def _frame_rows(clip: Clip) -> np.ndarray:
    """The per-frame labels of a clip, its one label repeated when it has none."""
    if clip.frame_labels is not None:
        return np.asarray(clip.frame_labels)
    label = np.asarray(clip.label)
    return np.broadcast_to(label, (clip.num_frames, *label.shape))


def load_clips(path: str | Path, split: str | None = None) -> list[Clip]:
    """Read clips written by :func:`save_clips` (optionally one split), with no pickle.

    With ``split``, only that split's frames are kept (copied out of the file's arrays),
    so loading the splits of a large cache one by one holds each frame once.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            motion = ("joints",) if "joints" in data.files else ("poses", "trans")
            missing = {*motion, "offsets", "labels", "fps", "names", "splits"} - set(data.files)
            if missing:
                raise BadInputError(
                    f"{path}: clip cache lacks {sorted(missing)}; delete it to rebuild"
                )
            index = {key: data[key] for key in ("offsets", "labels", "fps", "names", "splits")}
            offsets = index["offsets"]
            chosen = (
                np.ones(len(offsets) - 1, dtype=bool) if split is None else index["splits"] == split
            )
            lengths = np.diff(offsets)
            frames = np.repeat(chosen, lengths) if split is not None else slice(None)
            arrays = {key: data[key][frames] for key in motion}
            tags = _tags(data["tags"][chosen]) if "tags" in data.files else None
            frame_labels = frame_labeled = None
            if "frame_labels" in data.files:  # caches written before them have none
                frame_labels = data["frame_labels"][frames]
                frame_labeled = data["frame_labeled"][chosen]
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as err:
        raise BadInputError(f"{path}: unreadable clip cache ({err}); delete it to rebuild") from err
    starts = np.concatenate([[0], np.cumsum(lengths[chosen])])
    clips = []
    for k, i in enumerate(np.flatnonzero(chosen)):
        lo, hi = starts[k], starts[k + 1]
        label = index["labels"][i]
        clips.append(
            Clip(
                name=str(index["names"][i]),
                poses=arrays["poses"][lo:hi] if "poses" in arrays else None,
                trans=arrays["trans"][lo:hi] if "trans" in arrays else None,
                label=int(label) if label.ndim == 0 else label,
                fps=float(index["fps"][i]),
                joints=arrays["joints"][lo:hi] if "joints" in arrays else None,
                tags=tags[k] if tags is not None else {},
                frame_labels=frame_labels[lo:hi]
                if frame_labeled is not None and frame_labeled[k]
                else None,
            )
        )
    return clips


def _tags(column: np.ndarray) -> list[dict[str, str]]:
    """The tags of a cache's clips from their JSON strings (ValueError when malformed)."""
    out = []
    for text in column:
        tags = json.loads(str(text))
        if not isinstance(tags, dict) or not all(isinstance(v, str) for v in tags.values()):
            raise ValueError(f"tags {str(text)[:80]!r} are not an object of strings")
        out.append(tags)
    return out


def tag_counts(clips: Iterable[Clip]) -> dict[str, dict[str, int]]:
    """Clips per value of each tag, e.g. ``{"style": {"normal": 3, "elderly": 2}}``."""
    counts: dict[str, Counter] = {}
    for clip in clips:
        for key, value in clip.tags.items():
            counts.setdefault(key, Counter())[value] += 1
    return {key: dict(sorted(c.items())) for key, c in sorted(counts.items())}


def read_cache_meta(path: str | Path) -> dict | None:
    """The ``meta`` dict of a clip cache, or None when the file is absent or unreadable
    (reads only that member, so checking a large cache is cheap)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            return json.loads(str(data["meta"]))
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None


def split_counts(count: int, fractions: Sequence[float]) -> tuple[int, int, int]:
    """Clips of one class per split: rounded fractions, at least one in every split with a
    positive fraction when the class has enough clips (taken from train)."""
    val, test = (round(count * f) for f in fractions[1:])
    if count >= 3:
        val = max(val, 1) if fractions[1] > 0 else 0
        test = max(test, 1) if fractions[2] > 0 else 0
    test = min(test, count - val)
    return count - val - test, val, test


def check_split_fractions(fractions: Sequence[float]) -> None:
    """Refuse anything but three non-negative fractions summing to 1 (data.split_fractions)."""
    if len(fractions) != 3 or abs(sum(fractions) - 1.0) > 1e-6 or min(fractions) < 0:
        raise ConfigError(
            f"data.split_fractions must be three fractions summing to 1, got {list(fractions)}"
        )


def stratified_splits(labels: Sequence[int], fractions: Sequence[float], seed: int) -> list[str]:
    """A split name per clip: per class, a seeded shuffle cut by :func:`split_counts`."""
    check_split_fractions(fractions)
    labels = np.asarray(labels)
    splits = np.empty(len(labels), dtype=object)
    rng = np.random.default_rng(seed)
    for label in np.unique(labels):
        members = rng.permutation(np.flatnonzero(labels == label))
        n_train, n_val, _ = split_counts(len(members), fractions)
        splits[members[:n_train]] = "train"
        splits[members[n_train : n_train + n_val]] = "val"
        splits[members[n_train + n_val :]] = "test"
    return splits.tolist()
