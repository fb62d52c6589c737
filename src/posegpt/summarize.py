"""``python -m posegpt.summarize <multirun dir> [--out DIR] [--metric NAME] [--mode min|max]``: a sweep's
summary.md, summary.csv and summary.png. :func:`collect_runs` reads the jobs of a
multirun folder (notebooks/sweep_analysis.ipynb uses it)."""

from posegpt.cli.summarize import main, summarize
from posegpt.sweeps.plot import plot_sweep
from posegpt.sweeps.runs import collect_runs, latest_multirun, swept_keys

__all__ = ["collect_runs", "latest_multirun", "main", "plot_sweep", "summarize", "swept_keys"]

if __name__ == "__main__":
    main()
