"""Dropout that is cheap on the CPU, and the attention that uses it in training.

torch's CPU dropout draws one Bernoulli number per element from the Mersenne Twister,
which made dropout the largest cost after the matrix products in the prior's training
step (figures: benchmarks/RESULTS.md). Here each 64-bit draw gives four
16-bit uniform numbers, and an element is kept when its number reaches
``round(p * 65536)``: the mask is as random, and cheaper to draw. The probability is
thereby rounded to a multiple of 1 / 65536 (0.2 becomes 0.199997) and the kept elements
are scaled by the inverse of the rounded keep probability, so the expectation is exact.
Off the CPU, torch's own dropout is used (its GPU generator is already fast).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

LEVELS = 1 << 16


def keep_mask(
    shape: torch.Size | tuple[int, ...],
    p: float,
    device: torch.device | None = None,
    generator: torch.Generator | None = None,
) -> tuple[torch.Tensor, float]:
    """A boolean mask of ``shape``, each element kept with probability about 1 - p,
    and the scale ``1 / P(kept)`` that keeps the expectation (see the module docstring)."""
    numel = math.prod(shape)
    draws = torch.empty(-(-numel // 4), dtype=torch.int64, device=device)
    draws.random_(-(1 << 63), None, generator=generator)
    uniform = draws.view(torch.int16)[:numel].view(shape)  # uniform over [-2^15, 2^15)
    dropped = min(round(p * LEVELS), LEVELS - 1)  # p < 1: something is kept
    return uniform >= dropped - LEVELS // 2, LEVELS / (LEVELS - dropped)


def dropout(x: torch.Tensor, p: float, training: bool = True) -> torch.Tensor:
    """``F.dropout(x, p, training)``, with the cheap mask on the CPU."""
    if not training or p == 0.0:
        return x
    if x.device.type != "cpu":
        return F.dropout(x, p, training)
    if p == 1.0:
        return x * 0.0
    keep, scale = keep_mask(x.shape, p, x.device)
    return torch.where(keep, x, 0.0).mul_(scale)


class Dropout(nn.Dropout):
    """``nn.Dropout`` (same argument, no state) with the cheap CPU mask of :func:`dropout`."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return dropout(x, self.p, self.training)


def attention(
    q: torch.Tensor,
    k: torch.Tensor,
    v: torch.Tensor,
    mask: torch.Tensor | None = None,
    is_causal: bool = False,
    dropout_p: float = 0.0,
) -> torch.Tensor:
    """``F.scaled_dot_product_attention`` with the same arguments, its dropout on the
    attention weights drawn by :func:`dropout`.

    SDPA applies attention dropout only through its unfused path on the CPU, which this
    is; without dropout, or off the CPU, SDPA itself runs.
    """
    if dropout_p == 0.0 or q.device.type != "cpu":
        return F.scaled_dot_product_attention(
            q, k, v, attn_mask=mask, dropout_p=dropout_p, is_causal=is_causal
        )
    scores = (q @ k.transpose(-2, -1)).mul_(q.shape[-1] ** -0.5)
    if is_causal:
        mask = torch.ones(q.shape[-2], k.shape[-2], dtype=torch.bool, device=q.device).tril()
    if mask is not None:
        scores = scores.masked_fill(~mask, float("-inf"))
    return dropout(scores.softmax(-1), dropout_p) @ v
