"""Turning logits into indices: temperature, top-k, top-p (nucleus), guidance, seeded draws."""

from __future__ import annotations

import torch

from posegpt.errors import ConfigError

# sampling's ``precision`` setting -> the dtype of the KV-cached steps (None: the model's)
PRECISIONS = {"32": None, "bf16": torch.bfloat16}


def decoding_dtype(precision: str | int) -> torch.dtype | None:
    """The dtype of the cached decoding steps for sampling's ``precision`` setting ('32',
    or Hydra's int 32: None, the model's own; 'bf16': bfloat16); refuses anything else."""
    if str(precision) not in PRECISIONS:
        raise ConfigError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")
    return PRECISIONS[str(precision)]


def check_settings(
    temperature: float,
    top_k: int | None,
    top_p: float | None,
    guidance: float,
    precision: str = "32",
) -> None:
    """Refuse settings that cannot sample, naming the key."""
    if not temperature > 0:
        raise ConfigError(f"temperature must be positive, got {temperature}")
    if top_k is not None and top_k < 1:
        raise ConfigError(f"top_k must be at least 1 (or null for all), got {top_k}")
    if top_p is not None and not 0 < top_p <= 1:
        raise ConfigError(f"top_p must be in (0, 1] (or null), got {top_p}")
    if not guidance >= 0:
        raise ConfigError(f"guidance must be non-negative, got {guidance}")
    decoding_dtype(precision)


def filter_logits(
    logits: torch.Tensor,
    temperature: float = 1.0,
    top_k: int | None = None,
    top_p: float | None = None,
) -> torch.Tensor:
    """Logits (..., V) divided by the temperature, with -inf outside the top_k largest and
    outside the smallest set whose probability reaches top_p (the most likely is always kept)."""
    if temperature != 1.0:
        logits = logits / temperature
    if top_k is not None and top_k < logits.shape[-1]:
        kth = torch.topk(logits, top_k, dim=-1).values[..., -1:]
        logits = logits.masked_fill(logits < kth, float("-inf"))
    if top_p is not None and top_p < 1:
        sorted_logits, order = torch.sort(logits, dim=-1, descending=True)
        probs = sorted_logits.softmax(-1)
        # drop a token when the more likely ones before it already reach top_p
        drop_sorted = (probs.cumsum(-1) - probs) >= top_p
        drop = drop_sorted.scatter(-1, order, drop_sorted)
        logits = logits.masked_fill(drop, float("-inf"))
    return logits


class Picker:
    """Draws indices from logits with the sampling settings and a seeded generator.

    With guidance != 1 the batch holds the conditioned rows first and the same rows with
    the null action second; their logits are mixed as
    ``null + guidance * (conditioned - null)`` (classifier-free guidance), one index is
    drawn per pair and given to both rows.
    """

    def __init__(
        self,
        temperature: float = 1.0,
        top_k: int | None = None,
        top_p: float | None = None,
        guidance: float = 1.0,
        generator: torch.Generator | None = None,
    ) -> None:
        check_settings(temperature, top_k, top_p, guidance)
        self.temperature, self.top_k, self.top_p = temperature, top_k, top_p
        self.guided = guidance != 1.0
        self.guidance = guidance
        self.generator = generator

    def __call__(self, logits: torch.Tensor) -> torch.Tensor:
        """Logits (B, ..., V) -> indices (B, ...)."""
        if self.guided:
            cond, null = logits.chunk(2)
            logits = null + self.guidance * (cond - null)
        logits = filter_logits(logits, self.temperature, self.top_k, self.top_p)
        idx = draw(logits.softmax(-1), self.generator)
        return torch.cat([idx, idx]) if self.guided else idx


def draw(probs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
    """One index per row of probs (..., V), by inverting the cumulative distribution at a
    uniform draw (one random number per row, where torch.multinomial draws V)."""
    cdf = probs.cumsum(-1)
    u = torch.rand(
        (*probs.shape[:-1], 1), generator=generator, device=probs.device, dtype=probs.dtype
    )
    # right=True: a zero-probability index (a flat step of the cdf) is never chosen
    idx = torch.searchsorted(cdf, u * cdf[..., -1:], right=True)
    return idx.clamp_(max=probs.shape[-1] - 1).squeeze(-1)
