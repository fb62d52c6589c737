"""The jobs of a Hydra multirun folder: their overrides, final metrics and status.

A job is a folder holding ``.hydra/overrides.yaml`` (Hydra writes it when the job starts).
Its metrics come from ``summary.json`` (``train.py``: ``{"status", "metrics", ...}``) or
``metrics.json`` (``eval.py``: protocol results, or a classifier's accuracy). A job with
neither failed before writing one, was killed, or is still running: it is listed as such,
never dropped.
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

COMPLETED = "completed"
FAILED = "failed"
NO_SUMMARY = "no summary"
STATUSES = (COMPLETED, FAILED, NO_SUMMARY)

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


def _finite(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value) if math.isfinite(value) else None


def _eval_metrics(results: dict[str, Any]) -> dict[str, float]:
    """eval.py's metrics.json as the scalars it logs: ``eval/<name>`` (and ``_ci95``) of
    the protocol's ``{"mean", "ci95"}`` entries, ``eval/real/<name>`` of the real row, or a
    classifier's ``eval/accuracy`` and ``eval/map``. Undefined values are left out."""
    scalars: dict[str, float] = {}
    for section, prefix in (("metrics", "eval/"), ("real", "eval/real/")):
        for name, summary in (results.get(section) or {}).items():
            if isinstance(summary, dict):
                mean, ci95 = _finite(summary.get("mean")), _finite(summary.get("ci95"))
                if mean is not None:
                    scalars[f"{prefix}{name}"] = mean
                if ci95 is not None:
                    scalars[f"{prefix}{name}_ci95"] = ci95
    for name in ("accuracy", "map"):
        value = _finite(results.get(name))
        if value is not None:
            scalars[f"eval/{name}"] = value
    return scalars


def _read_json(path: Path) -> tuple[dict[str, Any] | None, str | None]:
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        return None, f"{path.name} is unreadable ({err})"
    if not isinstance(data, dict):
        return None, f"{path.name} holds no JSON object"
    return data, None


def read_job(job_dir: Path, multirun_dir: Path) -> dict[str, Any]:
    """One job: ``dir``, ``job`` (its folder relative to the multirun), ``overrides``,
    ``metrics``, ``status`` (one of :data:`STATUSES`), ``error`` and ``checkpoint`` (the
    best checkpoint, else ``checkpoints/last.ckpt``, else None)."""
    overrides_file = job_dir / ".hydra" / "overrides.yaml"
    try:
        lines = yaml.safe_load(overrides_file.read_text()) or []
    except (OSError, yaml.YAMLError) as err:
        raise BadInputError(f"{overrides_file}: unreadable ({err})") from err
    if not isinstance(lines, list):
        raise BadInputError(f"{overrides_file}: not a list of overrides")
    run: dict[str, Any] = {
        "dir": job_dir,
        "job": str(job_dir.relative_to(multirun_dir)),
        "overrides": parse_overrides(lines, overrides_file),
        "metrics": {},
        "status": NO_SUMMARY,
        "error": None,
        "checkpoint": None,
    }
    last = job_dir / "checkpoints" / "last.ckpt"
    if last.is_file():
        run["checkpoint"] = str(last)
    for name in ("summary.json", "metrics.json"):
        if (job_dir / name).is_file():
            data, problem = _read_json(job_dir / name)
            break
    else:
        run["error"] = "no summary.json: failed before writing it, killed, or still running"
        return run
    if data is None:
        run["error"] = problem
        return run
    if name == "summary.json":
        metrics = {k: v for k, v in (data.get("metrics") or {}).items() if _finite(v) is not None}
        run["metrics"] = {k: float(v) for k, v in metrics.items()}
        run["checkpoint"] = data.get("best_checkpoint") or run["checkpoint"]
        run["status"] = FAILED if data.get("status") == FAILED else COMPLETED
        run["error"] = data.get("error")
    else:
        run["metrics"] = _eval_metrics(data)
        run["status"] = COMPLETED
    return run


def collect_runs(multirun_dir: Path) -> list[dict[str, Any]]:
    """Every job of a multirun folder, in job order (see :func:`read_job` for the keys).

    Raises BadInputError when the folder is missing or holds no job."""
    multirun_dir = Path(multirun_dir)
    if not multirun_dir.is_dir():
        raise BadInputError(f"{multirun_dir}: no such folder")
    jobs = job_dirs(multirun_dir)
    if not jobs:
        raise BadInputError(
            f"{multirun_dir}: no job folders (none holds .hydra/overrides.yaml); give the "
            "folder of a -m run, e.g. logs/train/<run name>/multirun-<date>_<time>-<id>"
        )
    return [read_job(job, multirun_dir) for job in jobs]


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
