"""Generation with the GPT prior: index grids with a KV cache, and motions decoded by the VQ.

:func:`sample_indices` draws (B, steps, K) grids (temperature, top-k, top-p, guidance,
seeded); :func:`generate` turns actions, lengths and optional observed frames into
motions of exactly the requested lengths.
"""

from posegpt.sampling.indices import sample_indices
from posegpt.sampling.logits import Picker, check_settings, draw, filter_logits
from posegpt.sampling.motion import Generated, generate, latent_steps

__all__ = [
    "Generated",
    "Picker",
    "check_settings",
    "draw",
    "filter_logits",
    "generate",
    "latent_steps",
    "sample_indices",
]
