# @package _global_
# The motion auto-encoder with product quantization (PoseGPT's first stage).
stage:
  name: vq
  monitor: val/mpjpe_mm
  mode: min
  module:
    _target_: posegpt.stages.vq.VQStage
    net: ${model.vq}
    # the optimizer and schedule (as conf/stage/classifier.yaml's), from the model size's
    # budget (model.vq_optim); e.g. stage.module.optim.lr=3e-4
    optim:
      lr: ${model.vq_optim.lr}
      betas: [0.9, 0.999]
      weight_decay: 0.0
      warmup_steps: ${model.vq_optim.warmup_steps}
      schedule: ${model.vq_optim.schedule}
    loss:
      rot_weight: 1.0
      trans_weight: 1.0
      joint_weight: 1.0
      vertex_weight: 1.0  # used with smpl_model
      joint_frame_fraction: 0.15
      rot_space: rotmat
      # squared | euclidean: the error of translation, joints and vertices (euclidean keeps
      # pulling centimetre errors down where the squared error's gradient fades)
      position_loss: squared
      # > 0: also the squared error of every joint's frame-to-frame displacement (all
      # valid frames), against jitter of the decoded frames, which makes feet skate
      # (the model size's vq_loss sets it: 2 for tiny, off for the papers' recipes)
      velocity_weight: ${oc.select:model.vq_loss.velocity_weight,0.0}
      # > 0: also the squared decoded displacement of the ankles and toes where the real
      # ones are planted (moving slower than contact_speed m/s): feet that stay put
      # (benchmarks/RESULTS.md, "VQ decoder and contact loss"; tiny: 150)
      contact_weight: ${oc.select:model.vq_loss.contact_weight,0.0}
      contact_speed: 0.2
    # an SMPL .npz model file (e.g. SMPL_NEUTRAL.npz) adds the vertex loss
    smpl_model: null
    vertex_stride: 1
data:
  batch_size: ${model.vq_optim.batch_size}
  seq_len: ${model.vq_optim.seq_len}
trainer:
  max_epochs: ${model.vq_optim.max_epochs}
  gradient_clip_val: 1.0
callbacks:
  reconstruction_videos:
    _target_: posegpt.viz.callbacks.ReconstructionVideos
    every_n_epochs: 20
    num_samples: 2
