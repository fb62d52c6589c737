"""stage=classifier: trains the action classifier that later scores generated motion.

Input: joints from forward kinematics with the first-frame root at the origin (the
evaluator protocol); cross-entropy for single labels, BCE for multi-hot labels.
"""

from __future__ import annotations

from typing import Any

import lightning as L
import torch
import torch.nn.functional as F
from hydra.utils import instantiate
from torchmetrics import MetricCollection

from posegpt.body.transforms import root_to_origin
from posegpt.data.batch import MotionBatch
from posegpt.metrics.classification import MeanAveragePrecision, label_accuracy
from posegpt.utils.optim import FusedClipping, adam_with_schedule, parameter_groups


class ClassifierStage(FusedClipping, L.LightningModule):
    """Lightning wrapper of :class:`posegpt.models.classifier.ActionClassifier`.

    Args:
        net: the model config (a plain dict with ``_target_``), kept in hparams so a
            checkpoint rebuilds its own model.
        num_classes, class_names, multi_label: the dataset's label set.
        lr, weight_decay, betas: Adam settings.
    """

    # It reads joint positions only, so joints-only datasets (data.format=a2m_joints) serve it.
    needs_rotations = False

    def __init__(
        self,
        net: dict[str, Any],
        num_classes: int,
        class_names: list[str] | None = None,
        multi_label: bool = False,
        lr: float = 1e-3,
        weight_decay: float = 0.0,
        betas: tuple[float, float] = (0.9, 0.999),
    ) -> None:
        super().__init__()
        self.save_hyperparameters()
        self.net = instantiate(net, num_classes=num_classes)
        self.metrics = torch.nn.ModuleDict(
            {
                f"{s}_metrics": self._make_metrics(num_classes, multi_label, s)
                for s in ("train", "val", "test")
            }
        )

    @staticmethod
    def _make_metrics(num_classes: int, multi_label: bool, split: str) -> MetricCollection:
        metrics = {"accuracy": label_accuracy(num_classes, multi_label)}
        if multi_label:
            metrics["map"] = MeanAveragePrecision(num_labels=num_classes)
        return MetricCollection(metrics, prefix=f"{split}/")

    def evaluator_input(self, batch: MotionBatch) -> torch.Tensor:
        """(B, T, 24, 3) joints with the first-frame root at the origin."""
        return root_to_origin(batch.joints())

    def forward(self, batch: MotionBatch) -> torch.Tensor:
        return self.net(self.evaluator_input(batch), batch.length)

    def _step(self, batch: MotionBatch, split: str) -> torch.Tensor:
        logits = self(batch)
        if self.hparams.multi_label:
            loss = F.binary_cross_entropy_with_logits(logits, batch.action)
            self.metrics[f"{split}_metrics"].update(logits.detach(), batch.action.long())
        else:
            loss = F.cross_entropy(logits, batch.action)
            self.metrics[f"{split}_metrics"].update(logits.detach(), batch.action)
        train = split == "train"
        self.log(
            f"{split}/loss",
            loss,
            on_step=train,
            on_epoch=not train,
            prog_bar=True,
            batch_size=batch.batch_size,
            sync_dist=not train,
        )
        self.log_dict(
            self.metrics[f"{split}_metrics"],
            on_step=False,
            on_epoch=True,
            prog_bar=not train,
            batch_size=batch.batch_size,
        )
        return loss

    def training_step(self, batch: MotionBatch, batch_idx: int) -> torch.Tensor:
        return self._step(batch, "train")

    def validation_step(self, batch: MotionBatch, batch_idx: int) -> None:
        self._step(batch, "val")

    def test_step(self, batch: MotionBatch, batch_idx: int) -> None:
        self._step(batch, "test")

    def configure_optimizers(self) -> dict:
        hp = self.hparams
        return adam_with_schedule(
            parameter_groups(self, hp.weight_decay),
            self._trainer,
            lr=hp.lr,
            betas=hp.betas,
            weight_decay=hp.weight_decay,
            warmup_steps=0,
            schedule="constant",
        )
