# @package _global_
# The GPT prior over the indices of a frozen VQ (PoseGPT's second stage).
#   python train.py stage=prior data=synthetic model=tiny vq_ckpt=<stage=vq run>/checkpoints/last.ckpt
defaults:
  # how the scoring and the sample videos draw: stage.module.sampling.temperature=..., ...
  # (conf/sampling/default.yaml, the sampling: block of sample.py and eval.py)
  - /sampling@stage.module.sampling: default
  - _self_
stage:
  name: prior
  monitor: val/loss
  mode: min
  module:
    _target_: posegpt.stages.prior.PriorStage
    net: ${model.prior}
    vq_ckpt: ${vq_ckpt}
    num_classes: ${data.num_classes}
    class_names: ${data.class_names}
    multi_label: ${data.multi_label}
    # the styles it is conditioned on beside the action: the data's, when it takes a style
    # from its clips' tags (data.style_from=style on Bandai-Namco); none otherwise
    style_names: ${used_styles:${oc.select:data.style_from,null},${oc.select:data.style_names,null}}
    # the GPT's optimizer and schedule (as conf/stage/classifier.yaml's), from the model
    # size's budget (model.prior_optim); e.g. stage.module.optim.lr=3e-4
    optim:
      lr: ${model.prior_optim.lr}
      betas: ${model.prior_optim.betas}
      weight_decay: ${model.prior_optim.weight_decay}
      warmup_steps: ${model.prior_optim.warmup_steps}
      schedule: ${model.prior_optim.schedule}
    token_cache_dir: ${paths.cache_dir}/tokens
    # FID and accuracy of generated motions during training (val/fid, val/accuracy_generated):
    # an evaluator config, e.g. from the evaluator group:
    #   +evaluator@stage.module.evaluator=classifier stage.module.evaluator.ckpt=<classifier ckpt>
    # null: off. One motion per validation clip (its label and length), at the first
    # validation, every score_every_n_epochs epochs and after the last; score_batches caps
    # the validation batches generated for (null: all). Select checkpoints by it with
    # stage.monitor=val/fid stage.mode=min.
    evaluator: null
    score_every_n_epochs: 5
    score_batches: null
    # true: train on the label of every latent step (per-frame labels: data.transitions=true
    # on the synthetic set, data.frame_labels=true on BABEL), so the prior sees transitions;
    # needs data.tokens=online. false: one label per clip.
    per_step_labels: false
# The stage=vq checkpoint whose frozen encoder and decoder the prior works with.
vq_ckpt: null
data:
  batch_size: ${model.prior_optim.batch_size}
  seq_len: ${model.prior_optim.seq_len}
  # cache: encode token_copies augmented crops of every training clip once (rebuilt when
  # the VQ checkpoint or the data change); online: encode every training batch.
  tokens: cache
  token_copies: ${model.prior_optim.token_copies}
trainer:
  max_epochs: ${model.prior_optim.max_epochs}
  gradient_clip_val: 1.0
callbacks:
  sample_videos:
    _target_: posegpt.viz.callbacks.SampleVideos
    every_n_epochs: ${model.prior_optim.video_every_n_epochs}
    # frames per sample (null: data.seq_len); one video per action, the first max_actions,
    # drawn with stage.module.sampling
    length: null
    max_actions: 12
    seed: ${seed}
