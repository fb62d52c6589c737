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
  # transformer (PoseGPT's mirrored decoder, a linear read-out per frame) or conv
  # (nearest-neighbour upsampling and dilated residual 1D convolutions: T2M-GPT, MoMask)
  decoder: transformer
  conv_width: 512
  conv_depth: 3
  conv_dilation_growth: 3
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
    bypass: false  # true: no quantization (a diagnostic bound)
vq_optim:
  seq_len: 64
  lr: 5.0e-5
  warmup_steps: 0
  schedule: constant
  batch_size: 64
  max_epochs: 1000
# The reference README's generator command: 8 layers, 4 heads, width 256 (its default
# gpt_nembd, so heads of 64) with minGPT's 4x feed-forward, dropout 0.2 on embeddings,
# attention and residuals, a 512-step block, class and length conditioning added at every
# step by concatenation (embed_every_step 1, concat_emb 1), independent heads without bias
# (autoreg_pq is left at 0), 64-frame crops; its train_gpt.py defaults: Adam, lr 1e-5,
# batch 32.
prior:
  _target_: posegpt.models.gpt.MotionGPT
  width: 256
  num_layers: 8
  heads: 4
  head_dim: 64
  ff_dim: 1024
  dropout: 0.2
  max_steps: 512
  max_frames: 1023
  conditioning: concat
  head: independent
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
  lr: 1.0e-5
  betas: [0.9, 0.999]
  weight_decay: 0.0
  warmup_steps: 0
  schedule: constant
  batch_size: 32
  max_epochs: 1000
  token_copies: 8
  video_every_n_epochs: 50
