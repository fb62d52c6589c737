"""A sweep's metric against its swept parameters, one panel per parameter.

Built on ``matplotlib.figure.Figure`` (no pyplot, no backend switch), so the same figure
is saved by ``python -m posegpt.cli.summarize`` and shown inline in a notebook.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from matplotlib.figure import Figure

from posegpt.sweeps.runs import scored_runs

# Panels draw a line through the per-value means when a parameter takes this few values.
MAX_LINE_VALUES = 8
MAX_GROUPS = 8


def _numeric(values: Sequence[Any]) -> bool:
    return all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)


def _label(value: Any) -> str:
    if value is None:
        return "(unset)"
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def _value(run: dict[str, Any], key: str) -> Any:
    """A job's value of a swept key ("job": its folder name)."""
    return run["job"] if key == "job" else run["overrides"].get(key)


def _mean_line(xs: list[Any], ys: list[float]) -> tuple[list[Any], list[float]]:
    order: dict[Any, list[float]] = {}
    for x, y in zip(xs, ys, strict=True):
        order.setdefault(x, []).append(y)
    keys = sorted(order) if _numeric(list(order)) else list(order)
    return keys, [sum(order[k]) / len(order[k]) for k in keys]


def plot_sweep(
    runs: Sequence[dict[str, Any]],
    metric: str,
    params: Sequence[str],
    mode: str | None = None,
    title: str | None = None,
) -> Figure:
    """``metric`` of the completed jobs against each of ``params`` (their overrides).

    A numeric parameter is an axis (logarithmic when its values span two decades or more),
    any other takes one position per value, in sweep order. With several swept
    parameters on a grid, each panel draws a series per combination of the others (up to
    ``MAX_GROUPS``; the values of a random search are not grouped). With no swept
    parameter, one point per job. ``mode`` (min | max) says which way is better, in the
    axis label. NaN and inf values (diverged jobs) are not drawn."""
    points = scored_runs(runs, metric)
    params = list(params) or ["job"]
    fig = Figure(figsize=(4.2 * len(params), 3.4), layout="constrained")
    axes = fig.subplots(1, len(params), squeeze=False)[0]
    better = {"min": " (lower is better)", "max": " (higher is better)"}.get(mode or "", "")
    for ax, param in zip(axes, params, strict=True):
        ax.set_xlabel(param)
        ax.set_ylabel(f"{metric}{better}")
        ax.grid(alpha=0.3)
        if not points:
            message = f"no completed job logged\n{metric}"
            ax.text(0.5, 0.5, message, ha="center", va="center", transform=ax.transAxes)
            continue

        xs_all = [_value(r, param) for r in points]
        numeric = _numeric(xs_all)
        categories = list(dict.fromkeys(_label(x) for x in xs_all))
        others = [p for p in params if p not in (param, "job")]
        groups: dict[tuple, list[dict[str, Any]]] = {}
        for run in points:
            groups.setdefault(tuple(_label(_value(run, k)) for k in others), []).append(run)
        if len(groups) > MAX_GROUPS or len(groups) == len(points) > 1:  # not a grid
            groups = {(): points}
        for key, members in groups.items():
            xs = [_value(r, param) for r in members]
            if not numeric:
                xs = [categories.index(_label(x)) for x in xs]
            ys = [r["metrics"][metric] for r in members]
            name = ", ".join(f"{k}={v}" for k, v in zip(others, key, strict=True)) if key else None
            dots = ax.scatter(xs, ys, s=28, zorder=3, label=name)
            if len(set(xs)) <= MAX_LINE_VALUES and len(set(xs)) > 1:
                line_x, line_y = _mean_line(xs, ys)
                ax.plot(line_x, line_y, color=dots.get_facecolor()[0], alpha=0.7)
        if not numeric:
            ax.set_xticks(
                range(len(categories)), categories, rotation=30 if len(categories) > 4 else 0
            )
        else:
            if min(xs_all) > 0 and max(xs_all) / min(xs_all) >= 100:
                ax.set_xscale("log")
            values = sorted(set(xs_all))
            if all(isinstance(x, int) for x in values) and len(values) <= MAX_LINE_VALUES:
                ax.set_xticks(values, [str(x) for x in values])  # the swept values, not 1.5
        if len(groups) > 1:
            ax.legend(fontsize="small")
    if title:
        fig.suptitle(title, fontsize="medium")
    return fig
