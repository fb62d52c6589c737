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
    lr: 1.0e-3
    weight_decay: 0.0
# The stage's default budget (trainer.max_epochs=... on the command line wins).
trainer:
  max_epochs: 15
