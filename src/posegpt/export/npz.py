"""The samples file format: ``samples.npz``, read by eval.py and by users' own tools."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def write_samples(
    path: str | Path,
    *,
    joints: np.ndarray,
    poses: np.ndarray,
    trans: np.ndarray,
    action: np.ndarray,
    length: np.ndarray,
    fps: float,
    class_names: list[str],
) -> Path:
    """Write N motions padded to T frames.

    joints (N, T, 24, 3) float32 metres, poses (N, T, 72) SMPL axis-angle, trans (N, T, 3),
    action (N,) class ids (or (N, C) multi-hot), length (N,) valid frames, fps, and the
    class names. Frames past a sample's length repeat its last frame.
    """
    n = joints.shape[0]
    for name, arr, tail in (
        ("poses", poses, (72,)),
        ("trans", trans, (3,)),
        ("joints", joints, (24, 3)),
    ):
        if arr.shape[0] != n or arr.shape[2:] != tail or arr.shape[1] != joints.shape[1]:
            raise ValueError(
                f"write_samples: {name} has shape {arr.shape}, expected ({n}, T, {', '.join(map(str, tail))})"
            )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(
        path,
        joints=joints.astype(np.float32),
        poses=poses.astype(np.float32),
        trans=trans.astype(np.float32),
        action=np.asarray(action),
        length=np.asarray(length, dtype=np.int64),
        fps=np.float32(fps),
        class_names=np.array(class_names),
    )
    return path


def read_samples(path: str | Path) -> dict[str, np.ndarray]:
    """Read a samples file (no pickle)."""
    with np.load(path, allow_pickle=False) as data:
        return {key: data[key] for key in data.files}
