"""Callbacks that render motion during training: files in the run dir, and wandb videos."""

from __future__ import annotations

import logging
from pathlib import Path

import lightning as L
import torch

from posegpt.body.kinematics import forward_kinematics_matrix
from posegpt.data.batch import collate_motion
from posegpt.tracking.dashboards import log_videos
from posegpt.utils.filenames import unique_slugs
from posegpt.viz.skeleton import render_animation, render_comparison

log = logging.getLogger(__name__)


class VideoCallback(L.Callback):
    """Renders every ``every_n_epochs`` validations and after the last epoch, on rank 0
    only, to ``<run dir>/videos/`` and to wandb when a WandbLogger is attached."""

    wandb_key = "val/videos"

    def __init__(self, every_n_epochs: int) -> None:
        self.every_n_epochs = every_n_epochs

    def due(self, trainer: L.Trainer) -> bool:
        """Whether this validation renders."""
        if trainer.sanity_checking or not trainer.is_global_zero or self.every_n_epochs <= 0:
            return False
        epoch = trainer.current_epoch + 1
        return epoch % self.every_n_epochs == 0 or epoch == trainer.max_epochs

    def out_dir(self, trainer: L.Trainer) -> Path:
        return Path(trainer.default_root_dir) / "videos"

    def publish(self, trainer: L.Trainer, paths: list[Path]) -> None:
        """Log the rendered files to wandb (at the global step) and name them in the log."""
        log_videos(trainer, self.wandb_key, paths)
        log.info("%s: %s", self.wandb_key, ", ".join(str(p) for p in paths))


class ReconstructionVideos(VideoCallback):
    """Ground truth beside reconstruction, for the first ``num_samples`` validation clips.

    Uses the stage's ``reconstruct(batch)``; writes ``videos/recon_epochXXX_i.gif``.
    """

    wandb_key = "val/reconstructions"

    def __init__(self, every_n_epochs: int = 10, num_samples: int = 2) -> None:
        super().__init__(every_n_epochs)
        self.num_samples = num_samples

    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if not self.due(trainer):
            return
        epoch = trainer.current_epoch
        dataset = trainer.datamodule.dataset("val")
        batch = collate_motion([dataset[i] for i in range(min(self.num_samples, len(dataset)))])
        with torch.no_grad():
            true, recon = pl_module.reconstruct(batch.to(pl_module.device))
        paths = []
        for i in range(batch.batch_size):
            n = int(batch.length[i])
            path = self.out_dir(trainer) / f"recon_epoch{epoch:03d}_{i}.gif"
            render_comparison(
                [true[i, :n].cpu().numpy(), recon[i, :n].cpu().numpy()],
                ["ground truth", "reconstruction"],
                path,
                fps=batch.fps,
            )
            paths.append(path)
        self.publish(trainer, paths)


class SampleVideos(VideoCallback):
    """One generated motion per action (the first ``max_actions``), from the prior stage's
    sampler (``sample_motions``, with the stage's ``sampling`` settings:
    ``stage.module.sampling``); writes ``videos/samples_epochXXX_<action>.gif`` (the
    action's name as :func:`~posegpt.utils.filenames.slug` makes it; the real name is the
    title).

    Args:
        length: frames per sample (None: the data's crop length ``data.seq_len``).
        seed: the draws' seed (the same every time, so successive videos show the model
            changing, not the dice).
    """

    wandb_key = "val/samples"

    def __init__(
        self,
        every_n_epochs: int = 20,
        length: int | None = None,
        max_actions: int = 12,
        seed: int = 0,
    ) -> None:
        super().__init__(every_n_epochs)
        self.length, self.max_actions = length, max_actions
        self.seed = seed

    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if not self.due(trainer):
            return
        names = list(pl_module.hparams.class_names or [])[: self.max_actions]
        count = len(names)
        device = pl_module.device
        action = torch.arange(count, device=device)
        if pl_module.hparams.multi_label:
            action = torch.eye(pl_module.hparams.num_classes, device=device)[:count]
        length = torch.full((count,), self.length or trainer.datamodule.seq_len, device=device)
        generator = torch.Generator(device=device).manual_seed(self.seed)
        motion = pl_module.sampler().sample_motions(
            action, length, sampling=pl_module.sampling, generator=generator
        )
        joints = forward_kinematics_matrix(motion.rotmat, motion.trans).cpu().numpy()
        paths = []
        for i, (name, file_name) in enumerate(zip(names, unique_slugs(names), strict=True)):
            path = (
                self.out_dir(trainer) / f"samples_epoch{trainer.current_epoch:03d}_{file_name}.gif"
            )
            render_animation(joints[i], path, pl_module.fps, title=name)
            paths.append(path)
        self.publish(trainer, paths)
