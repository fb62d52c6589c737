"""Opt-in speed-ups of the transformer of :mod:`posegpt.models.transformer`, for the CPU.

Two conversions, each in place and keeping every parameter, the state dict and the
outputs (up to the randomness of dropout):

- :func:`cheap_dropout` (training; the stages apply it): cheaper dropout masks.
  torch's CPU dropout draws one Bernoulli number per element from the Mersenne Twister,
  which made dropout the largest cost after the matrix products in the prior's training
  step. Here each 64-bit draw gives four 16-bit uniform numbers, and an element is kept
  when its number reaches ``round(p * 65536)``: the mask is as random. The probability is
  thereby rounded to a multiple of 1 / 65536 (0.2 becomes 0.199997) and the kept elements
  are scaled by the inverse of the rounded keep probability, so the expectation is exact.
  Off the CPU, torch's own dropout runs (its GPU generator is already fast).
- :func:`fast_decoding` (sampling; :func:`posegpt.sampling.sample_indices` applies it):
  a causal block decodes one new position with fewer and fused operations
  (:class:`DecodingBlock`), its linear maps multiplying by weights packed once by oneDNN
  (:class:`DecodingLinear`), in the precision of the KV cache (bfloat16 is faster on CPUs
  with AVX512-BF16).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import nn

from posegpt.models.transformer import Attention, KVCache, LayerCache, TransformerBlock

LEVELS = 1 << 16

# Up to this many float32 rows, the plain product (MKL's) is faster than oneDNN's packed
# one on the CPU: a oneDNN call's fixed cost outweighs so small a product.
MKL_ROWS = 8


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


class CheapDropout(nn.Dropout):
    """``nn.Dropout`` (same argument, no state) with the cheap CPU mask of :func:`dropout`."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return dropout(x, self.p, self.training)


class CheapDropoutAttention(Attention):
    """:class:`Attention` whose dropout on the attention weights is :func:`dropout`'s.

    SDPA applies attention dropout only through its unfused path on the CPU, which this
    is; without dropout (in eval mode too), or off the CPU, SDPA itself runs.
    """

    def forward(
        self,
        q: torch.Tensor,
        k: torch.Tensor,
        v: torch.Tensor,
        mask: torch.Tensor | None,
        is_causal: bool = False,
    ) -> torch.Tensor:
        if not self.training or self.p == 0.0 or q.device.type != "cpu":
            return super().forward(q, k, v, mask, is_causal)
        scores = (q @ k.transpose(-2, -1)).mul_(q.shape[-1] ** -0.5)
        if is_causal:
            mask = torch.ones(q.shape[-2], k.shape[-2], dtype=torch.bool, device=q.device).tril()
        if mask is not None:
            scores = scores.masked_fill(~mask, float("-inf"))
        return dropout(scores.softmax(-1), self.p) @ v


def cheap_dropout(model: nn.Module) -> nn.Module:
    """Give every ``nn.Dropout`` and :class:`Attention` of ``model`` the cheap CPU mask
    (in place; a bare module is replaced); returns the model."""
    return _replace(model, _cheap_dropout_of)


def _cheap_dropout_of(module: nn.Module) -> nn.Module | None:
    if type(module) is nn.Dropout:
        return CheapDropout(module.p).train(module.training)
    if type(module) is Attention:
        return CheapDropoutAttention(module.p).train(module.training)
    return None


class DecodingLinear(nn.Linear):
    """nn.Linear (the same parameters, the same state dict) that is faster at incremental
    decoding; made by :meth:`from_linear`.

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

    @classmethod
    def from_linear(cls, linear: nn.Linear) -> DecodingLinear:
        """A DecodingLinear holding ``linear``'s own parameters (shared, not copied)."""
        fast = cls(
            linear.in_features, linear.out_features, bias=linear.bias is not None, device="meta"
        )
        fast.weight, fast.bias = linear.weight, linear.bias
        return fast.train(linear.training)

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


def layer_norm(norm: nn.LayerNorm, x: torch.Tensor) -> torch.Tensor:
    """``norm(x)`` in x's dtype: the CPU kernel takes float32 parameters with a bfloat16
    input, the CUDA one wants them in the input's dtype (cast here, off the CPU only)."""
    weight, bias = norm.weight, norm.bias
    if weight is not None and x.dtype != weight.dtype and x.device.type != "cpu":
        weight, bias = weight.to(x.dtype), None if bias is None else bias.to(x.dtype)
    return F.layer_norm(x, norm.normalized_shape, weight, bias, norm.eps)  # no module call


class DecodingBlock(TransformerBlock):
    """A causal :class:`TransformerBlock` (holding ``block``'s layers, their linear maps
    made :class:`DecodingLinear`) whose cached call on one new position, in eval mode with
    autograd off, runs :meth:`step`; every other call is the block's own."""

    def __init__(self, block: TransformerBlock) -> None:
        nn.Module.__init__(self)  # the layers are block's, not new ones
        if not block.causal:
            raise ValueError("DecodingBlock: only a causal block decodes incrementally")
        self.causal = True
        self.layers = _replace(block.layers, _decoding_linear_of)
        self.train(block.training)

    def forward(
        self, x: torch.Tensor, valid: torch.Tensor | None, cache: KVCache | None = None
    ) -> torch.Tensor:
        one_step = cache is not None and valid is None and x.shape[1] == 1 and len(self.layers)
        if one_step and not self.training and not torch.is_grad_enabled():
            h = x[:, 0] if cache.dtype is None else x[:, 0].to(cache.dtype)
            for layer, layer_cache in zip(self.layers, cache.layers, strict=True):
                h = self.step(layer, h, layer_cache)
            return h.to(x.dtype)[:, None]
        return super().forward(x, valid, cache)

    @staticmethod
    def step(layer: nn.Module, x: torch.Tensor, cache: LayerCache) -> torch.Tensor:
        """The update of one new position x (B, width) by a :class:`TransformerLayer`, as
        its forward computes it in eval mode, with fewer and fused operations, in x's
        dtype (the cache's: keys, values and the attention over them are in it too)."""
        attn, b = layer.attn, x.shape[0]
        h = attn.qkv.step(layer_norm(layer.ln1, x))
        q, k, v = h.view(b, 3, attn.heads, 1, attn.head_dim).unbind(1)
        keys, values = cache.update(k, v)
        out = F.scaled_dot_product_attention(q, keys, values).view(b, -1)
        x = attn.proj.step(out, residual=x)
        up, down = layer.ff[0], layer.ff[2]
        return down.step(up.step(layer_norm(layer.ln2, x), gelu=True), residual=x)


def fast_decoding(model: nn.Module) -> nn.Module:
    """Make every causal :class:`TransformerBlock` of ``model`` a :class:`DecodingBlock`
    (in place; a bare block is replaced; already converted ones are kept); returns the
    model."""
    return _replace(model, _decoding_block_of)


def _decoding_block_of(module: nn.Module) -> nn.Module | None:
    if type(module) is TransformerBlock and module.causal:
        return DecodingBlock(module)
    return None


def _decoding_linear_of(module: nn.Module) -> nn.Module | None:
    return DecodingLinear.from_linear(module) if type(module) is nn.Linear else None


def _replace(model: nn.Module, convert: Callable[[nn.Module], nn.Module | None]) -> nn.Module:
    """``model`` with every module that ``convert`` maps to a replacement replaced (the
    replacement's own children are not visited)."""
    replacement = convert(model)
    if replacement is not None:
        return replacement
    for name, child in model.named_children():
        setattr(model, name, _replace(child, convert))
    return model
