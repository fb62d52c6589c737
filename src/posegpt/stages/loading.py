"""Loading a stage checkpoint back into its LightningModule, whatever the stage."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import lightning as L
from hydra.utils import get_class

from posegpt.utils.checkpoint_io import checkpoint_config


def load_stage(path: str | Path, key: str = "ckpt") -> tuple[L.LightningModule, dict[str, Any]]:
    """The LightningModule of a checkpoint, in eval mode, and the run config (``key``: the
    config key the path came from, for error messages)."""
    config = checkpoint_config(path, key)
    cls = get_class(config["stage"]["module"]["_target_"])
    module = cls.load_from_checkpoint(path, map_location="cpu", weights_only=True)
    return module.eval(), config
