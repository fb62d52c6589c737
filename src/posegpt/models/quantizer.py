"""Product quantization: the latent of each step is split into K chunks, one codebook each.

Codebooks are updated by exponential moving averages with Laplace smoothing (or, with
``update='loss'``, learned through the codebook loss), initialised from the first batch of
encoder outputs, and dead codes are reset to recent encoder outputs. Padded positions
neither count nor update. Every statistic is a registered buffer, so checkpoints carry
it; under DDP the statistics are all-reduced and random choices are made on rank 0 and
broadcast, so every rank holds the same codebooks.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import torch
import torch.distributed as dist
import torch.nn.functional as F
from torch import nn

from posegpt.errors import ConfigError


def _distributed() -> bool:
    return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


def _all_reduce(x: torch.Tensor) -> torch.Tensor:
    if _distributed():
        dist.all_reduce(x)
    return x


def _broadcast(x: torch.Tensor) -> torch.Tensor:
    if _distributed():
        dist.broadcast(x, src=0)
    return x


@dataclass
class QuantizerOutput:
    """quantized (B, T, D) with straight-through gradients, indices (B, T, K), the loss
    (commitment, plus the codebook term when codebooks are learned by loss), and batch
    statistics: per-codebook code counts (K, V) over valid positions (summed over ranks in
    training, this rank's in evaluation), perplexity and usage."""

    quantized: torch.Tensor
    indices: torch.Tensor
    loss: torch.Tensor
    counts: torch.Tensor
    perplexity: torch.Tensor
    usage: torch.Tensor


def code_counts(
    indices: torch.Tensor, codebook_size: int, valid: torch.Tensor | None = None
) -> torch.Tensor:
    """How often each code is picked: indices (..., K), valid (...) marking the positions
    that count (None: all) -> float counts (K, V). The one code count of the quantizer's
    statistics, the usage metric and the dashboards."""
    picked = indices.reshape(-1, indices.shape[-1]) if valid is None else indices[valid.bool()]
    k = indices.shape[-1]
    offsets = torch.arange(k, device=indices.device) * codebook_size
    flat = (picked + offsets).flatten()
    return torch.bincount(flat, minlength=k * codebook_size).view(k, codebook_size).float()


def codebook_perplexity(counts: torch.Tensor) -> torch.Tensor:
    """exp(entropy) of each codebook's code distribution: counts (..., V) -> (...); it is V
    when every code is used equally, 1 when one code takes everything."""
    probs = counts / counts.sum(-1, keepdim=True).clamp(min=1)
    entropy = -(probs * probs.clamp(min=1e-12).log()).sum(-1)
    return entropy.exp()


class CodebookStats(NamedTuple):
    """Codebook statistics of code counts (K, V): ``usage``, the fraction of codes used,
    and ``perplexity``, exp(entropy) of the code distribution, per codebook (K,) or
    averaged over the codebooks. Read them by name; the quantizer, the usage metric and
    the dashboards return this one type."""

    usage: torch.Tensor
    perplexity: torch.Tensor


def codebook_stats(counts: torch.Tensor, per_codebook: bool = False) -> CodebookStats:
    """The :class:`CodebookStats` of code counts (K, V), averaged over the codebooks
    unless ``per_codebook``."""
    stats = CodebookStats(
        usage=(counts > 0).float().mean(-1), perplexity=codebook_perplexity(counts)
    )
    return stats if per_codebook else CodebookStats(*(s.mean() for s in stats))


class ProductQuantizer(nn.Module):
    """K codebooks of V codes of dimension dim / K.

    Args:
        dim: latent width D (divisible by num_codebooks).
        num_codebooks: K.
        codebook_size: V, codes per codebook.
        beta: commitment weight.
        update: 'ema' (moving averages with Laplace smoothing) or 'loss' (learned).
        decay: EMA decay of the codebook statistics and of the usage counts.
        eps: Laplace smoothing constant.
        init_from_data: set the codebooks from the first training batch's encoder outputs.
        reset_dead: replace codes whose usage EMA falls below ``dead_threshold``.
        dead_threshold: usage (moving average of per-step counts) under which a code is dead.
        bypass: a diagnostic: the latent passes on unquantized (a continuous auto-encoder
            of the same size, the bound of what quantization costs). Indices, statistics
            and codebook updates are as usual; there is no commitment term (a learned
            codebook keeps its own). Its indices do not decode what it was trained to
            decode, so a prior refuses it.
    """

    def __init__(
        self,
        dim: int,
        num_codebooks: int = 2,
        codebook_size: int = 512,
        beta: float = 0.25,
        update: str = "ema",
        decay: float = 0.99,
        eps: float = 1e-5,
        init_from_data: bool = True,
        reset_dead: bool = True,
        dead_threshold: float = 0.03,
        bypass: bool = False,
    ) -> None:
        super().__init__()
        if dim % num_codebooks:
            raise ConfigError(
                f"quantizer: latent dim {dim} is not divisible by num_codebooks={num_codebooks}"
            )
        if update not in ("ema", "loss"):
            raise ConfigError(f"quantizer.update must be 'ema' or 'loss', got {update!r}")
        self.dim, self.num_codebooks, self.codebook_size = dim, num_codebooks, codebook_size
        self.code_dim = dim // num_codebooks
        self.beta, self.update, self.decay, self.eps = beta, update, decay, eps
        self.init_from_data, self.reset_dead, self.dead_threshold = (
            init_from_data,
            reset_dead,
            dead_threshold,
        )
        self.bypass = bypass
        codebook = torch.randn(num_codebooks, codebook_size, self.code_dim)
        if update == "ema":
            self.register_buffer("codebook", codebook)
            self.register_buffer("ema_count", torch.ones(num_codebooks, codebook_size))
            self.register_buffer("ema_sum", codebook.clone())
        else:
            self.codebook = nn.Parameter(codebook)
        self.register_buffer("usage", torch.ones(num_codebooks, codebook_size))
        self.register_buffer("initialized", torch.tensor(not init_from_data))

    def _distances(self, chunks: torch.Tensor) -> torch.Tensor:
        """Squared distances (..., K, V) from chunks (..., K, d) to every code."""
        book = self.codebook.detach()
        return (
            chunks.pow(2).sum(-1, keepdim=True)
            - 2 * torch.einsum("...kd,kvd->...kv", chunks, book)
            + book.pow(2).sum(-1)
        )

    @torch.no_grad()
    def encode(self, latents: torch.Tensor, valid: torch.Tensor | None = None) -> torch.Tensor:
        """Indices (..., K) of the nearest codes to latents (..., D); positions where
        ``valid`` (...) is False get code 0, so indices never depend on padding. The one
        code search (of :meth:`forward` too), in float32 whatever the autocast context
        (bf16 distances lose near ties, so tokens would depend on the precision)."""
        with torch.autocast(latents.device.type, enabled=False):
            chunks = latents.float().unflatten(-1, (self.num_codebooks, self.code_dim))
            indices = self._distances(chunks).argmin(-1)
        return indices if valid is None else indices.masked_fill(~valid.bool()[..., None], 0)

    def decode(self, indices: torch.Tensor) -> torch.Tensor:
        """Latents (..., D) of indices (..., K): their codes, concatenated; indices outside
        [0, V) are an error. Gradients reach a codebook learned by loss."""
        if indices.numel() and (indices.min() < 0 or indices.max() >= self.codebook_size):
            raise ValueError(f"quantizer.decode: indices must be in [0, {self.codebook_size})")
        k = torch.arange(self.num_codebooks, device=indices.device)
        return self.codebook[k, indices].flatten(-2)

    def code_vectors(self) -> torch.Tensor:
        """A detached copy of the codebooks (K, V, D / K)."""
        return self.codebook.detach().clone()

    def dead_codes(self) -> torch.Tensor:
        """(K, V) True where a code's usage (moving average of its per-step counts) is
        under ``dead_threshold``: the codes a training step would reset."""
        return self.usage < self.dead_threshold

    def _sample_vectors(self, chunks: torch.Tensor, count: int) -> torch.Tensor:
        """(K, count, d) encoder outputs drawn with replacement on rank 0 and broadcast."""
        if chunks.shape[0]:
            idx = torch.randint(0, chunks.shape[0], (count,), device=chunks.device)
            picked = chunks[idx].transpose(0, 1).contiguous().float()
        else:  # nothing valid on this rank: rank 0's draw arrives by broadcast
            picked = torch.zeros(self.num_codebooks, count, self.code_dim, device=chunks.device)
        return _broadcast(picked)

    @torch.no_grad()
    def _initialize(self, chunks: torch.Tensor) -> None:
        codes = self._sample_vectors(chunks, self.codebook_size)
        self.codebook.data.copy_(codes)
        if self.update == "ema":
            self.ema_sum.copy_(codes)
            self.ema_count.fill_(1.0)
        self.usage.fill_(1.0)
        self.initialized.fill_(True)

    @torch.no_grad()
    def _update(self, chunks: torch.Tensor, flat_idx: torch.Tensor, counts: torch.Tensor) -> None:
        if self.update == "ema":
            onehot = F.one_hot(flat_idx, self.codebook_size).to(chunks.dtype)  # (N, K, V)
            sums = _all_reduce(torch.einsum("nkv,nkd->kvd", onehot, chunks).float())
            self.ema_count.mul_(self.decay).add_(counts, alpha=1 - self.decay)
            self.ema_sum.mul_(self.decay).add_(sums, alpha=1 - self.decay)
            total = self.ema_count.sum(-1, keepdim=True)
            smoothed = (self.ema_count + self.eps) / (total + self.codebook_size * self.eps) * total
            self.codebook.copy_(self.ema_sum / smoothed.unsqueeze(-1))
        self.usage.mul_(self.decay).add_(counts, alpha=1 - self.decay)
        if self.reset_dead:
            dead = self.dead_codes()
            if dead.any():
                fresh = self._sample_vectors(chunks, self.codebook_size)
                self.codebook.data[dead] = fresh[dead]
                if self.update == "ema":
                    self.ema_sum[dead] = fresh[dead]
                    self.ema_count[dead] = 1.0
                self.usage[dead] = 1.0

    def forward(self, z: torch.Tensor, valid: torch.Tensor | None = None) -> QuantizerOutput:
        """Quantize z (B, T, D); valid (B, T) marks the positions that count.

        Runs in float32 whatever the autocast context (fp16 sums of squares overflow and
        nearest-code search loses ties); ``quantized`` comes back in z's dtype.
        """
        with torch.autocast(z.device.type, enabled=False):
            out = self._quantize(z.float(), valid)
        out.quantized = out.quantized.to(z.dtype)
        return out

    def _quantize(self, z: torch.Tensor, valid: torch.Tensor | None) -> QuantizerOutput:
        b, t, _ = z.shape
        valid = (
            torch.ones(b, t, dtype=torch.bool, device=z.device) if valid is None else valid.bool()
        )
        chunks = z.view(b, t, self.num_codebooks, self.code_dim)
        valid_chunks = chunks[valid].detach()
        if self.training and not bool(self.initialized):
            self._initialize(valid_chunks)
        indices = self.encode(z, valid)
        counts = code_counts(indices, self.codebook_size, valid)
        if self.training:  # every rank takes every training step; evaluation may be uneven
            counts = _all_reduce(counts)
        codes = self.decode(indices).view_as(chunks)
        weight = valid[..., None, None].to(z.dtype)
        denom = weight.sum().clamp(min=1) * self.dim
        loss = z.new_zeros(())
        if not self.bypass:  # bypassed, the encoder output is not pulled to the codes
            loss = self.beta * ((chunks - codes.detach()).pow(2) * weight).sum() / denom
        if self.update == "loss":
            loss = loss + ((chunks.detach() - codes).pow(2) * weight).sum() / denom
        if self.training:
            self._update(valid_chunks, indices[valid], counts)
        quantized = z if self.bypass else (chunks + (codes - chunks).detach()).view(b, t, -1)
        stats = codebook_stats(counts)
        return QuantizerOutput(quantized, indices, loss, counts, stats.perplexity, stats.usage)
