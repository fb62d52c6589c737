# The supplement's sizes, literally. The classifier is the Action2Motion evaluator
# architecture (GRU 72 -> 128 x 2 -> 30 -> C), as the supplement uses for every dataset.
classifier:
  _target_: posegpt.models.classifier.ActionClassifier
  input_dim: 72
  hidden_dim: 128
  num_layers: 2
  feature_dim: 30
  hidden_init: randn
