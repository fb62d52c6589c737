"""Markdown pieces every report uses: ``mean ± ci95`` tables, and the foot skating columns
with the note that defines them."""

from __future__ import annotations

import math
from collections.abc import Mapping

from posegpt.metrics.foot_skating import CONTACT_HEIGHT

# Table headers of the foot skating results (-> : closer to real motions is better).
SKATING_COLUMNS = {
    "foot_skating_cm_s": "Foot skating (cm/s) →",
    "contact_fraction": "Foot contact (fraction) →",
}
# What the columns mean, for the notes under tables.
SKATING_DEFINITION = (
    "Foot skating: the mean horizontal speed of the ankles and toes between consecutive "
    "frames in which they touch the ground (less than "
    f"{100 * CONTACT_HEIGHT:g} cm above their lowest in the motion); foot contact: the "
    "fraction of (joint, frame pair) samples in contact."
)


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


def skating_table(rows: Mapping[str, Mapping[str, float]]) -> str:
    """Markdown: one row per entry of ``rows`` (name -> the values of
    :func:`posegpt.metrics.foot_skating.foot_skating`)."""
    lines = [
        "| | " + " | ".join(SKATING_COLUMNS.values()) + " |",
        "| --- |" + " --- |" * len(SKATING_COLUMNS),
    ]
    for name, values in rows.items():
        cells = [
            f"{values[k]:.3f}" if values[k] is not None and math.isfinite(values[k]) else "-"
            for k in SKATING_COLUMNS
        ]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
