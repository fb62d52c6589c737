"""Sets of motions the protocol scores: joint positions with labels and lengths.

A :class:`MotionSet` comes from a file (``motions=`` / ``reference=``: motions made by any
model) or from draws of a dataset's real clips (:class:`RealClips`); both offer
``draw(num, seed)``, the seeded subset one repetition of the protocol scores.
"""

from __future__ import annotations

import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from posegpt.body.skeleton import NUM_JOINTS
from posegpt.data.batch import collate_motion
from posegpt.data.datamodule import MotionDataset
from posegpt.errors import BadInputError
from posegpt.models.evaluator import to_frame

Seed = int | Sequence[int]


def pad_after_length(joints: torch.Tensor, length: torch.Tensor) -> torch.Tensor:
    """Frames at or past each motion's length replaced by its last valid frame."""
    frames = torch.arange(joints.shape[1], device=joints.device)
    last = torch.minimum(frames[None], (length.to(joints.device) - 1)[:, None])  # (N, T)
    return joints.gather(1, last[..., None, None].expand_as(joints))


def _draw_indices(rng: np.random.Generator, pool: int, num: int) -> np.ndarray:
    """``num`` shuffled positions in ``range(pool)``: without replacement when the pool is
    large enough, with replacement otherwise."""
    return rng.choice(pool, size=num, replace=num > pool)


@dataclass
class MotionSet:
    """joints (N, T, 24, 3) metres in our frame (y up, facing +z), action (N,) class ids or
    (N, C) multi-hot, length (N,) valid frames (frames past it repeat the last valid
    one), fps when known, style (N,) style ids when the motions have styles."""

    joints: torch.Tensor
    action: torch.Tensor
    length: torch.Tensor
    fps: float | None = None
    style: torch.Tensor | None = None

    def __len__(self) -> int:
        return self.joints.shape[0]

    def subset(self, index: torch.Tensor | np.ndarray) -> MotionSet:
        index = torch.as_tensor(index, dtype=torch.long)
        style = None if self.style is None else self.style[index]
        return MotionSet(
            self.joints[index], self.action[index], self.length[index], self.fps, style
        )

    def draw(self, num: int, seed: Seed) -> MotionSet:
        """``num`` motions drawn with ``seed`` (a shuffle of the whole set when ``num`` is its size)."""
        rng = np.random.default_rng(np.random.SeedSequence(seed))
        return self.subset(_draw_indices(rng, len(self), num))


def read_motion_set(
    path: str | Path,
    key: str = "motions",
    frame: str = "posegpt",
    num_classes: int | None = None,
) -> MotionSet:
    """Motions from an npz (no pickle): ``joints`` (N, T, 24, 3) or (N, T, 72) metres,
    ``action`` (N,) class ids or (N, C) multi-hot, optional ``length`` (N,) (default T),
    ``fps`` and ``style`` (N,) style ids (sample.py's, -1: any style). ``frame``: the frame the joints are in (see :data:`evaluator.FRAMES`); they are
    turned into ours. Bad files raise BadInputError naming ``key`` and the file."""
    path = Path(path)
    where = f"{key}={path}"
    if not path.is_file():
        raise BadInputError(f"{where}: no such file")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {name: data[name] for name in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as err:
        raise BadInputError(f"{where}: cannot be read as an npz of motions ({err})") from err
    missing = {"joints", "action"} - arrays.keys()
    if missing:
        raise BadInputError(f"{where}: needs 'joints' and 'action'; it has {sorted(arrays)}")
    joints = np.asarray(arrays["joints"])
    if joints.ndim == 3 and joints.shape[-1] == 72:
        joints = joints.reshape(*joints.shape[:2], NUM_JOINTS, 3)
    if joints.ndim != 4 or joints.shape[2:] != (NUM_JOINTS, 3) or min(joints.shape[:2]) < 1:
        raise BadInputError(
            f"{where}: 'joints' has shape {joints.shape}, expected (N, T, 24, 3) or (N, T, 72)"
        )
    if not np.issubdtype(joints.dtype, np.floating) or not np.isfinite(joints).all():
        raise BadInputError(f"{where}: 'joints' must be finite floats (NaN, inf or {joints.dtype})")
    n, t = joints.shape[:2]
    action = np.asarray(arrays["action"])
    if action.shape[:1] != (n,) or action.ndim > 2:
        raise BadInputError(
            f"{where}: 'action' has shape {action.shape}, expected ({n},) or ({n}, C)"
        )
    if action.ndim == 1 and not np.issubdtype(action.dtype, np.integer):
        raise BadInputError(f"{where}: 'action' must hold integer class ids, got {action.dtype}")
    classes = action.shape[1] if action.ndim == 2 else None
    if num_classes is not None:
        if classes is not None and classes != num_classes:
            raise BadInputError(
                f"{where}: 'action' has {classes} classes, the evaluator {num_classes}"
            )
        if classes is None and (action.min() < 0 or action.max() >= num_classes):
            raise BadInputError(
                f"{where}: 'action' holds ids {action.min()}..{action.max()}, outside the "
                f"evaluator's 0..{num_classes - 1}"
            )
    length = np.asarray(arrays.get("length", np.full(n, t)))
    if (
        length.shape != (n,)
        or not np.issubdtype(length.dtype, np.integer)
        or (length < 1).any()
        or (length > t).any()
    ):
        raise BadInputError(f"{where}: 'length' must be ({n},) integers in 1..{t}")
    fps = float(arrays["fps"]) if "fps" in arrays else None
    if fps is not None and not (np.isfinite(fps) and fps > 0):
        raise BadInputError(f"{where}: 'fps' must be positive, got {fps}")
    style = None
    if "style" in arrays:
        style = np.asarray(arrays["style"])
        if style.shape != (n,) or not np.issubdtype(style.dtype, np.integer) or (style < -1).any():
            raise BadInputError(f"{where}: 'style' must be ({n},) integer style ids (-1: any)")
    length_t = torch.from_numpy(length.astype(np.int64))
    joints_t = to_frame(torch.from_numpy(joints.astype(np.float32)), frame, "posegpt")
    action_t = torch.from_numpy(action.astype(np.float32 if action.ndim == 2 else np.int64))
    style_t = None if style is None else torch.from_numpy(style.astype(np.int64))
    return MotionSet(pad_after_length(joints_t, length_t), action_t, length_t, fps, style_t)


class RealClips:
    """Seeded draws of a split's real clips: random crops of ``seq_len`` frames (shorter
    clips whole), canonicalised as the datamodule does, never augmented.

    Args:
        dataset: the split (``datamodule.dataset(split)``).
        fps: its frame rate.
    """

    def __init__(self, dataset: MotionDataset, fps: float) -> None:
        if len(dataset) == 0:
            raise BadInputError("the split to draw real clips from has no clips")
        self.crops = MotionDataset(
            dataset.clips, dataset.seq_len, canonical=dataset.canonical, styles=dataset.styles
        )
        self.fps = fps

    def __len__(self) -> int:
        return len(self.crops)

    def draw(self, num: int, seed: Seed) -> MotionSet:
        """``num`` clips (without replacement when the split has that many), each with its
        own random crop, all drawn from ``seed``."""
        rng = np.random.default_rng(np.random.SeedSequence(seed))
        chosen = _draw_indices(rng, len(self.crops), num)
        crop_seeds = rng.integers(0, 2**63 - 1, size=num)
        batch = collate_motion(
            [self.crops[(int(i), int(s))] for i, s in zip(chosen, crop_seeds, strict=True)]
        )
        with torch.no_grad():
            joints = batch.joints().float()
        return MotionSet(joints, batch.action, batch.length, self.fps, batch.style)
