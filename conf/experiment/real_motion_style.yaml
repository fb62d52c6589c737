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
  # unguided, as its figures were measured (benchmarks/RESULTS.md, "Action x style"; the
  # content and style guidance: sampling.guidance, sampling.guidance_style)
  evaluation:
    sampling:
      guidance: 1.0
  samples:
    sampling:
      guidance: 1.0
