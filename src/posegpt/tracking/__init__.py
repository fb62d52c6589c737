"""Experiment tracking: the wandb logger, the dashboard and run-bookkeeping callbacks."""
