"""The samples file format (``samples.npz``, read by eval.py and by users' own tools), and
the motion files sample.py continues (``observed=...``)."""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import BinaryIO

import numpy as np
import torch

from posegpt.body.rotations import axis_angle_to_rot6d
from posegpt.body.skeleton import NUM_JOINTS
from posegpt.data.segments import segment_table
from posegpt.errors import BadInputError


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
    frame_action: np.ndarray | None = None,
    style: np.ndarray | None = None,
    frame_style: np.ndarray | None = None,
    style_names: list[str] | None = None,
) -> Path:
    """Write N motions padded to T frames.

    joints (N, T, 24, 3) float32 metres, poses (N, T, 72) SMPL axis-angle, trans (N, T, 3),
    action (N,) class ids (or (N, C) multi-hot), length (N,) valid frames, fps, and the
    class names. Frames past a sample's length repeat its last frame. With
    ``frame_action``, the label of every frame ((N, T) class ids or (N, T, C) multi-hot),
    the file also holds the segments it makes within each length (see
    :func:`posegpt.data.segments.segment_table`: ``segment_sample``, ``segment_start``,
    ``segment_end``, ``segment_action``). With styles: ``style`` (N,) and ``frame_style``
    (N, T) style ids (-1: any style) and ``style_names``.
    """
    n = joints.shape[0]
    for name, arr, tail in (
        ("poses", poses, (72,)),
        ("trans", trans, (3,)),
        ("joints", joints, (NUM_JOINTS, 3)),
    ):
        if arr.shape[0] != n or arr.shape[2:] != tail or arr.shape[1] != joints.shape[1]:
            raise ValueError(
                f"write_samples: {name} has shape {arr.shape}, expected ({n}, T, {', '.join(map(str, tail))})"
            )
    extra = {}
    if frame_action is not None:
        frame_action = np.asarray(frame_action)
        if frame_action.shape[:2] != joints.shape[:2] or frame_action.ndim not in (2, 3):
            raise ValueError(
                f"write_samples: frame_action has shape {frame_action.shape}, expected "
                f"({n}, {joints.shape[1]}) class ids or ({n}, {joints.shape[1]}, C) multi-hot"
            )
        extra = {"frame_action": frame_action, **segment_table(frame_action, length)}
    if frame_style is not None and style is None:
        style = np.asarray(frame_style)[:, 0]
    if style is not None:
        style = np.asarray(style, dtype=np.int64)
        if style.shape != (n,):
            raise ValueError(f"write_samples: style has shape {style.shape}, expected ({n},)")
        extra["style"] = style
        extra["style_names"] = np.array(list(style_names or []))
    if frame_style is not None:
        frame_style = np.asarray(frame_style, dtype=np.int64)
        if frame_style.shape != joints.shape[:2]:
            raise ValueError(
                f"write_samples: frame_style has shape {frame_style.shape}, expected "
                f"({n}, {joints.shape[1]})"
            )
        extra["frame_style"] = frame_style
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
        **extra,
    )
    return path


def read_samples(path: str | Path) -> dict[str, np.ndarray]:
    """Read a samples file (no pickle); ``frame_action`` and the segment table are there
    when it was written with them (older files have neither)."""
    with np.load(path, allow_pickle=False) as data:
        return {key: data[key] for key in data.files}


# The frame rates a motion file may declare (resampling a 0.001 fps file would make
# thousands of frames of each one).
MIN_FPS, MAX_FPS = 1.0, 1000.0


def read_motion(
    path: str | Path | BinaryIO, where: str | None = None
) -> tuple[np.ndarray, np.ndarray, float | None]:
    """One motion from an npz (no pickle): ``poses`` (T, 72) or (T, 24, 3) SMPL
    axis-angle, or ``rot6d`` (T, 24, 6) or (T, 144); ``trans`` (T, 3) metres, y-up;
    optional ``fps`` (1 to 1000). Returns rot6d (T, 24, 6), trans (T, 3), fps (None when absent).
    ``path`` is a file or an open binary stream (an upload); bad input raises
    BadInputError naming ``where`` (default: the path) and the key."""
    if isinstance(path, str | Path):
        path = Path(path)
    name = where or str(path)
    try:
        loaded = np.load(path, allow_pickle=False)
        if not isinstance(loaded, np.lib.npyio.NpzFile):
            raise ValueError("a single .npy array, not an npz of named arrays")
        with loaded as data:
            arrays = {key: data[key] for key in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as err:
        raise BadInputError(f"{name}: cannot be read as an npz motion ({err})") from err
    if "trans" not in arrays or not ({"poses", "rot6d"} & arrays.keys()):
        raise BadInputError(
            f"{name}: needs 'trans' and 'poses' (axis-angle) or 'rot6d'; it has {sorted(arrays)}"
        )
    trans = np.asarray(arrays["trans"], dtype=np.float32)
    frames = trans.shape[0] if trans.ndim == 2 else -1
    if "rot6d" in arrays:
        key, rot6d = "rot6d", np.asarray(arrays["rot6d"], dtype=np.float32)
        ok = rot6d.shape in ((frames, NUM_JOINTS, 6), (frames, NUM_JOINTS * 6))
        rot6d = rot6d.reshape(frames, NUM_JOINTS, 6) if ok else rot6d
    else:
        key, poses = "poses", np.asarray(arrays["poses"], dtype=np.float32)
        ok = poses.shape in ((frames, 72), (frames, NUM_JOINTS, 3))
        rot6d = (
            axis_angle_to_rot6d(torch.from_numpy(poses.reshape(frames, NUM_JOINTS, 3))).numpy()
            if ok
            else poses
        )
    if trans.ndim != 2 or trans.shape[1] != 3 or frames < 1 or not ok:
        raise BadInputError(
            f"{name}: '{key}' {arrays[key].shape} and 'trans' {trans.shape} are not one motion of "
            f"T >= 1 frames ({key} (T, {'72' if key == 'poses' else '24, 6'}), trans (T, 3); "
            "a samples.npz holds several: save one of them)"
        )
    if not (np.isfinite(rot6d).all() and np.isfinite(trans).all()):
        raise BadInputError(f"{name}: NaN or inf in '{key}' or 'trans'")
    fps = None
    if "fps" in arrays:
        if arrays["fps"].size != 1 or not np.issubdtype(arrays["fps"].dtype, np.number):
            raise BadInputError(f"{name}: 'fps' must be one number, got {arrays['fps'].shape}")
        fps = float(arrays["fps"])
        if not (np.isfinite(fps) and MIN_FPS <= fps <= MAX_FPS):
            raise BadInputError(
                f"{name}: 'fps' must be between {MIN_FPS:g} and {MAX_FPS:g}, got {fps:g}"
            )
    return rot6d, trans, fps
