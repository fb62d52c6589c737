"""Classification metrics for multi-label data (BABEL) that torchmetrics does not offer."""

from __future__ import annotations

import torch
from torchmetrics import Metric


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
