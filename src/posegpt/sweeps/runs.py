"""The jobs of a Hydra multirun folder: their overrides, final metrics and status.

A job is a folder holding ``.hydra/overrides.yaml`` (Hydra writes it when the job starts).
Its metrics come from ``summary.json`` (``train.py``: ``{"status", "metrics", "best",
...}``) or ``metrics.json`` (``eval.py``: protocol results, or a classifier's accuracy). A
job with neither failed before writing one, was killed, or is still running: it is listed
as such, never dropped; so are the jobs the sweep planned (its ``multirun.yaml``) that
never started. NaN and inf values are kept (a diverged run), not dropped.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from posegpt.errors import BadInputError
from posegpt.reports.eval_results import flat_scalars

COMPLETED = "completed"
FAILED = "failed"
NO_SUMMARY = "no summary"
NOT_STARTED = "not started"
STATUSES = (COMPLETED, FAILED, NO_SUMMARY, NOT_STARTED)
BASIC_SWEEPER = "hydra._internal.core_plugins.basic_sweeper.BasicSweeper"
OPTUNA_SWEEPER = "hydra_plugins.hydra_optuna_sweeper.optuna_sweeper.OptunaSweeper"

# The metric a sweep is judged by when its jobs monitor none (eval.py, stage=pipeline),
# with the direction that is better: the first one the completed jobs logged.
FALLBACK_METRICS = (("eval/fid", "min"), ("eval/ade", "min"), ("eval/accuracy", "max"))


def _natural_key(path: Path) -> list[tuple[int, Any]]:
    """Sort key putting job 2 before job 10."""
    return [(0, int(p)) if p.isdigit() else (1, p) for p in re.split(r"(\d+)", str(path)) if p]


def job_dirs(multirun_dir: Path) -> list[Path]:
    """The job folders under ``multirun_dir``, in job order (nested jobs are not jobs)."""
    found = sorted(
        (
            p.parent.parent
            for p in multirun_dir.rglob("overrides.yaml")
            if p.parent.name == ".hydra"
        ),
        key=lambda p: _natural_key(p.relative_to(multirun_dir)),
    )
    jobs: list[Path] = []
    for job in found:
        if job != multirun_dir and not any(parent in jobs for parent in job.parents):
            jobs.append(job)
    return jobs


def parse_overrides(lines: Sequence[str], where: Path | str = "overrides") -> dict[str, Any]:
    """``["a.b=1", "stage=vq", "+x@y=z"]`` as ``{"a.b": 1, "stage": "vq", "x@y": "z"}``,
    values typed as Hydra reads them (int, float, bool, str, list, dict)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    try:
        parsed = OverridesParser.create().parse_overrides([str(line) for line in lines])
    except HydraException as err:
        raise BadInputError(f"{where}: not Hydra overrides ({err})") from err
    out: dict[str, Any] = {}
    for override in parsed:
        key = override.key_or_group
        if override.package is not None:
            key = f"{key}@{override.package}"
        out[key] = None if override.is_delete() else override.value()
    return out


def _number(value: Any) -> float | None:
    """``value`` as a float when it is a number (NaN and inf included), else None."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value)


def _numbers(values: dict[str, Any]) -> dict[str, float]:
    return {k: v for k, v in ((k, _number(v)) for k, v in values.items()) if v is not None}


def _eval_metrics(results: dict[str, Any]) -> dict[str, float]:
    """eval.py's metrics.json as the scalars it logs (:func:`flat_scalars`: ``eval/<name>``,
    ``_ci95``, ``eval/real/<name>``), or a classifier's ``eval/accuracy`` and ``eval/map``;
    with forecasting's ``eval/num_inputs`` and ``eval/skipped`` (clips scored, too short)."""
    sections = {k: results[k] for k in ("metrics", "real") if isinstance(results.get(k), dict)}
    scalars = _numbers(flat_scalars(sections))
    scalars.update(_numbers({f"eval/{k}": results.get(k) for k in ("accuracy", "map")}))
    scalars.update(_numbers({f"eval/{k}": results.get(k) for k in ("num_inputs", "skipped")}))
    return scalars


def read_json_object(path: Path) -> tuple[dict[str, Any] | None, str | None]:
    """The JSON object in ``path`` and None, or None and why it cannot be read (missing,
    unreadable, not JSON, not an object)."""
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        return None, f"{path.name} is unreadable ({err})"
    if not isinstance(data, dict):
        return None, f"{path.name} holds no JSON object"
    return data, None


def _job(
    job_dir: Path,
    job: str,
    overrides: dict[str, Any],
    status: str = NO_SUMMARY,
    error: str | None = None,
) -> dict[str, Any]:
    """A job's record (the keys of :func:`read_job`), with no metrics or checkpoint yet."""
    return {
        "dir": job_dir,
        "job": job,
        "overrides": overrides,
        "metrics": {},
        "status": status,
        "error": error,
        "checkpoint": None,
    }


def read_job(job_dir: Path, multirun_dir: Path) -> dict[str, Any]:
    """One job: ``dir``, ``job`` (its folder relative to the multirun), ``overrides``,
    ``metrics`` (the final ones, and summary.json's ``best/<monitor>``: the best
    checkpoint's value), ``status`` (one of :data:`STATUSES`), ``error`` and
    ``checkpoint`` (the best checkpoint, else ``checkpoints/last.ckpt``, else None)."""
    overrides_file = job_dir / ".hydra" / "overrides.yaml"
    try:
        lines = yaml.safe_load(overrides_file.read_text()) or []
    except (OSError, yaml.YAMLError) as err:
        raise BadInputError(f"{overrides_file}: unreadable ({err})") from err
    if not isinstance(lines, list):
        raise BadInputError(f"{overrides_file}: not a list of overrides")
    run = _job(
        job_dir, str(job_dir.relative_to(multirun_dir)), parse_overrides(lines, overrides_file)
    )
    last = job_dir / "checkpoints" / "last.ckpt"
    if last.is_file():
        run["checkpoint"] = str(last)
    for name in ("summary.json", "metrics.json"):
        if (job_dir / name).is_file():
            data, problem = read_json_object(job_dir / name)
            break
    else:
        run["error"] = (
            f"no {_results_file(job_dir)}: failed before writing it, killed, or still running"
        )
        return run
    if data is None:
        run["error"] = problem
        return run
    if name == "summary.json":
        run["metrics"] = _numbers(data.get("metrics") or {})
        best = data.get("best") if isinstance(data.get("best"), dict) else {}
        run["metrics"].update(_numbers({k: v for k, v in best.items() if k.startswith("best/")}))
        run["checkpoint"] = data.get("best_checkpoint") or run["checkpoint"]
        run["status"] = FAILED if data.get("status") == FAILED else COMPLETED
        run["error"] = data.get("error")
    else:
        run["metrics"] = _eval_metrics(data)
        run["status"] = COMPLETED
    return run


def _results_file(job_dir: Path) -> str:
    """The file a job writes its results to: eval.py's metrics.json, else summary.json."""
    return "metrics.json" if _job_config(job_dir).get("task_name") == "eval" else "summary.json"


def planned_jobs(multirun_dir: Path) -> tuple[int | None, list[list[str]] | None]:
    """How many jobs the sweep of ``multirun_dir`` planned, and their overrides, from the
    ``multirun.yaml`` the sweeper wrote before launching: Hydra's basic sweeper (local and
    SLURM launchers) expands its params and the command line as it does; Optuna plans
    ``n_trials`` jobs whose overrides it draws as it goes (None). (None, None) when unknown."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    try:
        config = yaml.safe_load((multirun_dir / "multirun.yaml").read_text()) or {}
        hydra = config["hydra"]
        sweeper, task = hydra["sweeper"], hydra["overrides"]["task"]
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return None, None
    target = sweeper.get("_target_") if isinstance(sweeper, dict) else None
    if target == OPTUNA_SWEEPER:
        n_trials = sweeper.get("n_trials")
        return (n_trials, None) if isinstance(n_trials, int) else (None, None)
    if target != BASIC_SWEEPER:
        return None, None
    params = [f"{k}={v}" for k, v in (sweeper.get("params") or {}).items()]
    try:
        parsed = OverridesParser.create().parse_overrides([*params, *map(str, task)])
        jobs = [job for batch in BasicSweeper.split_arguments(parsed, None) for job in batch]
    except HydraException:
        return None, None
    return len(jobs), jobs


def collect_runs(multirun_dir: Path) -> list[dict[str, Any]]:
    """Every job of a multirun folder, in job order (see :func:`read_job` for the keys),
    and, as ``not started``, the planned jobs (:func:`planned_jobs`) without a folder.

    Raises BadInputError when the folder is missing or holds no job."""
    multirun_dir = Path(multirun_dir)
    if not multirun_dir.is_dir():
        raise BadInputError(f"{multirun_dir}: no such folder")
    jobs = job_dirs(multirun_dir)
    if not jobs and (multirun_dir / ".hydra" / "overrides.yaml").is_file():
        raise BadInputError(
            f"{multirun_dir}: this is one job; give its parent multirun folder "
            f"({multirun_dir.parent})"
        )
    if not jobs:
        raise BadInputError(
            f"{multirun_dir}: no job folders (none holds .hydra/overrides.yaml); give the "
            "folder of a -m run, e.g. logs/train/<run name>/multirun-<date>_<time>-<id>"
        )
    runs = [read_job(job, multirun_dir) for job in jobs]
    count, planned = planned_jobs(multirun_dir)
    started = {r["job"] for r in runs}
    for num in range(count or 0):
        if str(num) in started:
            continue
        overrides = parse_overrides(planned[num]) if planned else {}
        error = "planned, never started (the sweep stopped or is still running)"
        runs.append(_job(multirun_dir / str(num), str(num), overrides, NOT_STARTED, error))
    return sorted(runs, key=lambda r: _natural_key(Path(r["job"])))


def scored_runs(runs: Sequence[dict[str, Any]], metric: str) -> list[dict[str, Any]]:
    """The completed jobs with a finite ``metric`` (what is ranked and plotted)."""
    return [
        r
        for r in runs
        if r["status"] == COMPLETED and math.isfinite(r["metrics"].get(metric, math.nan))
    ]


def swept_keys(runs: Sequence[dict[str, Any]]) -> list[str]:
    """The override keys whose values differ between jobs, in order of appearance."""
    keys: list[str] = []
    for run in runs:
        keys += [k for k in run["overrides"] if k not in keys]
    missing = object()
    return [k for k in keys if len({repr(r["overrides"].get(k, missing)) for r in runs}) > 1]


def _job_config(job_dir: Path) -> dict[str, Any]:
    try:
        config = yaml.safe_load((job_dir / ".hydra" / "config.yaml").read_text())
    except (OSError, yaml.YAMLError):
        return {}
    return config if isinstance(config, dict) else {}


def default_metric(runs: Sequence[dict[str, Any]]) -> tuple[str | None, str | None]:
    """The metric a sweep is judged by and its better direction (``min`` | ``max``): the
    jobs' monitored metric (``stage.monitor``, ``stage.mode``), else the first of
    :data:`FALLBACK_METRICS` a completed job logged; (None, None) when there is neither."""
    for run in runs:
        stage = _job_config(run["dir"]).get("stage") or {}
        monitor, mode = stage.get("monitor"), stage.get("mode")
        if isinstance(monitor, str) and monitor and "${" not in monitor:
            return monitor, mode if mode in ("min", "max") else None
    logged = {name for run in runs for name in run["metrics"]}
    for name, mode in FALLBACK_METRICS:
        if name in logged:
            return name, mode
    return None, None


def metric_mode(runs: Sequence[dict[str, Any]], metric: str) -> str | None:
    """The better direction of ``metric``: the jobs' ``stage.mode`` when it is their
    monitored metric, or that of a known fallback metric; None when unknown."""
    name, mode = default_metric(runs)
    if name == metric:
        return mode
    return dict(FALLBACK_METRICS).get(metric)


def latest_multirun(log_dir: Path | str | None = None) -> Path:
    """The newest ``multirun-*`` folder under ``log_dir`` (default: ``$POSEGPT_LOG_DIR`` or
    ``./logs``, as the runs use), for tools that are given none."""
    root = Path(log_dir or os.environ.get("POSEGPT_LOG_DIR") or "logs")
    candidates = [p for p in root.glob("**/multirun-*") if p.is_dir()] if root.is_dir() else []
    if not candidates:
        raise BadInputError(
            f"no multirun folder under {root.resolve()}: run a sweep (python train.py -m ...) "
            "or name its folder (POSEGPT_MULTIRUN_DIR=<multirun dir>)"
        )
    return max(candidates, key=lambda p: p.stat().st_mtime)
