"""eval.py's results as files and logged scalars: metrics.json and metrics.md of the
generation, forecasting and sequence protocols (:mod:`posegpt.evaluation`), and the run's
loggers."""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from lightning.pytorch.loggers import Logger

from posegpt.evaluation.protocol import ForecastResult, ProtocolResult, ProtocolSettings
from posegpt.metrics.motion_quality import QUALITY_DEFINITION
from posegpt.metrics.novelty import NOVELTY_KEYS
from posegpt.models.evaluator import MotionEvaluator
from posegpt.reports.tables import markdown_table, quality_summary_table

# Column headers: arrows say which way is better (-> : closer to the real row).
GENERATION_COLUMNS = {
    "fid": "FID ↓",
    "accuracy": "Accuracy ↑",
    "map": "mAP ↑",
    "diversity": "Diversity →",
    "multimodality": "Multimodality →",
}
FORECAST_COLUMNS = {"ade": "ADE ↓", "fde": "FDE ↓", "apd": "APD ↑"}


def json_safe(value: Any) -> Any:
    """A copy with NaN and infinities as None (JSON has neither)."""
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_results(out: Path, results: Mapping[str, Any], markdown: str) -> tuple[Path, Path]:
    """``<out>/metrics.json`` and ``<out>/metrics.md``; returns both paths."""
    out.mkdir(parents=True, exist_ok=True)
    json_path, md_path = out / "metrics.json", out / "metrics.md"
    json_path.write_text(json.dumps(json_safe(results), indent=2))
    md_path.write_text(markdown if markdown.endswith("\n") else markdown + "\n")
    return json_path, md_path


def flat_scalars(sections: Mapping[str, Mapping[str, Mapping[str, float]]]) -> dict[str, float]:
    """``{"eval/fid": mean, "eval/fid_ci95": ci95, "eval/real/fid": ...}`` from
    ``{"metrics": {...}, "real": {...}}`` (undefined values, NaN or, read back from
    metrics.json, None, left out)."""
    scalars = {}
    for section, metrics in sections.items():
        prefix = "eval/" if section == "metrics" else f"eval/{section}/"
        for key, summary in metrics.items():
            if summary["mean"] is not None and math.isfinite(summary["mean"]):
                scalars[f"{prefix}{key}"] = summary["mean"]
                scalars[f"{prefix}{key}_ci95"] = summary["ci95"]
    return scalars


def log_results(
    loggers: Iterable[Logger], scalars: Mapping[str, float], hparams: Mapping[str, Any]
) -> None:
    """Send the config and the scalars to every logger, and close them."""
    for logger in loggers:
        with warnings.catch_warnings():  # the output folder already holds the results
            warnings.filterwarnings("ignore", message="Experiment logs directory .* exists")
            logger.log_hyperparams(dict(hparams))
            logger.log_metrics(dict(scalars), step=0)
            logger.finalize("success")


def generation_report(
    title: str,
    result: ProtocolResult,
    settings: ProtocolSettings,
    real: str,
    evaluator: MotionEvaluator,
    generated: bool = True,
) -> tuple[dict[str, Any], str]:
    """metrics.json's content and metrics.md of the generation protocol's ``result``: the
    tables (the real row first; the generated row when ``generated``, then its extra rows,
    :data:`EXTRA_TITLES`) and what it was computed over (``real``: the real motions)."""
    rows = generation_rows(title, result.real, result.metrics if generated else None, result.extra)
    scored = min(s["multimodality_classes"] for row in result.repetitions for s in row.values())
    note = (
        f" Multimodality over as few as {scored} of {evaluator.num_classes} classes (those "
        "with two or more motions in a set)."
        if scored < evaluator.num_classes
        else ""
    )
    n = settings.repetitions
    markdown = "\n".join(
        [
            f"# Evaluation: {title if generated else 'real motions'}",
            "",
            markdown_table(rows, GENERATION_COLUMNS),
            "",
            f"Mean ± 1.96 std / sqrt(n) over n = {n} repetitions (seeds 0..{n - 1}), "
            f"{settings.num_samples} motions per set. Real motions: {real}. Evaluator: "
            f"{evaluator.description}, hidden_init={evaluator.hidden_init}. Real row: two "
            f"independent draws of real motions. → : closer to the real row is better.{note}",
            "",
            "## Motion quality",
            "",
            quality_summary_table(rows),
            "",
            f"{QUALITY_DEFINITION} In brackets: the ratio to the real row.",
            *novelty_section(rows),
            *style_section(title, rows, result.styles),
        ]
    )
    results = {
        "metrics": result.metrics,
        "real": result.real,
        "num_samples": settings.num_samples,
        "repetitions": n,
        "real_motions": real,
        "evaluator": evaluator.description,
        "per_repetition": result.repetitions,
    }
    if result.extra:
        results["extra"] = result.extra
    if result.styles:
        results["styles"] = result.styles
    return results, markdown


STYLE_COLUMNS = {"style_accuracy": "Style accuracy ↑", "style_fid": "Style FID ↓"}
STYLE_NOTE = (
    "Scored by the style evaluator (a style classifier) against the styles of the first "
    "real draw, which the generated motions were asked for: the style accuracy, and the "
    "Frechet distance of the style evaluator's features, over all motions and per style "
    "(styles with fewer than 8 motions on a side left out)."
)


def style_section(
    title: str,
    rows: Mapping[str, Mapping[str, Mapping[str, float]]],
    styles: Mapping[str, Mapping[str, Any]],
) -> list[str]:
    """metrics.md's style section (empty without a style evaluator): style accuracy and
    FID per row, the FID per style, and the style accuracy of every (action, style) cell,
    generated (real)."""
    if not styles:
        return []
    names = {"real": "Real", "generated": title}
    keyed = {names.get(key, f"{title}, {EXTRA_TITLES.get(key, key)}"): key for key in styles}
    per_style = sorted({s for v in styles.values() for s in v["per_style_fid"]})
    lines = ["", "## Style", "", markdown_table(rows, STYLE_COLUMNS), "", STYLE_NOTE, ""]
    lines += ["| FID per style | " + " | ".join(per_style) + " |"]
    lines += ["| --- |" + " --- |" * len(per_style)]
    for shown, key in keyed.items():
        fids = styles[key]["per_style_fid"]
        cells = [f"{fids[s]['mean']:.3f}" if s in fids else "" for s in per_style]
        lines.append(f"| {shown} | " + " | ".join(cells) + " |")
    main = styles.get("generated", styles.get("real"))
    real = styles.get("real", {}).get("cells", {})
    style_names = sorted({s for cells in main["cells"].values() for s in cells})
    lines += [
        "",
        "Style accuracy per (action, style) cell, "
        + (
            "generated (real); motions in the cell summed over the repetitions."
            if "generated" in styles
            else "real clips."
        ),
        "",
    ]
    lines += ["| action | " + " | ".join(style_names) + " |"]
    lines += ["| --- |" + " --- |" * len(style_names)]
    for action, cells in main["cells"].items():
        shown = []
        for style in style_names:
            cell = cells.get(style)
            text = "" if cell is None else f"{cell['style_accuracy']:.2f}"
            theirs = real.get(action, {}).get(style)
            if cell is not None and theirs is not None and "generated" in styles:
                text += f" ({theirs['style_accuracy']:.2f})"
            shown.append(text)
        lines.append(f"| {action} | " + " | ".join(shown) + " |")
    return lines


# How the protocol's extra generated rows are named in tables.
EXTRA_TITLES = {"foot_locked": "with foot locking"}


def generation_rows(
    title: str,
    real: Mapping[str, Mapping[str, float]],
    generated: Mapping[str, Mapping[str, float]] | None,
    extra: Mapping[str, Mapping[str, Mapping[str, float]]] | None = None,
) -> dict[str, Mapping[str, Mapping[str, float]]]:
    """The rows of the protocol's tables: the real one, the generated one (when given) and
    its extra rows (``<title>, <what they are>``)."""
    rows: dict[str, Mapping[str, Mapping[str, float]]] = {"Real": real}
    if generated is not None:
        rows[title] = generated
    for key, summaries in (extra or {}).items():
        rows[f"{title}, {EXTRA_TITLES.get(key, key)}"] = summaries
    return rows


NOVELTY_NOTE = (
    "Median distance of each motion to its nearest training clip: in the evaluator's "
    "features, and in canonicalised joints over the first frames (root-mean-square, "
    "metres). Real: held-out clips, new motion of the same kind; a generated row well "
    "below it (a ratio under 1) replays training clips."
)


def novelty_section(rows: Mapping[str, Mapping[str, Mapping[str, float]]]) -> list[str]:
    """The novelty table's lines, when a row has novelty figures (none otherwise)."""
    if not any(key in row for row in rows.values() for key in NOVELTY_KEYS):
        return []
    return ["", "## Novelty", "", quality_summary_table(rows, NOVELTY_KEYS), "", NOVELTY_NOTE]


def forecast_report(
    name: str, result: ForecastResult, settings: Mapping[str, Any], split: str
) -> tuple[dict[str, Any], str]:
    """metrics.json's content and metrics.md of the forecasting protocol's best-of-N
    errors (``settings``: eval.py's ``eval`` node)."""
    n = int(settings["repetitions"])
    markdown = "\n".join(
        [
            f"# Forecasting: {name}",
            "",
            markdown_table({name: result.metrics}, FORECAST_COLUMNS),
            "",
            f"Metres; best of N = {settings['samples_per_input']} samples after "
            f"{settings['observed_frames']} observed frames, distance={settings['distance']}, "
            f"over {result.num_inputs} clips of the {split} split ({result.skipped} too "
            f"short, skipped). Mean ± 1.96 std / sqrt(n) over n = {n} repetitions (seeds "
            f"0..{n - 1}).",
        ]
    )
    results = {
        "metrics": result.metrics,
        "num_inputs": result.num_inputs,
        "skipped": result.skipped,
        "per_repetition": result.repetitions,
    }
    return results, markdown


SEQUENCE_COLUMNS = {
    "segment_accuracy": "Segment accuracy ↑",
    "peak_acceleration_mean": "Peak accel. at switches (m/s²) ↓",
    "peak_ratio_mean": "Peak / real p99 ↓",
    "within_2x": "Switches within 2x ↑",
}


def sequence_report(
    name: str, metrics: Mapping[str, Any], real: str, evaluator: MotionEvaluator
) -> tuple[dict[str, Any], str]:
    """metrics.json's content and metrics.md of ``eval.task=sequence``."""
    cells = " | ".join(f"{metrics[k]:.3f}" for k in SEQUENCE_COLUMNS)
    markdown = "\n".join(
        [
            f"# Sequences of actions: {name}",
            "",
            "| | " + " | ".join(SEQUENCE_COLUMNS.values()) + " |",
            "| --- |" + " --- |" * len(SEQUENCE_COLUMNS),
            f"| {name} | {cells} |",
            "",
            f"{metrics['num_sequences']} motions of {metrics['segments_per_sequence']} random "
            f"actions of {metrics['segment_frames']} frames each, made in sliding windows. "
            f"Segment accuracy: the evaluator ({evaluator.description}) on each segment less "
            "5 frames at each switch. Peak: the largest per-frame joint acceleration within 5 "
            "frames of a switch, against the 99th percentile of the real clips' "
            f"({metrics['real_acceleration_p99']:.1f} m/s², {real}).",
        ]
    )
    return {"metrics": dict(metrics), "evaluator": evaluator.description}, markdown
