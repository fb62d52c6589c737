"""Novelty: how far each motion is from its nearest training clip.

A prior that replays its training clips scores a low FID (its motions are real motions)
and a high accuracy; what gives it away is distance to the training set. For each motion
the distance to the nearest training motion is taken in two spaces:

- the evaluator's features (what FID reads), Euclidean;
- canonicalised joint positions: the first ``frames`` frames, turned so the first frame
  faces +z with its root above the origin (height kept), against every window of
  ``frames`` frames of the training clips (at a stride, so a replay of any stretch of a
  clip is found), as the root-mean-square joint distance in metres.

Generated motions are judged beside real held-out clips measured the same way: real test
clips are new motion of the same kind, so a generator whose median nearest-training
distance is well below theirs replays its training data (the ratio of the two medians is
the figure; near 1 is right). The nearest-neighbour test of generative models (e.g. the
memorisation checks of image and motion diffusion papers) in the two spaces motion
generators are judged in.
"""

from __future__ import annotations

import torch

from posegpt.body.rotations import yaw_matrix
from posegpt.body.transforms import joints_heading

CHUNK = 256  # queries per distance matrix
CANDIDATES = 4  # nearest references re-measured exactly
# The figures, with their table headers.
NOVELTY_KEYS = {
    "novelty_features": "Nearest training clip, features",
    "novelty_joints_m": "Nearest training clip, joints (m)",
}


def nearest_distances(queries: torch.Tensor, references: torch.Tensor) -> torch.Tensor:
    """For each query (N, D), the Euclidean distance (N,) to its nearest reference (M, D),
    float64: the :data:`CANDIDATES` nearest by a float32 distance matrix (in chunks, so
    memory stays at CHUNK x M), then re-measured exactly (a copy is at 0, not at float32's
    rounding)."""
    if queries.ndim != 2 or references.ndim != 2 or queries.shape[1] != references.shape[1]:
        raise ValueError(
            f"novelty: queries (N, D) and references (M, D) expected, got "
            f"{tuple(queries.shape)} and {tuple(references.shape)}"
        )
    if references.shape[0] == 0:
        raise ValueError("novelty: no reference motions to compare with")
    refs = references.float()
    k = min(CANDIDATES, refs.shape[0])
    out = []
    for i in range(0, queries.shape[0], CHUNK):
        chunk = queries[i : i + CHUNK].to(refs.device)
        near = torch.cdist(chunk.float(), refs).topk(k, dim=1, largest=False).indices
        exact = (refs[near].double() - chunk.double()[:, None]).norm(dim=-1)  # (n, k)
        out.append(exact.amin(1))
    return torch.cat(out) if out else torch.zeros(0, dtype=torch.float64)


def canonical_windows(joints: torch.Tensor, frames: int, step: int = 1) -> torch.Tensor:
    """Windows (N, frames, J, 3) -> (N, ceil(frames / step) * J * 3) float32: each turned
    so its first frame faces +z with the root above the origin (height kept), every
    ``step``-th frame kept, flattened and scaled so that a Euclidean distance between two
    is their root-mean-square joint distance in metres."""
    if joints.ndim != 4 or joints.shape[1] != frames:
        raise ValueError(
            f"novelty: windows (N, {frames}, J, 3) expected, got {tuple(joints.shape)}"
        )
    yaw = joints_heading(joints[:, 0])  # (N,)
    turned = joints[:, ::step] @ yaw_matrix(-yaw).transpose(-1, -2)[:, None]
    ground = torch.tensor([1.0, 0.0, 1.0], dtype=joints.dtype, device=joints.device)
    flat = (turned - turned[:, :1, :1] * ground).flatten(1)
    return (flat / (turned.shape[1] * joints.shape[2]) ** 0.5).float()


def sliding_windows(joints: torch.Tensor, length: torch.Tensor, frames: int, stride: int):
    """All windows of ``frames`` valid frames (K, frames, J, 3) of motions (N, T, J, 3) with
    lengths (N,), starting every ``stride`` frames (and at each motion's last possible
    start); motions shorter than ``frames`` give none."""
    windows = []
    for motion, n in zip(joints, length.tolist(), strict=True):
        if n < frames:
            continue
        starts = sorted({*range(0, n - frames + 1, stride), n - frames})
        windows.append(torch.stack([motion[s : s + frames] for s in starts]))
    if not windows:
        return joints.new_zeros(0, frames, *joints.shape[2:])
    return torch.cat(windows)


def first_windows(joints: torch.Tensor, length: torch.Tensor, frames: int) -> torch.Tensor:
    """The first ``frames`` frames of each motion at least that long (K, frames, J, 3)."""
    return joints[length >= frames, :frames]
