"""A sweep's summary files: summary.md, summary.csv (one row per job) and summary.png."""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from posegpt.sweeps.plot import plot_sweep
from posegpt.sweeps.runs import (
    COMPLETED,
    FAILED,
    NO_SUMMARY,
    NOT_STARTED,
    STATUSES,
    scored_runs,
    swept_keys,
)

# Metric families shown in summary.md (summary.csv has every metric).
SHOWN_PREFIXES = ("val/", "test/", "eval/")


@dataclass(frozen=True)
class SummaryFiles:
    """What :func:`write_summary` wrote."""

    markdown: Path
    csv: Path
    plot: Path


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, list | dict):
        return json.dumps(value)
    return str(value)


def ranking_metric(runs: Sequence[dict[str, Any]], metric: str) -> str:
    """What a sweep is ranked and plotted by: ``best/<metric>`` (the best checkpoint's value,
    the one the checkpoint column points at and Optuna optimizes) when every completed job
    that logged ``metric`` has it, else ``metric`` (the last validation's)."""
    logged = [r for r in runs if r["status"] == COMPLETED and metric in r["metrics"]]
    best = f"best/{metric}"
    if not metric.startswith("best/") and logged and all(best in r["metrics"] for r in logged):
        return best
    return metric


def diverged(runs: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """The completed jobs with a NaN or infinite metric."""
    return [
        r
        for r in runs
        if r["status"] == COMPLETED and not all(map(math.isfinite, r["metrics"].values()))
    ]


def best_run(
    runs: Sequence[dict[str, Any]], metric: str, mode: str | None
) -> dict[str, Any] | None:
    """The completed job with the best finite ``metric`` (None without a direction or a
    value)."""
    scored = scored_runs(runs, metric)
    if mode not in ("min", "max") or not scored:
        return None
    pick = min if mode == "min" else max
    return pick(scored, key=lambda r: r["metrics"][metric])


def _metric_names(runs: Sequence[dict[str, Any]], metric: str) -> list[str]:
    names = sorted({name for run in runs for name in run["metrics"]} - {metric})
    return [metric, *names]


def write_csv(path: Path, runs: Sequence[dict[str, Any]], metric: str) -> None:
    """One row per job: job, status, every override, every metric, checkpoint, error, dir."""
    keys = swept_keys(runs)
    keys += [k for run in runs for k in run["overrides"] if k not in keys]
    keys = list(dict.fromkeys(keys))
    metrics = _metric_names(runs, metric)
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["job", "status", *keys, *metrics, "checkpoint", "error", "dir"])
        for run in runs:
            writer.writerow(
                [
                    run["job"],
                    run["status"],
                    *(_cell(run["overrides"].get(k)) for k in keys),
                    *(_cell(run["metrics"].get(m)) for m in metrics),
                    _cell(run["checkpoint"]),
                    _cell(run["error"]),
                    str(run["dir"]),
                ]
            )


def markdown(
    multirun_dir: Path,
    runs: Sequence[dict[str, Any]],
    metric: str,
    mode: str | None,
    plot_name: str,
) -> str:
    """summary.md: counts (diverged jobs included), the chosen metric and the best job,
    the common overrides, a table of the swept values and the validation / test /
    evaluation metrics per job (failed, unfinished and unstarted jobs included), and the
    plot. ``metric`` is the ranking one (:func:`ranking_metric`)."""
    swept = swept_keys(runs)
    counts = {s: sum(r["status"] == s for r in runs) for s in STATUSES}
    shown = [m for m in _metric_names(runs, metric)[1:] if m.startswith(SHOWN_PREFIXES)]
    better = {"min": "lower is better", "max": "higher is better"}.get(mode or "", "")
    bad = diverged(runs)
    names = sorted({k for r in bad for k, v in r["metrics"].items() if not math.isfinite(v)})
    header = (
        f"`{multirun_dir}`: {len(runs)} jobs ({counts[COMPLETED]} completed"
        + (f", {len(bad)} of them diverged (NaN or inf in {', '.join(names)})" if bad else "")
        + f", {counts[FAILED]} failed, {counts[NO_SUMMARY]} without results"
        + (f", {counts[NOT_STARTED]} planned but not started" if counts[NOT_STARTED] else "")
        + ")."
    )
    lines = [
        f"# Sweep summary: {multirun_dir.name}",
        "",
        header,
        "",
        f"Metric: `{metric}`" + (f" ({better})." if better else "."),
    ]
    if metric.startswith("best/"):
        lines[-1] += (
            f" Ranked by the best checkpoint's value; `{metric.removeprefix('best/')}` is the "
            "last validation's."
        )
    best = best_run(runs, metric, mode)
    if best is not None:
        values = ", ".join(f"{k}={_cell(best['overrides'].get(k))}" for k in swept)
        lines[-1] += (
            f" Best: job {best['job']}{f' ({values})' if values else ''}, "
            f"{metric} = {_cell(best['metrics'][metric])}."
        )
    common = [f"{k}={_cell(v)}" for k, v in runs[0]["overrides"].items() if k not in swept]
    if common:
        lines += ["", "Common overrides: `" + " ".join(common) + "`"]
    header = ["job", *swept, metric, *shown, "status"]
    lines += ["", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for run in runs:
        status = run["status"]
        if run["error"] and status != COMPLETED:
            status += f": {run['error'].splitlines()[0][:160]}"
        row = [
            run["job"],
            *(_cell(run["overrides"].get(k)) for k in swept),
            *(_cell(run["metrics"].get(m)) for m in [metric, *shown]),
            status.replace("|", "\\|"),
        ]
        lines.append("| " + " | ".join(row) + " |")
    lines += [
        "",
        f"![{metric} against {', '.join(swept) or 'job'}]({plot_name})",
        "",
        "Every override and metric of every job: summary.csv.",
        "",
    ]
    return "\n".join(lines)


def write_summary(
    multirun_dir: Path,
    runs: Sequence[dict[str, Any]],
    metric: str,
    mode: str | None,
    out: Path | None = None,
) -> SummaryFiles:
    """Write summary.md, summary.csv and summary.png for ``runs`` into ``out`` (default:
    the multirun folder), ranked and plotted by :func:`ranking_metric` of ``metric``."""
    out = Path(out or multirun_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = SummaryFiles(out / "summary.md", out / "summary.csv", out / "summary.png")
    metric = ranking_metric(runs, metric)
    write_csv(files.csv, runs, metric)
    fig = plot_sweep(runs, metric, swept_keys(runs), mode, title=multirun_dir.name)
    fig.savefig(files.plot, dpi=110)
    files.markdown.write_text(markdown(multirun_dir, runs, metric, mode, files.plot.name))
    return files
