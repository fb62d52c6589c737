"""Turning logits into indices: temperature, top-k, top-p (nucleus), guidance, seeded draws."""

from __future__ import annotations

import torch

from posegpt.sampling.settings import DEFAULT_SAMPLING, SamplingSettings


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
    drawn per pair and given to both rows. With guidance_style != 1 the rows with the null
    style come last, mixed the same way; with both, each condition is guided on its own
    (compositional guidance, Liu et al. 2022):
    ``conditioned + (guidance - 1) (conditioned - null action) + (guidance_style - 1)
    (conditioned - null style)`` (the style's term only on the first
    ``guidance_style_steps`` latent steps, :attr:`step`, when that is set);
    ``guidance_rescale`` then brings the mix back towards the
    conditioned logits' spread (:func:`rescaled`).
    """

    def __init__(
        self,
        sampling: SamplingSettings = DEFAULT_SAMPLING,
        generator: torch.Generator | None = None,
    ) -> None:
        self.sampling, self.generator = sampling, generator
        # the latent step being drawn (set by the sampling loop): style guidance stops
        # after sampling.guidance_style_steps of them
        self.step = 0

    def __call__(self, logits: torch.Tensor) -> torch.Tensor:
        """Logits (B, ..., V) -> indices (B, ...)."""
        s = self.sampling
        rows = s.guidance_rows
        if rows > 1:
            cond, *nulls = logits.chunk(rows)
            limit = s.guidance_style_steps
            style = s.guidance_style if limit is None or self.step < limit else 1.0
            scales = [g for g, on in ((s.guidance, s.guided), (style, s.style_guided)) if on]
            if len(nulls) == 1:
                logits = nulls[0] + scales[0] * (cond - nulls[0])
            else:
                logits = cond + sum(
                    (g - 1) * (cond - null) for g, null in zip(scales, nulls, strict=True)
                )
            if s.guidance_rescale > 0:
                logits = rescaled(logits, cond, s.guidance_rescale)
        logits = filter_logits(logits, s.temperature, s.top_k, s.top_p)
        idx = draw(logits.softmax(-1), self.generator)
        return idx.repeat(rows, *([1] * (idx.ndim - 1))) if rows > 1 else idx


def rescaled(guided: torch.Tensor, cond: torch.Tensor, amount: float) -> torch.Tensor:
    """Guided logits brought ``amount`` of the way back to the spread of the conditioned
    ones (their standard deviation over the codes; a shift of a row's logits changes
    nothing, its scale is its temperature): rescaled classifier-free guidance (Lin et al.
    2024), which keeps strong guidance from sharpening every draw."""
    ratio = cond.std(-1, keepdim=True) / guided.std(-1, keepdim=True).clamp_min(1e-12)
    return amount * guided * ratio + (1 - amount) * guided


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
