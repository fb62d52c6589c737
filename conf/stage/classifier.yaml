# @package _global_
# The action classifier (evaluator architecture of Action2Motion) on FK joints; with
# data.target=style (and data.style_from) the style classifier, the style evaluator.
stage:
  name: classifier
  monitor: val/accuracy
  mode: max
  module:
    _target_: posegpt.stages.classifier.ClassifierStage
    net: ${model.classifier}
    num_classes: ${len:${stage.module.class_names}}
    # the labels of data.target: the actions, or the styles
    class_names: ${label_names:${oc.select:data.target,action},${data.class_names},${oc.select:data.style_names,null}}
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
