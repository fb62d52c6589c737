"""Prediction heads of the GPT prior for the K product-quantization indices of a step.

- :class:`IndependentHeads`: one linear classifier per codebook, all reading the same
  hidden state (the K indices of a step are predicted independently).
- :class:`AutoregressiveHead` (the supplement's): index 0 comes from the standard head;
  index k > 0 from a linear layer over the concatenation of the embeddings of indices
  0..k-1 (the GPT's input embedding) and the standard logits of codebooks k..K-1.
  K-1 extra linear layers, run in parallel with teacher forcing in training and one
  after the other at sampling, so index k is conditioned on indices 0..k-1 both times.
- :class:`FlattenedHead` (the naive baseline): the K indices are laid out along time,
  and position p of that K times longer sequence predicts the index of codebook p mod K.

The standard classifiers have no bias (as in the reference code); every head maps to
logits (..., K, codebook_size).
"""

from __future__ import annotations

import torch
from torch import nn


class IndependentHeads(nn.Module):
    """K linear classifiers over one hidden state (one matmul for all of them)."""

    autoregressive = False

    def __init__(self, width: int, num_codebooks: int, codebook_size: int) -> None:
        super().__init__()
        self.num_codebooks, self.codebook_size = num_codebooks, codebook_size
        self.proj = nn.Linear(width, num_codebooks * codebook_size, bias=False)

    def base(self, h: torch.Tensor) -> torch.Tensor:
        """The standard logits (..., K, V) of hidden states (..., width)."""
        return self.proj(h).unflatten(-1, (self.num_codebooks, self.codebook_size))

    def forward(self, h: torch.Tensor, target_emb: torch.Tensor) -> torch.Tensor:
        """Logits (B, T, K, V) of hidden states (B, T, width); target_emb is unused."""
        return self.base(h)

    def codebook_logits(self, base: torch.Tensor, prev_emb: torch.Tensor, k: int) -> torch.Tensor:
        """Logits (..., V) of codebook k (at sampling, after indices 0..k-1)."""
        return base[..., k, :]


class AutoregressiveHead(IndependentHeads):
    """The standard heads plus K-1 linear layers that condition index k on indices 0..k-1.

    Args:
        emb_dim: width of one index's input embedding (the GPT's width / K).
    """

    autoregressive = True

    def __init__(self, width: int, num_codebooks: int, codebook_size: int, emb_dim: int) -> None:
        super().__init__(width, num_codebooks, codebook_size)
        self.emb_dim = emb_dim
        self.extra = nn.ModuleList(
            nn.Linear(k * emb_dim + (num_codebooks - k) * codebook_size, codebook_size)
            for k in range(1, num_codebooks)
        )

    @torch.no_grad()
    def reset_extra(self, std: float = 0.02) -> None:
        """Start as the independent heads: layer k copies the standard logits of codebook
        k (an identity block), reads the embeddings with small random weights, and
        ignores the other codebooks' logits until training says otherwise."""
        v = self.codebook_size
        for k, layer in enumerate(self.extra, start=1):
            layer.weight.zero_()
            layer.weight[:, : k * self.emb_dim].normal_(0.0, std)
            first = k * self.emb_dim
            layer.weight[:, first : first + v].copy_(torch.eye(v))
            layer.bias.zero_()

    def codebook_logits(self, base: torch.Tensor, prev_emb: torch.Tensor, k: int) -> torch.Tensor:
        """Logits (..., V) of codebook k from the standard logits (..., K, V) and the
        embeddings (..., k, emb_dim) of indices 0..k-1."""
        if k == 0:
            return base[..., 0, :]
        inputs = torch.cat([prev_emb[..., :k, :].flatten(-2), base[..., k:, :].flatten(-2)], -1)
        return self.extra[k - 1](inputs)

    def forward(self, h: torch.Tensor, target_emb: torch.Tensor) -> torch.Tensor:
        """Teacher-forced logits (B, T, K, V): hidden states (B, T, width) and the input
        embeddings (B, T, K, emb_dim) of the true indices of each step."""
        base = self.base(h)
        return torch.stack(
            [self.codebook_logits(base, target_emb, k) for k in range(self.num_codebooks)], -2
        )


class FlattenedHead(nn.Module):
    """Classifier k reads the positions of codebook k in the flattened sequence."""

    def __init__(self, width: int, num_codebooks: int, codebook_size: int) -> None:
        super().__init__()
        self.num_codebooks, self.codebook_size = num_codebooks, codebook_size
        self.weight = nn.Parameter(torch.empty(num_codebooks, codebook_size, width))
        nn.init.normal_(self.weight, 0.0, 0.02)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        """Hidden states (B, T, K, width), one per flattened position -> logits (B, T, K, V)."""
        return torch.einsum("btkw,kvw->btkv", h, self.weight)

    def codebook_logits(self, h: torch.Tensor, k: int) -> torch.Tensor:
        """Logits (B, V) of codebook k from the hidden state (B, width) of its position."""
        return h @ self.weight[k].T
