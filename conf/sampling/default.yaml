# How indices are drawn from the prior (posegpt.sampling.settings.SamplingSettings): the
# `sampling:` block of sample.py and eval.py, and of the prior stage's in-training scoring
# and sample videos (stage.module.sampling). For example
#   python sample.py ckpt=<prior ckpt> sampling.temperature=0.8 sampling.top_k=50
#   python eval.py ckpt=<prior ckpt> evaluator=... sampling.top_p=0.95
# temperature > 0: lower gives safer, less varied motion.
temperature: 1.0
# Keep the top_k most likely codes (null: all).
top_k: null
# Keep the smallest set of codes whose probability reaches top_p, in (0, 1] (null: no cut).
top_p: null
# Classifier-free guidance (1 = off; needs a prior trained with model.prior.cond_dropout > 0).
guidance: 1.0
# Classifier-free guidance on the style, on its own (1 = off; a prior trained with a style,
# data.style_from, and model.prior.style_dropout > 0).
guidance_style: 1.0
# Guide the style on the first N latent steps only (the conditioned logits after them; a
# prefix's steps count); null: every step.
guidance_style_steps: null
# With guidance: how far (0 to 1) the guided logits are brought back to the spread of the
# conditioned ones, which strong guidance inflates (rescaled guidance; 0: off).
guidance_rescale: 0.0
# Precision of the KV-cached decoding steps: "32" (the model's own) | bf16 (faster on CPUs
# with AVX512-BF16; the logits move slightly, so a seed's draws differ).
precision: "32"
# false: recompute every position at every step (the cost the KV cache removes; the same draws).
use_cache: true
