"""Finding run folders and their checkpoints under a log folder (what the notebooks open).

A training run's folder holds the resolved ``config.yaml`` (with ``stage.name``), a
``checkpoints/`` folder and, once it finished, ``summary.json`` (with the best checkpoint);
stage=pipeline runs hold one such folder per stage.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import yaml

from posegpt.errors import CheckpointError, ConfigError
from posegpt.utils.checkpoint_io import checkpoint_config


def run_checkpoint(run_dir: Path) -> Path | None:
    """The checkpoint a finished run chose (``summary.json``'s best), else its ``last.ckpt``,
    else its newest ``*.ckpt``; None when it has none."""
    summary = run_dir / "summary.json"
    if summary.is_file():
        try:
            best = json.loads(summary.read_text()).get("best_checkpoint")
        except (json.JSONDecodeError, AttributeError):
            best = None
        if best and Path(best).is_file():
            return Path(best)
    folder = run_dir / "checkpoints"
    if (folder / "last.ckpt").is_file():
        return folder / "last.ckpt"
    found = sorted(folder.glob("*.ckpt"), key=lambda p: p.stat().st_mtime)
    return found[-1] if found else None


def _stage_name(config: Path) -> str | None:
    try:
        stage = (yaml.safe_load(config.read_text()) or {}).get("stage")
    except (yaml.YAMLError, OSError, AttributeError):
        return None
    return stage.get("name") if isinstance(stage, dict) else None


def last_activity(run_dir: Path) -> float:
    """When a run last wrote a checkpoint or its ``summary.json`` (the newest mtime; 0 with
    neither). Not the chosen checkpoint's own time: a run's best may come early."""
    files = [*(run_dir / "checkpoints").glob("*"), run_dir / "summary.json"]
    return max((p.stat().st_mtime for p in files if p.is_file()), default=0.0)


def newest_checkpoint(log_dir: str | Path, stage: str) -> Path | None:
    """The checkpoint (:func:`run_checkpoint`) of the most recent stage=``stage`` run under
    ``log_dir`` (any depth: single runs, multiruns and the stage folders of pipelines), by
    the run's :func:`last_activity`."""
    found = []
    for config in Path(log_dir).rglob("config.yaml"):
        if ".hydra" in config.parts or _stage_name(config) != stage:
            continue
        ckpt = run_checkpoint(config.parent)
        if ckpt is not None:
            found.append((last_activity(config.parent), ckpt))
    return max(found)[1] if found else None


def find_checkpoint(stage: str, env_var: str, log_dir: str | Path) -> Path:
    """The checkpoint named by the environment variable ``env_var``, else the newest
    stage=``stage`` run's under ``log_dir``, printing which one it took and why (a
    notebook shows it). A named checkpoint of another stage is refused, naming the stage
    it holds."""
    named = os.environ.get(env_var)
    if named:
        path = Path(named).expanduser()
        if not path.is_file():
            raise CheckpointError(f"{env_var}={named}: no such file")
        stored = checkpoint_config(path, key=env_var)["stage"]
        held = stored.get("name") if isinstance(stored, dict) else None
        if held != stage:
            raise CheckpointError(
                f"{env_var}={named}: a stage={held} checkpoint; this needs a stage={stage} one"
            )
        return path
    ckpt = newest_checkpoint(log_dir, stage)
    if ckpt is None:
        raise ConfigError(
            f"{env_var} is unset and {log_dir} holds no stage={stage} run with a checkpoint: "
            f"set {env_var}=<a stage={stage} checkpoint> or train one (python train.py stage={stage} ...)"
        )
    message = f"{env_var} is unset: using the newest stage={stage} run under {log_dir}: {ckpt}"
    print(message)
    return ckpt
