"""Loading our checkpoints safely (weights_only) and rebuilding what they were trained with."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import lightning as L
import torch
from hydra.utils import get_class, instantiate

from posegpt.data.datamodule import MotionDataModule
from posegpt.errors import CheckpointError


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
    except Exception as err:
        raise CheckpointError(
            f"{key}={path}: cannot be read as a torch checkpoint ({err})"
        ) from err


def checkpoint_config(path: str | Path, key: str = "ckpt") -> dict[str, Any]:
    """The resolved run config that train.py stored in the checkpoint."""
    config = read_checkpoint(path, key).get("posegpt_config")
    if not isinstance(config, dict) or "stage" not in config:
        raise CheckpointError(f"{key}={path}: not a posegpt checkpoint (no stored run config)")
    return config


def load_stage(path: str | Path, key: str = "ckpt") -> tuple[L.LightningModule, dict[str, Any]]:
    """The LightningModule of a checkpoint, in eval mode, and the run config (``key``: the
    config key the path came from, for error messages)."""
    config = checkpoint_config(path, key)
    cls = get_class(config["stage"]["module"]["_target_"])
    module = cls.load_from_checkpoint(path, map_location="cpu", weights_only=True)
    return module.eval(), config


def build_datamodule(data_cfg: dict[str, Any]) -> MotionDataModule:
    """Instantiate a datamodule from a (stored or composed) data config."""
    datamodule = instantiate(data_cfg)
    if not isinstance(datamodule, MotionDataModule):
        raise TypeError(
            f"data._target_ must build a MotionDataModule, got {type(datamodule).__name__}"
        )
    return datamodule
