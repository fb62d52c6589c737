# The supplement's sizes, literally. The classifier is the Action2Motion evaluator
# architecture (GRU 72 -> 128 x 2 -> 30 -> C), as the supplement uses for every dataset.
classifier:
  _target_: posegpt.models.classifier.ActionClassifier
  input_dim: 72
  hidden_dim: 128
  num_layers: 2
  feature_dim: 30
  hidden_init: randn
# E: 3 blocks x 4 layers, width 512, attention 5 heads of dim 32, feed-forward 512,
# dropout 0.1, x2 downsampling after the first block; D mirrors E. Adam, lr 5e-5.
# (The supplement does not give the codebook size: 512 codes per codebook here.)
vq:
  _target_: posegpt.models.vq.MotionVQ
  width: 512
  num_blocks: 3
  layers_per_block: 4
  heads: 5
  head_dim: 32
  ff_dim: 512
  dropout: 0.1
  downsample: 2
  causal: false
  causal_decoder: false
  trajectory: position  # or velocity (integrated ground-plane displacement)
  # transformer (PoseGPT's mirrored decoder, a linear read-out per frame) or conv
  # (nearest-neighbour upsampling and dilated residual 1D convolutions: T2M-GPT, MoMask)
  decoder: transformer
  conv_width: 512
  conv_depth: 3
  conv_dilation_growth: 3
  latent_dim: 256
  quantizer:
    num_codebooks: 2
    codebook_size: 512
    beta: 0.25
    update: ema
    decay: 0.99
    init_from_data: true
    reset_dead: true
    dead_threshold: 0.03
    bypass: false  # true: no quantization (a diagnostic bound)
vq_optim:
  seq_len: 64
  lr: 5.0e-5
  warmup_steps: 0
  schedule: constant
  batch_size: 64
  max_epochs: 1000
# G: 8 layers, attention 4 heads of dim 256, input width 256, dropout 0.2, learned 1-D
# positions, action and length embeddings concatenated with the input (the supplement's
# best strategy), the auto-regressive head over the K indices; Adam, lr 5e-5, default
# betas. (Not in the supplement: the feed-forward width, 4 x 256 as in minGPT, batch 32.)
prior:
  _target_: posegpt.models.gpt.MotionGPT
  width: 256
  num_layers: 8
  heads: 4
  head_dim: 256
  ff_dim: 1024
  dropout: 0.2
  max_steps: 512
  max_frames: 1024
  conditioning: concat
  head: autoregressive
  action_cond: true
  length_cond: true
  cond_dropout: 0.0
  # with a style (data.style_from): condition on it (false: the ablation without), and
  # replace it by the null style with this probability in training (guidance_style, "any
  # style" at sampling)
  style_cond: true
  style_dropout: 0.1
prior_optim:
  seq_len: 64
  lr: 5.0e-5
  betas: [0.9, 0.999]
  weight_decay: 0.0
  warmup_steps: 0
  schedule: constant
  batch_size: 32
  max_epochs: 1000
  token_copies: 8
  video_every_n_epochs: 50
