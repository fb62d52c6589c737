"""Reports: the results of evaluations and runs as files (metrics.json and metrics.md,
the pipeline's report.md and summary.json) and as scalars for the loggers."""
