"""Per-frame labels and the segments they make: a motion of several actions in a row.

A row of per-frame labels is (T,) class ids or (T, C) multi-hot; a segment is a run of
frames with the same label, ``[start, end)``. Datasets build per-frame labels from their
segments (:func:`segments_to_frames`), and generated motions are cut back into segments
(:func:`frame_segments`, :func:`segment_table`) to be written, evaluated or shown.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import pairwise
from typing import NamedTuple

import numpy as np


class Segment(NamedTuple):
    """Frames ``[start, end)`` of one label: a class id, or a multi-hot vector."""

    start: int
    end: int
    label: int | np.ndarray


def frame_segments(frame_labels: np.ndarray, length: int | None = None) -> list[Segment]:
    """The runs of equal labels in the first ``length`` frames (all when None) of a row
    of per-frame labels, (T,) class ids or (T, C) multi-hot."""
    labels = np.asarray(frame_labels)
    if labels.ndim not in (1, 2):
        raise ValueError(f"frame_segments: labels of shape {labels.shape}, expected (T,) or (T, C)")
    labels = labels[: len(labels) if length is None else int(length)]
    if len(labels) == 0:
        return []
    changed = labels[1:] != labels[:-1]
    if labels.ndim == 2:
        changed = changed.any(-1)
    bounds = [0, *(np.flatnonzero(changed) + 1).tolist(), len(labels)]
    return [
        Segment(lo, hi, labels[lo].copy() if labels.ndim == 2 else int(labels[lo]))
        for lo, hi in pairwise(bounds)
    ]


def segments_to_frames(segments: Sequence[Segment], num_frames: int) -> np.ndarray:
    """(T,) class ids from segments that tile ``[0, num_frames)`` in order (ValueError on a
    gap or an overlap)."""
    out = np.empty(num_frames, dtype=np.int64)
    at = 0
    for start, end, label in segments:
        if start != at or end <= start:
            raise ValueError(
                f"segments_to_frames: segment [{start}, {end}) does not follow frame {at}"
            )
        out[start:end] = int(label)
        at = end
    if at != num_frames:
        raise ValueError(f"segments_to_frames: segments end at frame {at}, not {num_frames}")
    return out


def segment_table(frame_action: np.ndarray, length: np.ndarray) -> dict[str, np.ndarray]:
    """The segments of N rows of per-frame labels ((N, T) or (N, T, C)), each cut at its
    length, as flat arrays: ``segment_sample`` (S,) row, ``segment_start`` and
    ``segment_end`` (S,) frames, ``segment_action`` (S,) class ids or (S, C) multi-hot."""
    frame_action = np.asarray(frame_action)
    rows = [
        (i, segment)
        for i, (labels, n) in enumerate(zip(frame_action, np.asarray(length), strict=True))
        for segment in frame_segments(labels, int(n))
    ]
    tail = frame_action.shape[2:]
    actions = [np.asarray(s.label) for _, s in rows]
    return {
        "segment_sample": np.array([i for i, _ in rows], dtype=np.int64),
        "segment_start": np.array([s.start for _, s in rows], dtype=np.int64),
        "segment_end": np.array([s.end for _, s in rows], dtype=np.int64),
        "segment_action": (
            np.stack(actions).astype(frame_action.dtype)
            if actions
            else np.zeros((0, *tail), dtype=frame_action.dtype)
        ),
    }
