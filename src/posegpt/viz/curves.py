"""Training curves from a run's ``metrics.csv`` (the CSV logger's file), as PNG plots."""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from posegpt.errors import BadInputError


def read_metrics_csv(path: str | Path) -> list[dict[str, float]]:
    """The rows of a CSV logger's ``metrics.csv``, each with the values it holds (empty
    cells left out; ``step`` and ``epoch`` among them)."""
    path = Path(path)
    if not path.is_file():
        raise BadInputError(f"{path}: no such file (the run logs no CSV: use logger=csv)")
    rows = []
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            values = {}
            for key, text in row.items():
                if text not in ("", None):
                    try:
                        values[key] = float(text)
                    except ValueError as err:
                        raise BadInputError(f"{path}: {key}={text!r} is not a number") from err
            rows.append(values)
    return rows


def series(rows: Sequence[dict[str, float]], key: str) -> tuple[list[float], list[float]]:
    """(steps, values) of ``key`` over the rows that hold it, in step order."""
    points = sorted((r["step"], r[key]) for r in rows if key in r and "step" in r)
    return [p[0] for p in points], [p[1] for p in points]


def epoch_values(rows: Sequence[dict[str, float]], epoch: int) -> dict[str, float]:
    """Every value logged in ``epoch`` (the last one of each key), for the epoch-level
    metrics of a checkpoint saved then."""
    values: dict[str, float] = {}
    for row in rows:
        if int(row.get("epoch", -1)) == epoch:
            values.update({k: v for k, v in row.items() if k not in ("epoch", "step")})
    return values


def plot_curves(
    rows: Sequence[dict[str, float]],
    panels: Sequence[Sequence[str]],
    path: str | Path,
    title: str = "",
) -> Path:
    """One panel per group of keys (each a line over the training step), side by side,
    saved as a PNG; keys a run did not log are left out, and so are empty panels."""
    drawn = [[k for k in keys if series(rows, k)[0]] for keys in panels]
    drawn = [keys for keys in drawn if keys]
    if not drawn:
        raise BadInputError(f"{path}: none of {[k for p in panels for k in p]} was logged")
    fig, axes = plt.subplots(1, len(drawn), figsize=(4.5 * len(drawn), 3.2), squeeze=False)
    for ax, keys in zip(axes[0], drawn, strict=True):
        for key in keys:
            steps, values = series(rows, key)
            finite = [(s, v) for s, v in zip(steps, values, strict=True) if math.isfinite(v)]
            marker = "o" if len(finite) < 30 else None
            ax.plot([s for s, _ in finite], [v for _, v in finite], marker=marker, ms=3, label=key)
        ax.set_xlabel("step")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
