"""Classification metrics: top-1-in-labels accuracy and mean average precision for
multi-label data (BABEL), and the accuracy a label set calls for."""

from __future__ import annotations

import warnings
from typing import Any

import torch
from torchmetrics import Metric
from torchmetrics.classification import MulticlassAccuracy, MultilabelAveragePrecision


class TopOneInLabels(Metric):
    """Fraction of samples whose highest-scoring class is one of their true labels.

    For multi-hot targets this is the natural accuracy of a single-label prediction; with
    one-hot targets it equals ordinary (micro) accuracy.
    """

    full_state_update = False

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.add_state("hits", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state(
            "total", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum"
        )

    def update(self, logits: torch.Tensor, target: torch.Tensor) -> None:
        """logits (B, C), target (B, C) multi-hot."""
        if logits.shape != target.shape:
            raise ValueError(
                f"TopOneInLabels: logits {tuple(logits.shape)} vs target {tuple(target.shape)}"
            )
        top = logits.argmax(-1)
        self.hits += target.gather(1, top[:, None]).gt(0).sum().double()
        self.total += logits.shape[0]

    def compute(self) -> torch.Tensor:
        return self.hits / self.total.clamp(min=1)


class MeanAveragePrecision(MultilabelAveragePrecision):
    """Macro mean of the per-class average precision over the classes present.

    A class without a positive sample has no defined average precision; torchmetrics'
    macro average counts it as 0, which drags the mean down by the share of absent
    classes. Here it is left out of the mean (:attr:`classes_scored` says how many
    counted in the last :meth:`compute`); NaN when no class has a positive.
    ``update(logits, target)``: logits (B, C), target (B, C) multi-hot.
    """

    def __init__(self, num_labels: int, **kwargs: Any) -> None:
        super().__init__(num_labels=num_labels, average="none", **kwargs)
        self.add_state(
            "positives", default=torch.zeros(num_labels, dtype=torch.long), dist_reduce_fx="sum"
        )
        self.classes_scored = 0

    def update(self, preds: torch.Tensor, target: torch.Tensor) -> None:
        super().update(preds, target.long())
        self.positives += target.gt(0).sum(0)

    def compute(self) -> torch.Tensor:
        with warnings.catch_warnings():  # the absent classes this metric leaves out
            warnings.filterwarnings("ignore", message="No positive samples found in target")
            per_class = super().compute()
        present = self.positives > 0
        self.classes_scored = int(present.sum())
        if not self.classes_scored:
            return per_class.new_tensor(float("nan"))
        return per_class[present].mean()


def label_accuracy(num_classes: int, multi_label: bool) -> Metric:
    """The accuracy of predicted classes against labels: micro accuracy (the reference
    accuracy) for class ids, top-1-in-labels for multi-hot labels. ``update(logits, labels)``."""
    if multi_label:
        return TopOneInLabels()
    return MulticlassAccuracy(num_classes=num_classes, average="micro")
