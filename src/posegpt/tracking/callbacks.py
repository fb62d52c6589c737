"""Callbacks shared by all stages."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
from lightning.pytorch.callbacks import ModelCheckpoint

from posegpt.data.bvh_library import BvhDataModule
from posegpt.utils.checkpoint_io import CALIBRATION_KEY


class EpochSeed(L.Callback):
    """Reseed every RNG at the start of each training epoch from (seed, epoch, rank).

    The random state of epoch e then does not depend on what ran before it (sanity
    checks, validation, an interruption), so a run resumed from an epoch checkpoint
    repeats the uninterrupted run exactly.
    """

    def __init__(self, seed: int) -> None:
        self.seed = seed

    def on_train_epoch_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        state = np.random.SeedSequence([self.seed, trainer.current_epoch, trainer.global_rank])
        L.seed_everything(int(state.generate_state(1)[0]), workers=True, verbose=False)


class ConfigInCheckpoint(L.Callback):
    """Store the run's resolved config (plain containers) in every checkpoint, and for a
    BVH library its rig's calibration (``posegpt_calibration``).

    ``eval.py`` and ``sample.py`` read the config back to rebuild the stage and its dataset
    from the checkpoint alone; the calibration is the one the clips were retargeted with,
    which writing motion back onto the rig needs (:mod:`posegpt.export.rig_choice`), so a
    checkpoint carries it where its library and cache are not. Plain containers keep the
    checkpoint loadable with weights_only.
    """

    def __init__(self, config: dict) -> None:
        self.config = config

    def on_save_checkpoint(
        self, trainer: L.Trainer, pl_module: L.LightningModule, checkpoint: dict
    ) -> None:
        checkpoint["posegpt_config"] = self.config
        datamodule = getattr(trainer, "datamodule", None)
        if isinstance(datamodule, BvhDataModule):
            calibration = datamodule.library_calibration()
            if calibration is not None:
                checkpoint[CALIBRATION_KEY] = calibration.to_json()


class Stopwatch(L.Callback):
    """Log ``time/elapsed_s`` (wall-clock seconds since fit start) at every validation."""

    def __init__(self) -> None:
        self.start: float | None = None

    def on_fit_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self.start = time.perf_counter()

    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if self.start is not None and not trainer.sanity_checking:
            pl_module.log("time/elapsed_s", time.perf_counter() - self.start, rank_zero_only=True)


class RunCheckpoint(ModelCheckpoint):
    """ModelCheckpoint whose best-so-far record survives resuming into a new run dir.

    Every invocation of train.py writes to a fresh run dir, so a resumed run's
    checkpoints go to a new ``dirpath``; Lightning then forgets the best score and the
    first epoch after resuming counts as best. This keeps the whole record (the best may
    stay in the earlier run's folder) and never deletes a file outside its own dirpath.
    """

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        if state_dict.get("dirpath", self.dirpath) == self.dirpath:
            super().load_state_dict(state_dict)
            return
        self.best_model_score = state_dict["best_model_score"]
        self.best_model_path = state_dict["best_model_path"]
        self.kth_best_model_path = state_dict.get("kth_best_model_path", "")
        self.kth_value = state_dict.get("kth_value", self.kth_value)
        self.best_k_models = dict(state_dict.get("best_k_models", {}))
        self.last_model_path = state_dict.get("last_model_path", "")

    def _remove_checkpoint(self, trainer: L.Trainer, filepath: str) -> None:
        if self.dirpath and Path(filepath).resolve().parent == Path(self.dirpath).resolve():
            super()._remove_checkpoint(trainer, filepath)
