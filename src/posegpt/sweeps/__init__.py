"""Sweeps: the launch checks of ``train.py -m`` and the jobs of a multirun folder
(``python -m posegpt.cli.summarize`` writes their summary)."""
