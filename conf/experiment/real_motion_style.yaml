# @package _global_
# The real-motion run with the style as a second condition ("walk, elderly"): every stage
# on Bandai-Namco Dataset-2 (its 7 styles: active, elderly, exhausted, feminine, masculine,
# normal, youthful), the classifier of the contents (the evaluator), a classifier of the
# styles (the style evaluator, pipeline.style_classifier), the VQ, and a prior conditioned
# on content and style; the protocol adds style accuracy, FID per style and the
# (content, style) cells (benchmarks/RESULTS.md, "Action x style"):
#   python train.py experiment=real_motion_style
#   python sample.py ckpt=<run>/prior/checkpoints/<best>.ckpt action=walk style=elderly
defaults:
  - real_motion
  - _self_
run_name: real_motion_style
data:
  style_from: style
pipeline:
  style_classifier:
    test: true
    data:
      target: style
      seq_len: ${model.prior_optim.seq_len}
    trainer:
      max_epochs: 20
  # the content's guidance of real_motion (1.25); guidance on the style, when asked for
  # (sampling.guidance_style), on the first 8 latent steps only: chosen on the validation
  # split at guidance_style 3, where guiding every step degrades the motion
  # (benchmarks/RESULTS.md, "Action x style")
  evaluation:
    sampling:
      guidance_style_steps: 8
  samples:
    sampling:
      guidance_style_steps: 8
