"""Codebook usage over an epoch, correct under DDP (counts are sum-reduced)."""

from __future__ import annotations

from collections.abc import Iterable
from itertools import islice
from typing import Any

import torch
from torchmetrics import Metric

from posegpt.data.batch import MotionBatch
from posegpt.data.tokens import Encoder
from posegpt.models.quantizer import CodebookStats, code_counts, codebook_stats


class CodebookUsage(Metric):
    """Fraction of codes used (averaged over codebooks, in [0, 1]) and perplexity."""

    full_state_update = False

    def __init__(self, num_codebooks: int, codebook_size: int, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.num_codebooks, self.codebook_size = num_codebooks, codebook_size
        self.add_state(
            "counts", default=torch.zeros(num_codebooks, codebook_size), dist_reduce_fx="sum"
        )

    def update(self, indices: torch.Tensor, valid: torch.Tensor) -> None:
        """indices (B, T, K), valid (B, T)."""
        self.counts += code_counts(indices, self.codebook_size, valid)

    def compute(self) -> CodebookStats:
        """``usage`` and ``perplexity`` of the counts (read them by name)."""
        return codebook_stats(self.counts)


def count_codes(
    encode: Encoder,
    batches: Iterable[MotionBatch],
    num_codebooks: int,
    codebook_size: int,
    max_batches: int | None = None,
) -> torch.Tensor:
    """How often each code is picked (K, V) over the valid steps of ``batches`` (the first
    ``max_batches``; None: all), encoded with ``encode`` (e.g. ``VQStage.encode``)."""
    usage = CodebookUsage(num_codebooks, codebook_size)
    for batch in islice(batches, max_batches):
        indices, valid = encode(batch)
        usage.update(indices.cpu(), valid.cpu())
    return usage.counts.clone()
