"""Transformer building blocks of the motion auto-encoder and the GPT prior.

Pre-LayerNorm layers with scaled-dot-product attention (torch SDPA), whose width
(heads x head_dim) is independent of the model width, and key-padding masks. A causal
block also decodes incrementally with a :class:`KVCache`: each call feeds only the new
positions, whose keys and values are written into buffers allocated once. The CPU
speed-ups (cheaper dropout masks, fused single-position steps) are opt-in conversions
of these modules: :mod:`posegpt.models.fast_cpu`.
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


class LayerCache:
    """Keys and values of one attention layer, (B, heads, max_len, head_dim) each.

    Allocated on the first write (in ``dtype``, None: the keys' own, on their device) and
    filled in place afterwards, so incremental decoding allocates nothing per step.
    """

    def __init__(self, max_len: int, dtype: torch.dtype | None = None) -> None:
        self.max_len = max_len
        self.dtype = dtype
        self.length = 0
        self.keys: torch.Tensor | None = None
        self.values: torch.Tensor | None = None

    def update(self, k: torch.Tensor, v: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Append keys and values (B, heads, t, head_dim); return all stored so far."""
        start, end = self.length, self.length + k.shape[2]
        if end > self.max_len:
            raise ValueError(f"KV cache: {end} positions exceed its {self.max_len}")
        if self.keys is None:
            shape = (k.shape[0], k.shape[1], self.max_len, k.shape[3])
            self.keys = k.new_empty(shape, dtype=self.dtype or k.dtype)
            self.values = v.new_empty(shape, dtype=self.dtype or v.dtype)
        self.keys[:, :, start:end] = k
        self.values[:, :, start:end] = v
        self.length = end
        return self.keys[:, :, :end], self.values[:, :, :end]


class KVCache:
    """The :class:`LayerCache` of every layer of a causal :class:`TransformerBlock`.

    ``dtype``: the precision of the stored keys and values, None for the model's own; a
    block converted by :func:`posegpt.models.fast_cpu.fast_decoding` also runs its
    single-position steps in it (bfloat16 is faster on the CPU).
    """

    def __init__(self, num_layers: int, max_len: int, dtype: torch.dtype | None = None) -> None:
        self.layers = [LayerCache(max_len, dtype) for _ in range(num_layers)]
        self.max_len = max_len
        self.dtype = dtype

    @property
    def length(self) -> int:
        """Positions already stored (the next call starts at this position)."""
        return self.layers[0].length if self.layers else 0


class Attention(nn.Module):
    """Scaled dot-product attention (torch SDPA) with dropout ``p`` on the attention
    weights in training; no parameters."""

    def __init__(self, p: float) -> None:
        super().__init__()
        self.p = p

    def forward(
        self,
        q: torch.Tensor,
        k: torch.Tensor,
        v: torch.Tensor,
        mask: torch.Tensor | None,
        is_causal: bool = False,
    ) -> torch.Tensor:
        """q (B, heads, T, head_dim), k and v (B, heads, S, head_dim) -> (B, heads, T, head_dim)."""
        p = self.p if self.training else 0.0
        return F.scaled_dot_product_attention(
            q, k, v, attn_mask=mask, dropout_p=p, is_causal=is_causal
        )


class SelfAttention(nn.Module):
    """Multi-head self-attention with its own head count and head dimension."""

    def __init__(self, width: int, heads: int, head_dim: int, dropout: float) -> None:
        super().__init__()
        self.heads, self.head_dim = heads, head_dim
        self.qkv = nn.Linear(width, 3 * heads * head_dim)
        self.proj = nn.Linear(heads * head_dim, width)
        self.attend = Attention(dropout)
        self.resid_drop = nn.Dropout(dropout)

    def forward(
        self,
        x: torch.Tensor,
        mask: torch.Tensor | None,
        is_causal: bool = False,
        cache: LayerCache | None = None,
    ) -> torch.Tensor:
        """x (B, T, width); mask as from :func:`attention_mask`, or is_causal without one.

        With a cache, x holds only the new positions and attends everything stored before.
        """
        b, t, _ = x.shape
        q, k, v = self.qkv(x).view(b, t, 3, self.heads, self.head_dim).permute(2, 0, 3, 1, 4)
        if cache is not None:  # its keys may be stored in another precision (bfloat16)
            k, v = (stored.to(q.dtype) for stored in cache.update(k, v))
        out = self.attend(q, k, v, mask, is_causal)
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
        self,
        x: torch.Tensor,
        mask: torch.Tensor | None,
        is_causal: bool = False,
        cache: LayerCache | None = None,
    ) -> torch.Tensor:
        """One residual attention + feed-forward update of x (B, T, width)."""
        x = x + self.attn(self.ln1(x), mask, is_causal, cache)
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

    def new_cache(self, max_len: int, dtype: torch.dtype | None = None) -> KVCache:
        """An empty KV cache for incremental decoding of up to ``max_len`` positions, its
        keys and values stored in ``dtype`` (None: the model's)."""
        if not self.causal:
            raise ValueError("TransformerBlock: only a causal block decodes incrementally")
        return KVCache(len(self.layers), max_len, dtype)

    def forward(
        self, x: torch.Tensor, valid: torch.Tensor | None, cache: KVCache | None = None
    ) -> torch.Tensor:
        """x (B, T, width), valid (B, T) or None -> (B, T, width).

        With a cache (from :meth:`new_cache`), x holds the T positions that follow the
        ``cache.length`` already decoded; they are appended to the cache. Nothing is padded
        then (valid must be None): causal attention over right-padded sequences never lets
        a valid position see a padded one.
        """
        if not self.layers:
            return x
        if cache is not None:
            if valid is not None:
                raise ValueError("TransformerBlock: a cached call takes no padding mask")
            # new positions attend everything before them; a first chunk is plainly causal
            start, t = cache.length, x.shape[1]
            mask, is_causal = None, t > 1 and start == 0
            if t > 1 and start > 0:
                mask = torch.ones(t, start + t, dtype=torch.bool, device=x.device).tril(start)
            for layer, layer_cache in zip(self.layers, cache.layers, strict=True):
                x = layer(x, mask, is_causal, layer_cache)
            return x
        padded = valid is not None and not bool(valid.all())
        is_causal = self.causal and not padded  # SDPA builds the causal mask itself
        mask = None if is_causal else attention_mask(valid, x.shape[1], self.causal, x.device)
        for layer in self.layers:
            x = layer(x, mask, is_causal)
        return x
