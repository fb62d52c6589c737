"""``python -m posegpt.cli.summarize <multirun dir> [--out DIR] [--metric NAME]
[--mode min|max]``: summary.md, summary.csv and summary.png of a sweep (see
:mod:`posegpt.sweeps`; :func:`posegpt.sweeps.runs.collect_runs` reads the jobs of a
multirun folder, notebooks/sweep_analysis.ipynb uses it)."""

from __future__ import annotations

import argparse
import logging
from collections.abc import Sequence
from pathlib import Path

from posegpt.errors import ConfigError, report_user_errors
from posegpt.sweeps.runs import collect_runs, default_metric, metric_mode
from posegpt.sweeps.summary import SummaryFiles, write_summary

log = logging.getLogger(__name__)


def summarize(
    multirun_dir: Path | str,
    out: Path | str | None = None,
    metric: str | None = None,
    mode: str | None = None,
) -> SummaryFiles:
    """Summarize the jobs of ``multirun_dir`` by ``metric`` (default: the stage's monitored
    metric), better when lower (``mode="min"``) or higher (``"max"``; default: the
    stage's ``stage.mode``, or a known metric's) into ``out`` (default: the multirun
    folder). The ranking uses the jobs' best value (``best/<metric>``) when they have it."""
    if mode not in (None, "min", "max"):
        raise ConfigError(f"--mode must be min or max, got {mode!r}")
    multirun_dir = Path(multirun_dir)
    runs = collect_runs(multirun_dir)
    logged = sorted({name for run in runs for name in run["metrics"]})
    if metric is None:
        metric, default_mode = default_metric(runs)
        if metric is None:
            raise ConfigError(
                f"{multirun_dir}: its jobs monitor no metric; choose one with --metric "
                f"(logged: {', '.join(logged) or 'none'})"
            )
    else:
        default_mode = metric_mode(runs, metric)
        if logged and metric not in logged:
            raise ConfigError(f"--metric {metric}: no job logged it; logged: {', '.join(logged)}")
    mode = mode or default_mode
    return write_summary(multirun_dir, runs, metric, mode, Path(out) if out else None)


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The command line of ``python -m posegpt.cli.summarize``: the multirun folder, and
    ``--out``, ``--metric`` and ``--mode`` (see :func:`summarize`)."""
    parser = argparse.ArgumentParser(
        prog="python -m posegpt.cli.summarize",
        description="Summarize a Hydra multirun folder: summary.md, summary.csv (one row "
        "per job: overrides, final metrics, status) and summary.png (the metric against "
        "the swept parameters).",
    )
    parser.add_argument("multirun_dir", type=Path, help="the folder of a -m run")
    parser.add_argument("--out", type=Path, default=None, help="where to write (default: it)")
    parser.add_argument(
        "--metric", default=None, help="metric to judge by (default: the stage's monitored one)"
    )
    parser.add_argument(
        "--mode",
        choices=("min", "max"),
        default=None,
        help="whether lower (min) or higher (max) --metric is better, for the Best line "
        "(default: the stage's stage.mode, or known for eval/fid, eval/ade, eval/accuracy)",
    )
    return parser.parse_args(argv)


@report_user_errors
def main(argv: Sequence[str] | None = None) -> SummaryFiles:
    """Entry point: parse the arguments, write the files, print where they are."""
    args = parse_args(argv)
    files = summarize(args.multirun_dir, args.out, args.metric, args.mode)
    print(f"wrote {files.markdown}, {files.csv} and {files.plot}")
    return files


if __name__ == "__main__":
    main()
