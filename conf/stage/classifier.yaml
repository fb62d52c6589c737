# @package _global_
# The action classifier (evaluator architecture of Action2Motion) on FK joints.
stage:
  name: classifier
  monitor: val/accuracy
  mode: max
  module:
    _target_: posegpt.stages.classifier.ClassifierStage
    net: ${model.classifier}
    num_classes: ${data.num_classes}
    class_names: ${data.class_names}
    multi_label: ${data.multi_label}
    # the optimizer and schedule (posegpt.utils.optim.OptimSettings): Adam, AdamW with
    # weight_decay > 0; warmup_steps, schedule constant | cosine; e.g. stage.module.optim.lr=3e-4
    optim:
      lr: 1.0e-3
      betas: [0.9, 0.999]
      weight_decay: 0.0
      warmup_steps: 0
      schedule: constant
# The stage's default budget (trainer.max_epochs=... on the command line wins).
trainer:
  max_epochs: 15
