# The public reference code's README recipe. Its evaluator is the same Action2Motion GRU.
# (The classifier architecture is fixed by the evaluation protocol.)
classifier:
  _target_: posegpt.models.classifier.ActionClassifier
  input_dim: 72
  hidden_dim: 128
  num_layers: 2
  feature_dim: 30
  hidden_init: randn
