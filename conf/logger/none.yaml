# No experiment logger (checkpoints are still written).
