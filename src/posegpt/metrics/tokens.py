"""Next-index prediction quality of the prior over an epoch, correct under DDP."""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torchmetrics import Metric


def masked_nll(logits: torch.Tensor, targets: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Cross-entropy of each valid index: logits (B, T, K, V), targets (B, T, K), mask (B, T)
    -> (N, K) for the N valid steps."""
    valid = mask.bool()
    picked = logits[valid].float()  # (N, K, V)
    return F.cross_entropy(picked.flatten(0, 1), targets[valid].flatten(), reduction="none").view(
        picked.shape[:2]
    )


class TokenMetrics(Metric):
    """Mean cross-entropy per index (``loss``), top-1 accuracy and perplexity (exp of the
    loss), over all valid indices of an epoch; the sums are all-reduced under DDP."""

    full_state_update = False

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.add_state("nll", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("correct", default=torch.tensor(0), dist_reduce_fx="sum")
        self.add_state("count", default=torch.tensor(0), dist_reduce_fx="sum")

    def update(self, logits: torch.Tensor, targets: torch.Tensor, mask: torch.Tensor) -> None:
        """logits (B, T, K, V), targets (B, T, K), mask (B, T)."""
        valid = mask.bool()
        self.nll += masked_nll(logits, targets, mask).double().sum()
        self.correct += (logits[valid].argmax(-1) == targets[valid]).sum()
        self.count += targets[valid].numel()

    def compute(self) -> dict[str, torch.Tensor]:
        loss = (self.nll / self.count.clamp(min=1)).float()
        return {
            "loss": loss,
            "token_accuracy": self.correct.float() / self.count.clamp(min=1),
            "perplexity": loss.exp(),
        }
