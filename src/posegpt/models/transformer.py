"""Transformer building blocks of the motion auto-encoder.

Pre-LayerNorm layers with scaled-dot-product attention (torch SDPA), whose width
(heads x head_dim) is independent of the model width, and key-padding masks.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def attention_mask(
    valid: torch.Tensor | None, length: int, causal: bool, device: torch.device
) -> torch.Tensor | None:
    """Boolean SDPA mask (B or 1, 1, T, T), True where a query may attend a key.

    None when no frame is padded and attention is not causal (SDPA's fused kernels then
    apply; a causal layer without padding uses ``is_causal`` instead, see TransformerBlock).
    """
    if valid is not None and bool(valid.all()):
        valid = None
    if valid is None and not causal:
        return None
    mask = torch.ones(1, 1, length, length, dtype=torch.bool, device=device)
    if causal:
        mask = mask.tril()
    if valid is not None:
        mask = mask & valid[:, None, None, :]
        # a padded query attending nothing would give NaN: let it attend itself
        mask = mask | torch.eye(length, dtype=torch.bool, device=device)
    return mask


class SelfAttention(nn.Module):
    """Multi-head self-attention with its own head count and head dimension."""

    def __init__(self, width: int, heads: int, head_dim: int, dropout: float) -> None:
        super().__init__()
        self.heads, self.head_dim = heads, head_dim
        self.qkv = nn.Linear(width, 3 * heads * head_dim)
        self.proj = nn.Linear(heads * head_dim, width)
        self.dropout = dropout
        self.resid_drop = nn.Dropout(dropout)

    def forward(
        self, x: torch.Tensor, mask: torch.Tensor | None, is_causal: bool = False
    ) -> torch.Tensor:
        """x (B, T, width); mask as from :func:`attention_mask`, or is_causal without one."""
        b, t, _ = x.shape
        q, k, v = self.qkv(x).view(b, t, 3, self.heads, self.head_dim).permute(2, 0, 3, 1, 4)
        out = F.scaled_dot_product_attention(
            q,
            k,
            v,
            attn_mask=mask,
            dropout_p=self.dropout if self.training else 0.0,
            is_causal=is_causal,
        )
        return self.resid_drop(self.proj(out.transpose(1, 2).reshape(b, t, -1)))


class TransformerLayer(nn.Module):
    """Pre-LN residual layer: attention then a GELU feed-forward network."""

    def __init__(self, width: int, heads: int, head_dim: int, ff_dim: int, dropout: float) -> None:
        super().__init__()
        self.ln1 = nn.LayerNorm(width)
        self.attn = SelfAttention(width, heads, head_dim, dropout)
        self.ln2 = nn.LayerNorm(width)
        self.ff = nn.Sequential(
            nn.Linear(width, ff_dim), nn.GELU(), nn.Linear(ff_dim, width), nn.Dropout(dropout)
        )

    def forward(
        self, x: torch.Tensor, mask: torch.Tensor | None, is_causal: bool = False
    ) -> torch.Tensor:
        """One residual attention + feed-forward update of x (B, T, width)."""
        x = x + self.attn(self.ln1(x), mask, is_causal)
        return x + self.ff(self.ln2(x))


class TransformerBlock(nn.Module):
    """A stack of layers that share one attention mask."""

    def __init__(
        self,
        num_layers: int,
        width: int,
        heads: int,
        head_dim: int,
        ff_dim: int,
        dropout: float,
        causal: bool,
    ) -> None:
        super().__init__()
        self.causal = causal
        self.layers = nn.ModuleList(
            TransformerLayer(width, heads, head_dim, ff_dim, dropout) for _ in range(num_layers)
        )

    def forward(self, x: torch.Tensor, valid: torch.Tensor | None) -> torch.Tensor:
        """x (B, T, width), valid (B, T) or None -> (B, T, width)."""
        if not self.layers:
            return x
        padded = valid is not None and not bool(valid.all())
        is_causal = self.causal and not padded  # SDPA builds the causal mask itself
        mask = None if is_causal else attention_mask(valid, x.shape[1], self.causal, x.device)
        for layer in self.layers:
            x = layer(x, mask, is_causal)
        return x
