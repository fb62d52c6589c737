"""Evaluation procedures: the protocols that score a model's motions with the metrics
(generation, forecasting, sequences of actions) and the sets of motions they score."""
