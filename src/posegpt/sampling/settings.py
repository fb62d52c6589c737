"""The sampling settings: one frozen type that every path drawing from the prior takes.

``sample.py``, ``eval.py``, the demo and the prior's in-training scoring all read them
from a ``sampling:`` block (``conf/sampling/default.yaml``) through
:meth:`SamplingSettings.from_config`, the one place that checks them; the samplers
(:func:`posegpt.sampling.sample_indices` and what calls it) take the checked object.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import torch

from posegpt.errors import ConfigError

# the ``precision`` setting -> the dtype of the KV-cached steps (None: the model's own)
PRECISIONS = {"32": None, "bf16": torch.bfloat16}


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


@dataclass(frozen=True)
class SamplingSettings:
    """How indices are drawn from the prior's logits.

    Attributes:
        temperature: > 0; divides the logits (lower: safer, less varied motion).
        top_k: keep the k most likely codes (None: all).
        top_p: keep the smallest set of codes whose probability reaches p, in (0, 1]
            (None: no nucleus cut).
        guidance: classifier-free guidance on the action, >= 0 (1: off; other values
            need a prior trained with ``model.prior.cond_dropout > 0``).
        guidance_style: classifier-free guidance on the style, on its own, >= 0 (1: off;
            other values need a prior trained with a style and
            ``model.prior.style_dropout > 0``).
        guidance_style_steps: guide the style on the first N latent steps of each grid
            only (a prefix's steps count), the conditioned logits alone after them: the
            style is set where the motion starts and the prior carries it on, without the
            push of strong guidance on every step (guidance in a limited interval,
            Kynkaenniemi et al. 2024, "Applying Guidance in a Limited Interval Improves
            Sample and Distribution Quality in Diffusion Models"); None: every step.
        guidance_rescale: in [0, 1]: how far guided logits are brought back to the spread
            (standard deviation over the codes) of the conditioned ones, which strong
            guidance inflates (rescaled classifier-free guidance, Lin et al. 2024,
            "Common Diffusion Noise Schedules and Sample Steps are Flawed"); 0: off.
        precision: of the KV-cached decoding steps: "32" (the model's own) or "bf16"
            (faster on CPUs with AVX512-BF16; the logits move slightly, so a seed's draws
            differ). Hydra reads ``precision=32`` as an int: it is taken as "32".
        use_cache: decode with the KV cache (False recomputes every position at every
            step: the reference cost the cache removes; the same draws).
    """

    temperature: float = 1.0
    top_k: int | None = None
    top_p: float | None = None
    guidance: float = 1.0
    guidance_style: float = 1.0
    guidance_style_steps: int | None = None
    guidance_rescale: float = 0.0
    precision: str = "32"
    use_cache: bool = True

    def __post_init__(self) -> None:
        """Refuse settings that cannot sample, naming the key."""
        object.__setattr__(self, "precision", str(self.precision))
        if not (_is_number(self.temperature) and self.temperature > 0):
            raise ConfigError(f"temperature must be positive, got {self.temperature!r}")
        k = self.top_k
        if k is not None and (isinstance(k, bool) or not isinstance(k, int) or k < 1):
            raise ConfigError(f"top_k must be at least 1 (or null for all), got {k!r}")
        p = self.top_p
        if p is not None and not (_is_number(p) and 0 < p <= 1):
            raise ConfigError(f"top_p must be in (0, 1] (or null), got {p!r}")
        for key in ("guidance", "guidance_style"):
            value = getattr(self, key)
            if not (_is_number(value) and value >= 0):
                raise ConfigError(f"{key} must be non-negative, got {value!r}")
        n = self.guidance_style_steps
        if n is not None and (isinstance(n, bool) or not isinstance(n, int) or n < 1):
            raise ConfigError(
                f"guidance_style_steps must be at least 1 (or null for every step), got {n!r}"
            )
        r = self.guidance_rescale
        if not (_is_number(r) and 0 <= r <= 1):
            raise ConfigError(f"guidance_rescale must be in [0, 1], got {r!r}")
        if self.precision not in PRECISIONS:
            raise ConfigError(
                f"precision must be one of {', '.join(PRECISIONS)}, got {self.precision!r}"
            )
        if not isinstance(self.use_cache, bool):
            raise ConfigError(f"use_cache must be true or false, got {self.use_cache!r}")

    @classmethod
    def from_config(
        cls, config: Mapping[str, Any] | None, key: str = "sampling"
    ) -> SamplingSettings:
        """The settings of a ``sampling:`` block (None: the defaults), its keys missing
        there taking their defaults; unknown keys and bad values are refused, naming
        ``<key>.<name>``."""
        values = dict(config or {})
        unknown = sorted(set(values) - set(SAMPLING_KEYS))
        if unknown:
            raise ConfigError(
                f"{key}: unknown key(s) {', '.join(map(str, unknown))}; the sampling keys are "
                f"{', '.join(SAMPLING_KEYS)}"
            )
        try:
            return cls(**values)
        except ConfigError as err:
            raise ConfigError(f"{key}.{err}") from None

    @property
    def guided(self) -> bool:
        """Whether classifier-free guidance mixes the null action's logits in."""
        return self.guidance != 1.0

    @property
    def style_guided(self) -> bool:
        """Whether classifier-free guidance mixes the null style's logits in."""
        return self.guidance_style != 1.0

    @property
    def guidance_rows(self) -> int:
        """How many copies of the batch a guided draw decodes: the conditioned rows, then
        the null-action rows (with action guidance), then the null-style rows (with
        style guidance)."""
        return 1 + int(self.guided) + int(self.style_guided)

    @property
    def dtype(self) -> torch.dtype | None:
        """The dtype of the cached decoding steps (None: the model's own)."""
        return PRECISIONS[self.precision]


# the keys of a ``sampling:`` block, in the order of the type's fields
SAMPLING_KEYS = tuple(f.name for f in fields(SamplingSettings))
DEFAULT_SAMPLING = SamplingSettings()
