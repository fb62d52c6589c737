"""Generation with the GPT prior: index grids with a KV cache, and motions decoded by the VQ.

:func:`sample_indices` draws (B, steps, K) grids with :class:`SamplingSettings`
(temperature, top-k, top-p, guidance, precision, cache) and a seeded generator;
:func:`generate` turns actions, lengths and optional observed frames into motions of
exactly the requested lengths.
"""

from posegpt.sampling.indices import sample_indices
from posegpt.sampling.logits import Picker, draw, filter_logits
from posegpt.sampling.motion import Generated, generate, latent_steps
from posegpt.sampling.settings import SAMPLING_KEYS, SamplingSettings

__all__ = [
    "SAMPLING_KEYS",
    "Generated",
    "Picker",
    "SamplingSettings",
    "draw",
    "filter_logits",
    "generate",
    "latent_steps",
    "sample_indices",
]
