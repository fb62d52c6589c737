"""stage=classifier: trains the action classifier that later scores generated motion.

Input: joints from forward kinematics with the first-frame root at the origin (the
evaluator protocol); cross-entropy for single labels, BCE for multi-hot labels.

Its test step (``train.py test=true``, and ``eval.py ckpt=<classifier ckpt>``) logs
``test/loss``, ``test/accuracy`` (and ``test/map`` for multi-hot labels) and keeps in
:attr:`~posegpt.stages.base.Stage.test_results` what eval.py reports: the accuracy overall
and per class, the confusion matrix and the number of clips.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
import torch.nn.functional as F
from hydra.utils import instantiate
from torchmetrics import MetricCollection
from torchmetrics.classification import MulticlassConfusionMatrix

from posegpt.body.transforms import root_to_origin
from posegpt.data.batch import MotionBatch
from posegpt.errors import ConfigError
from posegpt.metrics.classification import MeanAveragePrecision, label_accuracy
from posegpt.stages.base import Stage


class ClassifierStage(Stage):
    """Lightning wrapper of :class:`posegpt.models.classifier.ActionClassifier`.

    Args:
        net: the model config (a plain dict with ``_target_``), kept in hparams so a
            checkpoint rebuilds its own model.
        num_classes, class_names, multi_label: the dataset's label set.
        optim: the optimizer and schedule (:class:`~posegpt.stages.base.Stage`).
    """

    # It reads joint positions only, so joints-only datasets (data.format=a2m_joints) serve it.
    needs_rotations = False
    # It learns one label per crop, so the datamodule refuses transition crops for it.
    needs_clip_labels = True

    def __init__(
        self,
        net: dict[str, Any],
        num_classes: int,
        class_names: list[str] | None = None,
        multi_label: bool = False,
        optim: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(optim)
        self.save_hyperparameters()
        self.net = instantiate(net, num_classes=num_classes)
        self.metrics = torch.nn.ModuleDict(
            {
                f"{s}_metrics": self._make_metrics(num_classes, multi_label, s)
                for s in ("train", "val", "test")
            }
        )
        # rows: true class (a multi-hot clip's first label), columns: predicted
        self.test_confusion = MulticlassConfusionMatrix(num_classes=num_classes)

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

    def set_hidden_init(self, value: str) -> None:
        """The GRU's start state when scoring: ``randn`` (the reference protocol's) or
        ``zeros`` (deterministic)."""
        if value not in ("randn", "zeros"):
            raise ConfigError(f"hidden_init must be randn or zeros, got {value!r}")
        self.net.hidden_init = value

    def report(
        self, results: dict[str, Any], class_names: Sequence[str], split: str
    ) -> tuple[str, dict[str, float]]:
        """The accuracy (and mAP) of a test on ``split``, as metrics.md and scalars."""
        scalars = {f"eval/{k}": results[k] for k in ("accuracy", "map") if k in results}
        return (
            f"Accuracy {results['accuracy']:.4f} on {split} ({results['num_clips']} clips)",
            scalars,
        )

    def _step(self, batch: MotionBatch, split: str) -> torch.Tensor:
        logits = self(batch)
        if self.hparams.multi_label:
            loss = F.binary_cross_entropy_with_logits(logits, batch.action)
            self.metrics[f"{split}_metrics"].update(logits.detach(), batch.action.long())
            first_label = batch.action.argmax(-1)
        else:
            loss = F.cross_entropy(logits, batch.action)
            self.metrics[f"{split}_metrics"].update(logits.detach(), batch.action)
            first_label = batch.action
        if split == "test":
            self.test_confusion.update(logits.detach().argmax(-1), first_label)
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

    def on_test_epoch_end(self) -> None:
        """Keep the split's results (:attr:`test_results`) for eval.py: ``accuracy``
        (and ``map``), ``num_clips``, ``per_class_accuracy`` (class name -> the fraction of
        its clips classified as it, None without clips) and ``confusion``."""
        scores = {k: float(v) for k, v in self.metrics["test_metrics"].compute().items()}
        matrix = self.test_confusion.compute()
        support = matrix.sum(1)
        self.test_results = {
            "accuracy": scores["test/accuracy"],
            "num_clips": int(support.sum()),
            "per_class_accuracy": {
                name: (float(matrix[c, c] / support[c]) if support[c] else None)
                for c, name in enumerate(self.data_class_names())
            },
            "confusion": matrix.tolist(),
        }
        if "test/map" in scores:
            self.test_results["map"] = scores["test/map"]
        self.test_confusion.reset()
