"""Reading our checkpoints safely (weights_only) and the run config stored in them."""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any

import torch

from posegpt.errors import CheckpointError

# The checkpoint entry holding the rig calibration of a BVH library's run (its JSON form).
CALIBRATION_KEY = "posegpt_calibration"


def read_checkpoint(path: str | Path, key: str = "ckpt", mmap: bool = False) -> dict[str, Any]:
    """The checkpoint dict, loaded with ``weights_only=True`` (a checkpoint never runs code).

    ``key`` is the config key the path came from, named in error messages; ``mmap`` maps
    the tensors from the file instead of reading them (for a look at a few entries).
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{key}={path}: no such file")
    try:
        return torch.load(path, map_location="cpu", weights_only=True, mmap=mmap)
    except pickle.UnpicklingError:  # torch's message advises loading it unsafely: never
        raise CheckpointError(
            f"{key}={path}: not a plain checkpoint (it pickles objects other than tensors "
            "and containers, which could run code; nothing of it was loaded)"
        ) from None
    except Exception as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise CheckpointError(
            f"{key}={path}: cannot be read as a torch checkpoint ({first})"
        ) from None


def stored_config(data: dict[str, Any], path: str | Path, key: str = "ckpt") -> dict[str, Any]:
    """The resolved run config that train.py stored in a loaded checkpoint ``data``."""
    config = data.get("posegpt_config") if isinstance(data, dict) else None
    if not isinstance(config, dict) or "stage" not in config:
        raise CheckpointError(f"{key}={path}: not a posegpt checkpoint (no stored run config)")
    return config


def checkpoint_config(path: str | Path, key: str = "ckpt") -> dict[str, Any]:
    """The resolved run config that train.py stored in the checkpoint at ``path``."""
    return stored_config(read_checkpoint(path, key), path, key)


def stored_calibration(path: str | Path, key: str = "ckpt") -> dict[str, Any] | None:
    """The rig calibration (JSON form, :class:`posegpt.data.calibration.RigCalibration`)
    that a run on a BVH library stored in its checkpoint at ``path``; None where the run
    stored none (other data, a rest-calibrated rig, or a checkpoint from before it was kept)."""
    calibration = read_checkpoint(path, key, mmap=True).get(CALIBRATION_KEY)
    return calibration if isinstance(calibration, dict) else None
