"""Transformer building blocks of the motion auto-encoder and the GPT prior.

Pre-LayerNorm layers with scaled-dot-product attention (torch SDPA), whose width
(heads x head_dim) is independent of the model width, and key-padding masks. A causal
block also decodes incrementally with a :class:`KVCache`: each call feeds only the new
positions, whose keys and values are written into buffers allocated once.
"""

from __future__ import annotations

import torch
from torch import nn

from posegpt.models.dropout import Dropout, attention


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


class DecodingLinear(nn.Linear):
    """nn.Linear (same parameters, same state dict) that is faster at incremental decoding.

    With autograd off, on the CPU in float32, it multiplies by copies of its weight made
    once (and again whenever the weight changes): packed by oneDNN for several input rows
    (one decoding step of a batch), which saves re-packing the weight at every call, about
    1.3x faster than MKL at 32 rows; transposed to (in, out) for a single row (batch 1),
    where MKL's product is about 1.4x faster than with the (out, in) layout. Anywhere else
    (training, GPU, other dtypes) it is nn.Linear.

    The copies are dropped by a new version of the weight (an in-place change or a load),
    by a change of mode (``train()`` / ``eval()``) and by a forward with autograd on: the
    fused Adam kernel changes the weight without bumping its version, so the version alone
    would keep serving the weight of before the first training step.
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._key: tuple[int, int] | None = None
        self._kn: torch.Tensor | None = None
        self._packed: torch.Tensor | None = None

    def _prepare(self, key: tuple[int, int]) -> None:
        w = self.weight.detach()
        self._kn = w.t().contiguous()
        self._packed = None
        if torch.backends.mkldnn.is_available():
            try:
                self._packed = torch.ops.mkldnn._reorder_linear_weight(w, 32)
            except (RuntimeError, AttributeError):  # a build without these oneDNN ops
                self._packed = None
        self._key = key

    def _drop_copies(self) -> None:
        self._key = self._kn = self._packed = None

    def train(self, mode: bool = True) -> DecodingLinear:
        if mode != self.training:
            self._drop_copies()
        return super().train(mode)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        w = self.weight
        if torch.is_grad_enabled():  # training: an optimizer step may follow
            self._drop_copies()
            return super().forward(x)
        if w.device.type != "cpu" or x.dtype != torch.float32 or w.dtype != torch.float32:
            return super().forward(x)
        key = (w.data_ptr(), w._version)
        if self._key != key:
            self._prepare(key)
        rows = x.reshape(-1, x.shape[-1])
        if rows.shape[0] > 1 and self._packed is not None:
            out = torch.ops.mkldnn._linear_pointwise(rows, self._packed, self.bias, "none", [], "")
        elif self.bias is None:
            out = torch.mm(rows, self._kn)
        else:
            out = torch.addmm(self.bias, rows, self._kn)
        return out.view(*x.shape[:-1], out.shape[-1])


class LayerCache:
    """Keys and values of one attention layer, (B, heads, max_len, head_dim) each.

    Allocated on the first write (with the dtype and device of the keys) and filled in
    place afterwards, so incremental decoding allocates nothing per step.
    """

    def __init__(self, max_len: int) -> None:
        self.max_len = max_len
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
            self.keys = k.new_empty(shape)
            self.values = v.new_empty(shape)
        self.keys[:, :, start:end] = k
        self.values[:, :, start:end] = v
        self.length = end
        return self.keys[:, :, :end], self.values[:, :, :end]


class KVCache:
    """The :class:`LayerCache` of every layer of a causal :class:`TransformerBlock`."""

    def __init__(self, num_layers: int, max_len: int) -> None:
        self.layers = [LayerCache(max_len) for _ in range(num_layers)]
        self.max_len = max_len

    @property
    def length(self) -> int:
        """Positions already stored (the next call starts at this position)."""
        return self.layers[0].length if self.layers else 0


class SelfAttention(nn.Module):
    """Multi-head self-attention with its own head count and head dimension."""

    def __init__(
        self,
        width: int,
        heads: int,
        head_dim: int,
        dropout: float,
        linear: type[nn.Linear] = nn.Linear,
    ) -> None:
        super().__init__()
        self.heads, self.head_dim = heads, head_dim
        self.qkv = linear(width, 3 * heads * head_dim)
        self.proj = linear(heads * head_dim, width)
        self.dropout = dropout
        self.resid_drop = Dropout(dropout)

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
        if cache is not None:
            k, v = cache.update(k, v)
        out = attention(q, k, v, mask, is_causal, self.dropout if self.training else 0.0)
        return self.resid_drop(self.proj(out.transpose(1, 2).reshape(b, t, -1)))


class TransformerLayer(nn.Module):
    """Pre-LN residual layer: attention then a GELU feed-forward network."""

    def __init__(
        self,
        width: int,
        heads: int,
        head_dim: int,
        ff_dim: int,
        dropout: float,
        linear: type[nn.Linear] = nn.Linear,
    ) -> None:
        super().__init__()
        self.ln1 = nn.LayerNorm(width)
        self.attn = SelfAttention(width, heads, head_dim, dropout, linear)
        self.ln2 = nn.LayerNorm(width)
        self.ff = nn.Sequential(
            linear(width, ff_dim), nn.GELU(), linear(ff_dim, width), Dropout(dropout)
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
    """A stack of layers that share one attention mask.

    ``linear`` builds the layers' linear maps (:class:`DecodingLinear` for a decoder).
    """

    def __init__(
        self,
        num_layers: int,
        width: int,
        heads: int,
        head_dim: int,
        ff_dim: int,
        dropout: float,
        causal: bool,
        linear: type[nn.Linear] = nn.Linear,
    ) -> None:
        super().__init__()
        self.causal = causal
        self.layers = nn.ModuleList(
            TransformerLayer(width, heads, head_dim, ff_dim, dropout, linear)
            for _ in range(num_layers)
        )

    def new_cache(self, max_len: int) -> KVCache:
        """An empty KV cache for incremental decoding of up to ``max_len`` positions."""
        if not self.causal:
            raise ValueError("TransformerBlock: only a causal block decodes incrementally")
        return KVCache(len(self.layers), max_len)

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
            return self._forward_cached(x, cache)
        padded = valid is not None and not bool(valid.all())
        is_causal = self.causal and not padded  # SDPA builds the causal mask itself
        mask = None if is_causal else attention_mask(valid, x.shape[1], self.causal, x.device)
        for layer in self.layers:
            x = layer(x, mask, is_causal)
        return x

    def _forward_cached(self, x: torch.Tensor, cache: KVCache) -> torch.Tensor:
        start, t = cache.length, x.shape[1]
        # one new position attends everything before it; a first chunk is plainly causal
        mask, is_causal = None, t > 1 and start == 0
        if t > 1 and start > 0:
            mask = torch.ones(t, start + t, dtype=torch.bool, device=x.device).tril(start)
        for layer, layer_cache in zip(self.layers, cache.layers, strict=True):
            x = layer(x, mask, is_causal, layer_cache)
        return x
