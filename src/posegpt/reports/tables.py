"""Markdown pieces every report uses: ``mean ± ci95`` tables, and the motion-quality tables
(each figure beside the real motions' and as a ratio to it)."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

from posegpt.metrics.motion_quality import QUALITY_KEYS


def format_summary(summary: Mapping[str, float]) -> str:
    """``mean ± ci95`` with three decimals ('-' when undefined)."""
    mean, ci95 = summary["mean"], summary["ci95"]
    if not math.isfinite(mean):
        return "-"
    return f"{mean:.3f} ± {ci95:.3f}"


def markdown_table(
    rows: Mapping[str, Mapping[str, Mapping[str, float]]], columns: Mapping[str, str]
) -> str:
    """A table with one row per entry of ``rows`` (name -> metric -> summary), the
    columns of ``columns`` that some row has."""
    shown = [key for key in columns if any(key in row for row in rows.values())]
    lines = [
        "| | " + " | ".join(columns[key] for key in shown) + " |",
        "| --- |" + " --- |" * len(shown),
    ]
    for name, row in rows.items():
        cells = [format_summary(row[key]) if key in row else "" for key in shown]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _ratio_table(
    rows: Mapping[str, Any],
    keys: Mapping[str, str],
    cell: Callable[[Any, str], tuple[str, float | None]],
) -> str:
    """Markdown: one row per entry of ``rows`` (the first is the real motions'), a column
    per key some row has; ``cell(row, key)`` gives a cell's text and value, and past the
    first row a defined value is followed by its ratio to the first row's, ``(1.60x)``."""
    shown = [key for key in keys if any(key in row for row in rows.values())]
    lines = [
        "| | " + " | ".join(f"{keys[key]} →" for key in shown) + " |",
        "| --- |" + " --- |" * len(shown),
    ]
    real = next(iter(rows.values()), {})
    for i, (name, row) in enumerate(rows.items()):
        cells = []
        for key in shown:
            text, value = cell(row, key) if key in row else ("", None)
            _, base = cell(real, key) if key in real else ("", None)
            defined = value is not None and base is not None and math.isfinite(value)
            if i and defined and math.isfinite(base) and base > 0:
                text += f" ({value / base:.2f}x)"
            cells.append(text)
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _plain_cell(row: Mapping[str, float], key: str) -> tuple[str, float | None]:
    value = row.get(key)
    if value is None or not math.isfinite(value):
        return "-", None
    return f"{value:.3f}", value


def _summary_cell(row: Mapping[str, Mapping[str, float]], key: str) -> tuple[str, float | None]:
    text = format_summary(row[key])
    return text, (None if text == "-" else row[key]["mean"])


def quality_table(rows: Mapping[str, Mapping[str, float]]) -> str:
    """Markdown: one row per entry of ``rows`` (name -> figure of
    :data:`~posegpt.metrics.motion_quality.QUALITY_KEYS`, the first row the real
    motions'), each later figure with its ratio to the first row's, e.g. ``0.301 (4.12x)``."""
    return _ratio_table(rows, QUALITY_KEYS, _plain_cell)


def quality_summary_table(
    rows: Mapping[str, Mapping[str, Mapping[str, float]]],
    keys: Mapping[str, str] = QUALITY_KEYS,
) -> str:
    """Figures of protocol rows (name -> metric -> ``mean``, ``ci95``; the first row is
    the real one), by default the motion quality: each as ``mean ± ci95`` and, past the
    first row, with its ratio to the first row's mean; the ``keys`` some row has."""
    return _ratio_table(rows, keys, _summary_cell)
