# CPU-sized models for tests and the quickstart. The classifier is the evaluator
# architecture at every size (its size is fixed by the protocol).
classifier:
  _target_: posegpt.models.classifier.ActionClassifier
  input_dim: 72
  hidden_dim: 128
  num_layers: 2
  feature_dim: 30
  hidden_init: randn
vq:
  _target_: posegpt.models.vq.MotionVQ
  width: 128
  num_blocks: 3
  layers_per_block: 1
  heads: 4
  head_dim: 32
  ff_dim: 256
  dropout: 0.0
  downsample: 2
  causal: false
  causal_decoder: false
  # velocity (integrated ground-plane displacement), position, or heading (velocity's with
  # the heading taken out of the codes, HumanML3D's root representation); velocity with the
  # conv decoder: decoded motion with the real clips' jitter (benchmarks/RESULTS.md, "VQ
  # decoder and contact loss")
  trajectory: velocity
  # conv (nearest-neighbour upsampling and dilated residual 1D convolutions: T2M-GPT,
  # MoMask) or transformer (PoseGPT's mirrored decoder, a linear read-out per frame;
  # model=paper and model=official keep it, as the papers' recipes)
  decoder: conv
  conv_width: 256
  conv_depth: 3
  conv_dilation_growth: 3
  latent_dim: 64
  quantizer:
    num_codebooks: 2
    codebook_size: 64
    beta: 0.25
    update: ema
    decay: 0.95
    init_from_data: true
    reset_dead: true
    dead_threshold: 0.03
    bypass: false  # true: no quantization (a diagnostic bound)
# The VQ stage's motion-quality losses at this size (stage.module.loss.*; the paper and
# official recipes have none): benchmarks/RESULTS.md, "VQ decoder and contact loss".
vq_loss:
  velocity_weight: 2.0
  contact_weight: 150.0
vq_optim:
  seq_len: 64
  lr: 1.0e-3
  warmup_steps: 100
  schedule: cosine
  batch_size: 32
  max_epochs: 52
# The GPT prior: K, V come from the VQ checkpoint, the number of actions from the data.
prior:
  _target_: posegpt.models.gpt.MotionGPT
  width: 128
  num_layers: 4
  heads: 4
  head_dim: 32
  ff_dim: 512
  dropout: 0.1
  max_steps: 128
  max_frames: 256
  conditioning: concat
  head: autoregressive
  action_cond: true
  length_cond: true
  cond_dropout: 0.1
  # with a style (data.style_from): condition on it (false: the ablation without), and
  # replace it by the null style with this probability in training (guidance_style, "any
  # style" at sampling)
  style_cond: true
  style_dropout: 0.1
prior_optim:
  seq_len: 64
  lr: 1.0e-3
  betas: [0.9, 0.95]
  weight_decay: 0.05
  warmup_steps: 100
  schedule: cosine
  batch_size: 32
  max_epochs: 100
  token_copies: 8
  video_every_n_epochs: 50
