# The public reference code's README recipe. Its evaluator is the same Action2Motion GRU.
# (The classifier architecture is fixed by the evaluation protocol.)
classifier:
  _target_: posegpt.models.classifier.ActionClassifier
  input_dim: 72
  hidden_dim: 128
  num_layers: 2
  feature_dim: 30
  hidden_init: randn
# The reference code's README recipe: width 384, 6 layers, 4 heads (minGPT blocks, so
# a 4x feed-forward), K = 2 codebooks splitting 512 codes (256 each) over a 256-d
# latent, x2 downsampling before the layers, no dropout (its commands pass --dropout 0),
# batch 64, lr 5e-5.
vq:
  _target_: posegpt.models.vq.MotionVQ
  width: 384
  num_blocks: 2
  layers_per_block: [0, 6]
  heads: 4
  head_dim: 96
  ff_dim: 1536
  dropout: 0.0
  downsample: 2
  causal: false
  causal_decoder: false
  trajectory: position  # or velocity (integrated ground-plane displacement)
  latent_dim: 256
  quantizer:
    num_codebooks: 2
    codebook_size: 256
    beta: 0.25
    update: ema
    decay: 0.99
    init_from_data: true
    reset_dead: true
    dead_threshold: 0.03
vq_optim:
  seq_len: 64
  lr: 5.0e-5
  warmup_steps: 0
  schedule: constant
  batch_size: 64
  max_epochs: 1000
