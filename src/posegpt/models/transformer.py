"""Transformer building blocks of the motion auto-encoder and the GPT prior.

Pre-LayerNorm layers with scaled-dot-product attention (torch SDPA), whose width
(heads x head_dim) is independent of the model width, and key-padding masks. A causal
block also decodes incrementally with a :class:`KVCache`: each call feeds only the new
positions, whose keys and values are written into buffers allocated once.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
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


# Up to this many float32 rows, the plain product (MKL's) is faster than oneDNN's packed
# one on the CPU: a oneDNN call's fixed cost outweighs so small a product.
MKL_ROWS = 8


class DecodingLinear(nn.Linear):
    """nn.Linear (same parameters, same state dict) that is faster at incremental decoding.

    :meth:`step` multiplies, with autograd off, by a copy of the weight made once (and
    again whenever the weight changes) in the dtype of its input, packed by oneDNN for the
    number of input rows (one decoding step of a batch): re-packing the weight at every
    call is saved, the GELU of a feed-forward layer and the residual sum that follow the
    product are fused into it, and a bfloat16 input is multiplied by bfloat16 weights
    (half the memory traffic, twice the arithmetic rate of CPUs with AVX512-BF16).
    ``forward`` is nn.Linear's, everywhere (training, and the full forward of evaluation).
    A float32 step of at most ``MKL_ROWS`` rows (a batch of up to 8, 4 with guidance) is
    the plain product instead, then the activation and the sum: cheaper than the oneDNN
    call there.

    The copy is dropped by a new version of the weight (an in-place change or a load), by a
    change of mode (``train()`` / ``eval()``) and by a forward with autograd on: the fused
    Adam kernel changes the weight without bumping its version, so the version alone would
    keep serving the weight of before the first training step. Off the CPU, or in a build
    without these oneDNN operators, :meth:`step` is the plain product, activation and sum
    (with the weight cast to the input's dtype at every call).
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._key: tuple | None = None
        self._packed: torch.Tensor | None = None
        self._bias: torch.Tensor | None = None

    def _drop_copies(self) -> None:
        self._key = self._packed = self._bias = None

    def train(self, mode: bool = True) -> DecodingLinear:
        if mode != self.training:
            self._drop_copies()
        return super().train(mode)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if torch.is_grad_enabled():  # training: an optimizer step may follow
            self._drop_copies()
        return super().forward(x)

    def _packed_weight(self, dtype: torch.dtype, rows: int) -> torch.Tensor | None:
        """The weight in ``dtype`` packed by oneDNN for ``rows`` input rows, or None where
        oneDNN cannot multiply in that dtype (checked once, on one row of zeros)."""
        w, b = self.weight, self.bias
        key = (w.data_ptr(), w._version, None if b is None else (b.data_ptr(), b._version))
        key += (dtype, rows)
        if self._key != key:
            self._drop_copies()
            try:
                packed = torch.ops.mkldnn._reorder_linear_weight(w.detach().to(dtype), rows)
                bias = None if b is None else b.detach().to(dtype)
                probe = w.new_zeros(1, w.shape[1], dtype=dtype)
                torch.ops.mkldnn._linear_pointwise(probe, packed, bias, "none", [], "")
                self._packed, self._bias = packed, bias
            except (RuntimeError, AttributeError):  # a build or CPU without these oneDNN ops
                self._packed = self._bias = None
            self._key = key
        return self._packed

    @torch.no_grad()
    def step(
        self, x: torch.Tensor, gelu: bool = False, residual: torch.Tensor | None = None
    ) -> torch.Tensor:
        """``residual + act(x @ W.T + b)`` for rows x (N, in); act is the exact GELU when
        ``gelu``, else the identity. The result has x's dtype (float32 or bfloat16)."""
        fused = x.device.type == "cpu" and torch.backends.mkldnn.is_available()
        if x.dtype == torch.float32 and x.shape[0] <= MKL_ROWS:
            fused = False
        packed = self._packed_weight(x.dtype, x.shape[0]) if fused else None
        if packed is None:
            out = F.linear(
                x, self.weight.to(x.dtype), None if self.bias is None else self.bias.to(x.dtype)
            )
            out = F.gelu(out) if gelu else out
            return out if residual is None else out.add_(residual)
        if residual is not None and not gelu:
            return torch.ops.mkldnn._linear_pointwise.binary(x, residual, packed, self._bias, "add")
        out = torch.ops.mkldnn._linear_pointwise(
            x, packed, self._bias, "gelu" if gelu else "none", [], "none" if gelu else ""
        )
        return out if residual is None else out + residual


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

    ``dtype``: the precision of single-position steps (:meth:`TransformerLayer.step`: the
    residual stream, layer norms, products, and the stored keys and values with the
    attention over them), None for the model's own; bfloat16 is faster on the CPU.
    """

    def __init__(self, num_layers: int, max_len: int, dtype: torch.dtype | None = None) -> None:
        self.layers = [LayerCache(max_len, dtype) for _ in range(num_layers)]
        self.max_len = max_len
        self.dtype = dtype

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
        if cache is not None:  # its keys may be stored in another precision (bfloat16 steps)
            k, v = (stored.to(q.dtype) for stored in cache.update(k, v))
        out = attention(q, k, v, mask, is_causal, self.dropout if self.training else 0.0)
        return self.resid_drop(self.proj(out.transpose(1, 2).reshape(b, t, -1)))

    def step(self, h: torch.Tensor, cache: LayerCache, residual: torch.Tensor) -> torch.Tensor:
        """``residual`` plus the attention output of one new position, in eval mode with
        :class:`DecodingLinear` maps: h (B, width) normalised input, in the step's dtype,
        which is the cache's (keys, values and the attention are in it too)."""
        b = h.shape[0]
        q, k, v = self.qkv.step(h).view(b, 3, self.heads, 1, self.head_dim).unbind(1)
        keys, values = cache.update(k, v)
        out = F.scaled_dot_product_attention(q, keys, values).view(b, -1)
        return self.proj.step(out, residual=residual)


def layer_norm(norm: nn.LayerNorm, x: torch.Tensor) -> torch.Tensor:
    """``norm(x)`` in x's dtype: the CPU kernel takes float32 parameters with a bfloat16
    input, the CUDA one wants them in the input's dtype (cast here, off the CPU only)."""
    if norm.weight is None or x.dtype == norm.weight.dtype or x.device.type == "cpu":
        return norm(x)
    return F.layer_norm(
        x,
        norm.normalized_shape,
        norm.weight.to(x.dtype),
        None if norm.bias is None else norm.bias.to(x.dtype),
        norm.eps,
    )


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

    def step(self, x: torch.Tensor, cache: LayerCache) -> torch.Tensor:
        """The update of one new position x (B, width), as :meth:`forward` computes it in
        eval mode, with fewer and fused operations, in x's dtype."""
        x = self.attn.step(layer_norm(self.ln1, x), cache, residual=x)
        return self.ff[2].step(self.ff[0].step(layer_norm(self.ln2, x), gelu=True), residual=x)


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

    def new_cache(self, max_len: int, dtype: torch.dtype | None = None) -> KVCache:
        """An empty KV cache for incremental decoding of up to ``max_len`` positions, whose
        single-position steps run in ``dtype`` (None: the model's)."""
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
            return self._forward_cached(x, cache)
        padded = valid is not None and not bool(valid.all())
        is_causal = self.causal and not padded  # SDPA builds the causal mask itself
        mask = None if is_causal else attention_mask(valid, x.shape[1], self.causal, x.device)
        for layer in self.layers:
            x = layer(x, mask, is_causal)
        return x

    def _forward_cached(self, x: torch.Tensor, cache: KVCache) -> torch.Tensor:
        start, t = cache.length, x.shape[1]
        fast = not self.training and not torch.is_grad_enabled()
        if t == 1 and fast and isinstance(self.layers[0].ff[0], DecodingLinear):
            h = x[:, 0] if cache.dtype is None else x[:, 0].to(cache.dtype)
            for layer, layer_cache in zip(self.layers, cache.layers, strict=True):
                h = layer.step(h, layer_cache)
            return h.to(x.dtype)[:, None]
        # one new position attends everything before it; a first chunk is plainly causal
        mask, is_causal = None, t > 1 and start == 0
        if t > 1 and start > 0:
            mask = torch.ones(t, start + t, dtype=torch.bool, device=x.device).tril(start)
        for layer, layer_cache in zip(self.layers, cache.layers, strict=True):
            x = layer(x, mask, is_causal, layer_cache)
        return x
