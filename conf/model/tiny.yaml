# CPU-sized models for tests and the quickstart. The classifier is the evaluator
# architecture at every size (its size is fixed by the protocol).
classifier:
  _target_: posegpt.models.classifier.ActionClassifier
  input_dim: 72
  hidden_dim: 128
  num_layers: 2
  feature_dim: 30
  hidden_init: randn
