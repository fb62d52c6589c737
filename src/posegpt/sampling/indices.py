"""Sampling index grids from the GPT prior, with a KV cache (or, for comparison, without).

The prior's transformer is converted by :func:`posegpt.models.fast_cpu.fast_decoding` on
the first call (in place; the same parameters and outputs), so each cached step runs the
fused single-position path, in the precision of the settings' ``precision``.
"""

from __future__ import annotations

import torch

from posegpt.errors import ConfigError
from posegpt.models.fast_cpu import fast_decoding
from posegpt.models.gpt import MotionGPT
from posegpt.sampling.logits import Picker
from posegpt.sampling.settings import DEFAULT_SAMPLING, SamplingSettings
from posegpt.utils.modes import evaluating
from posegpt.utils.precision import bf16_emulated, warn_bf16_fallback


@torch.inference_mode()
def sample_indices(
    gpt: MotionGPT,
    steps: int,
    action: torch.Tensor | None = None,
    length: torch.Tensor | None = None,
    prefix: torch.Tensor | None = None,
    *,
    batch: int | None = None,
    sampling: SamplingSettings = DEFAULT_SAMPLING,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """Index grids (B, steps, K) drawn step by step (in eval mode, whatever gpt's mode).

    action: (B,) labels or (B, C) multi-hot; length: (B,) target lengths in frames;
    prefix: (B, P, K) known first steps, kept as they are (P <= steps); batch: B when
    nothing else gives it. sampling: temperature, top_k, top_p shape each draw; guidance
    != 1 mixes the conditioned and null-action logits (needs a prior trained with
    cond_dropout > 0), guidance_style != 1 the null-style logits (a prior with a style
    and style_dropout > 0; on the first guidance_style_steps steps when set);
    use_cache=False recomputes every position at every step (the
    reference cost the KV cache removes; same results); precision 'bf16' runs the cached
    steps' layers and KV cache in bfloat16 (faster on CPUs with AVX512-BF16 at large
    batches, slower at batch 1; figures: benchmarks/RESULTS.md; float32, with a warning,
    on a CPU that only emulates bfloat16: see :mod:`posegpt.utils.precision`).
    generator makes the draws reproducible. An enclosing autocast is switched off.
    """
    given = [t for t in (action, length, prefix) if t is not None]
    b = given[0].shape[0] if given else batch
    if b is None:
        raise ConfigError("sample_indices: give action, length, prefix or batch")
    if steps > gpt.max_steps:
        raise ConfigError(
            f"sample_indices: {steps} steps exceed model.prior.max_steps={gpt.max_steps}"
        )
    if sampling.guided and gpt.cond_dropout == 0:
        raise ConfigError(
            "guidance needs a prior trained with model.prior.cond_dropout > 0 (its null "
            "action is untrained otherwise)"
        )
    if sampling.style_guided and not gpt.num_styles:
        raise ConfigError(
            "sampling.guidance_style needs a prior conditioned on a style (data.style_from); "
            "this one has none"
        )
    if sampling.style_guided and gpt.style_dropout == 0:
        raise ConfigError(
            "sampling.guidance_style needs a prior trained with model.prior.style_dropout > 0 "
            "(its null style is untrained otherwise)"
        )
    pick = Picker(sampling, generator)
    fast_decoding(gpt)
    dtype = sampling.dtype
    device = gpt.start.device
    if dtype == torch.bfloat16 and bf16_emulated(device):
        warn_bf16_fallback(f"precision={sampling.precision}")
        dtype = None
    # autocast off (a validation step under bf16-mixed samples too): precision decides
    with evaluating(gpt), torch.autocast(device.type, enabled=False):
        cond = gpt.condition(action, length, b)
        drop = torch.ones(b, dtype=torch.bool, device=device)
        if sampling.guided:
            cond = torch.cat([cond, gpt.condition(action, length, b, drop)])
        if sampling.style_guided:
            cond = torch.cat([cond, gpt.condition(action, length, b, drop_style=drop)])
        rows = cond.shape[0]
        grid = torch.empty(rows, steps, gpt.num_codebooks, dtype=torch.long, device=device)
        known = 0
        if prefix is not None:
            known = prefix.shape[1]
            if known > steps:
                raise ConfigError(f"sample_indices: a prefix of {known} steps exceeds {steps}")
            grid[:, :known] = prefix.repeat(rows // b, 1, 1)
        cache = gpt.new_cache(steps, dtype) if sampling.use_cache else None
        for t in range(known, steps):
            pick.step = t
            grid[:, t] = gpt.next_indices(grid[:, :t], cond, cache, pick)
    return grid[:b]
