"""Callbacks that render motion during training: files in the run dir, and wandb videos."""

from __future__ import annotations

import logging
from pathlib import Path

import lightning as L
import torch
from lightning.pytorch.loggers import WandbLogger

from posegpt.data.batch import collate_motion
from posegpt.viz.skeleton import render_comparison

log = logging.getLogger(__name__)


class ReconstructionVideos(L.Callback):
    """Every ``every_n_epochs`` validations, render ground truth beside reconstruction.

    Uses the first ``num_samples`` validation clips and the stage's ``reconstruct(batch)``;
    writes ``<run dir>/videos/recon_epochXXX_i.gif`` and logs them to wandb when a
    WandbLogger is attached. Runs on rank 0 only.
    """

    def __init__(self, every_n_epochs: int = 10, num_samples: int = 2) -> None:
        self.every_n_epochs = every_n_epochs
        self.num_samples = num_samples

    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        epoch = trainer.current_epoch
        if trainer.sanity_checking or not trainer.is_global_zero or self.every_n_epochs <= 0:
            return
        if (epoch + 1) % self.every_n_epochs and epoch + 1 != trainer.max_epochs:
            return
        dataset = trainer.datamodule.dataset("val")
        batch = collate_motion([dataset[i] for i in range(min(self.num_samples, len(dataset)))])
        with torch.no_grad():
            true, recon = pl_module.reconstruct(batch.to(pl_module.device))
        out_dir = Path(trainer.default_root_dir) / "videos"
        paths = []
        for i in range(batch.batch_size):
            n = int(batch.length[i])
            path = out_dir / f"recon_epoch{epoch:03d}_{i}.gif"
            render_comparison(
                [true[i, :n].cpu().numpy(), recon[i, :n].cpu().numpy()],
                ["ground truth", "reconstruction"],
                path,
                fps=batch.fps,
            )
            paths.append(path)
        for logger in trainer.loggers:
            if isinstance(logger, WandbLogger):
                import wandb

                logger.experiment.log(
                    {
                        "val/reconstructions": [wandb.Video(str(p), format="gif") for p in paths],
                        "trainer/global_step": trainer.global_step,
                    }
                )
        log.info("reconstruction videos: %s", ", ".join(str(p) for p in paths))
