"""The report of ``python train.py stage=pipeline``: ``report.md`` from each stage's
results (the checkpoint passed on, its figures, the wall time, the curves), the protocol's
tables (generated vs real) and the VQ's reconstruction scores; ``summary.json`` with
every figure of it."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from posegpt.metrics.motion_quality import QUALITY_DEFINITION
from posegpt.metrics.reconstruction import reconstruction_scalars
from posegpt.reports.eval_results import (
    GENERATION_COLUMNS,
    flat_scalars,
    generation_rows,
    json_safe,
    novelty_section,
    style_section,
)
from posegpt.reports.reconstruction import quality_rows
from posegpt.reports.tables import markdown_table, quality_summary_table, quality_table
from posegpt.utils.filenames import slug

# Curves per stage: one panel per group of keys.
PANELS = {
    "classifier": [["train/loss", "val/loss"], ["train/accuracy", "val/accuracy"]],
    "style_classifier": [["train/loss", "val/loss"], ["train/accuracy", "val/accuracy"]],
    "vq": [
        ["train/loss", "val/loss"],
        ["val/mpjpe_mm", "val/mpjpe_aligned_mm", "val/root_mm"],
        ["val/codebook_usage"],
    ],
    "prior": [
        ["train/loss", "val/loss"],
        ["val/fid"],
        ["val/token_accuracy", "val/accuracy_generated"],
    ],
}
# What the report shows of each stage, at the epoch of the checkpoint passed on.
REPORTED = {
    "classifier": ["val/accuracy", "val/loss", "test/accuracy"],
    "style_classifier": ["val/accuracy", "val/loss", "test/accuracy"],
    "vq": [
        "val/mpjpe_mm",
        "val/mpjpe_aligned_mm",
        "val/root_mm",
        "val/codebook_usage",
        "val/perplexity",
    ],
    "prior": [
        "val/loss",
        "val/token_accuracy",
        "val/perplexity",
        "val/fid",
        "val/accuracy_generated",
    ],
}
TITLES = {
    "classifier": "Classifier (the evaluator)",
    "style_classifier": "Style classifier (the style evaluator)",
    "vq": "VQ auto-encoder",
    "prior": "GPT prior",
}


@dataclass
class StageRun:
    """A trained stage: its run dir, the checkpoint passed on (the best, else the last),
    the epoch it was saved at, the values logged in that epoch (plus test metrics), the
    wall time and the rows of its metrics.csv (none without a CSV logger)."""

    name: str
    run_dir: Path
    checkpoint: Path
    epoch: int
    metrics: dict[str, float]
    seconds: float
    rows: list[dict[str, float]]


def _format(value: float | None) -> str:
    if value is None:
        return "-"
    return f"{value:.4g}"


def _last_logged(rows: list[dict[str, float]], key: str) -> tuple[int, float]:
    """The epoch and value of the last row that logged ``key``."""
    row = max((r for r in rows if key in r), key=lambda r: (r.get("step", 0), r.get("epoch", 0)))
    return int(row.get("epoch", -1)), row[key]


def _relative(path: Path, out: Path) -> str:
    return path.resolve().relative_to(out.resolve()).as_posix()


def write_report(
    out: Path,
    setting: str,
    stages: Mapping[str, StageRun],
    results: Mapping[str, Any],
    reconstruction: Mapping[str, Any],
    plots: Mapping[str, Path],
    timings: Mapping[str, float],
    class_names: Sequence[str] = (),
) -> Path:
    """``<out>/report.md``: the protocol's tables (``results``: generated vs real, and the
    motion quality of both), the motion quality of the VQ's reconstructions against their
    clips (``reconstruction``: eval.py's results on the VQ), each stage's figures at the
    checkpoint passed on, the wall times, the curves and the sample GIFs of
    ``<out>/samples`` (named after ``class_names``). ``setting`` opens the page (the
    data, model and seed)."""
    lines = [
        "# PoseGPT pipeline",
        "",
        f"{setting}. Each stage feeds the next: the "
        "classifier is the evaluator, the VQ's checkpoint the prior's `vq_ckpt`; the "
        "checkpoint passed on is each stage's best by its monitored metric. Settings: "
        "`config.yaml` (and each stage's own).",
        "",
        "## Generated vs real",
        "",
        markdown_table(
            generation_rows("PoseGPT", results["real"], results["metrics"], results.get("extra")),
            GENERATION_COLUMNS,
        ),
        "",
        f"{results['num_samples']} motions per set, mean ± 1.96 std / sqrt(n) over "
        f"n = {results['repetitions']} repetitions; real motions: {results['real_motions']}; "
        f"evaluator: {results['evaluator']}. Real row: two independent draws of real clips. "
        "Details: [eval/metrics.md](eval/metrics.md), [eval/metrics.json](eval/metrics.json).",
        "",
        "### Motion quality",
        "",
        quality_summary_table(
            generation_rows("PoseGPT", results["real"], results["metrics"], results.get("extra"))
        ),
        "",
        f"{QUALITY_DEFINITION} In brackets: the ratio to the real row.",
        *novelty_section({"Real": results["real"], "PoseGPT": results["metrics"]}),
        *style_section(
            "PoseGPT",
            generation_rows("PoseGPT", results["real"], results["metrics"], results.get("extra")),
            results.get("styles", {}),
        ),
        "",
        "## Reconstructed vs real",
        "",
        quality_table(quality_rows(reconstruction)),
        "",
        f"The VQ's reconstructions of the {reconstruction['num_clips']} clips of the "
        f"{reconstruction['split']} split: MPJPE {reconstruction['mpjpe_mm']:.1f} mm, "
        f"pelvis-aligned {reconstruction['mpjpe_aligned_mm']:.1f} mm, root "
        f"{reconstruction['root_mm']:.1f} mm, codebook usage "
        f"{reconstruction['codebook_usage']:.2f}. "
        "→ : closer to the real clips is better. Details: "
        "[reconstruction/metrics.md](reconstruction/metrics.md).",
        "",
        "## Stages",
        "",
        "| step | wall time | output |",
        "| --- | --- | --- |",
    ]
    for name, run in stages.items():
        lines.append(
            f"| {name} | {run.seconds:.0f} s | `{_relative(run.checkpoint, out)}` "
            f"(epoch {run.epoch}) |"
        )
    lines += [
        f"| evaluation | {timings['evaluation']:.0f} s | `eval/metrics.json` |",
        f"| reconstruction | {timings['reconstruction']:.0f} s | `reconstruction/metrics.json` |",
        f"| samples | {timings['samples']:.0f} s | `samples/` |",
        f"| total | {timings['total']:.0f} s | |",
        "",
    ]
    for name, run in stages.items():
        cells = {}
        for key in REPORTED[name]:
            if key in run.metrics:
                cells[key] = _format(run.metrics[key])
            elif any(key in row for row in run.rows):  # not logged in that epoch
                epoch, value = _last_logged(run.rows, key)
                cells[key] = f"{_format(value)} (epoch {epoch})"
        lines += [
            f"### {TITLES[name]}",
            "",
            f"At epoch {run.epoch} (the checkpoint passed on):",
            "",
            "| " + " | ".join(f"`{k}`" for k in cells) + " |",
            "|" + " --- |" * len(cells),
            "| " + " | ".join(cells.values()) + " |",
            "",
        ]
        if name == "vq":
            lines += [
                "`val/mpjpe_mm`: mean joint error of the reconstruction in millimetres; "
                "`val/mpjpe_aligned_mm`: the same with each frame's pelvis aligned (the pose "
                "alone); `val/root_mm`: the error of the pelvis (the trajectory alone); "
                "`val/codebook_usage`: fraction of codes used over the validation set.",
                "",
            ]
    lines += ["## Training curves", ""]
    if plots:
        lines += [f"![{name}]({_relative(path, out)})" for name, path in plots.items()]
    else:
        lines.append("No curves: the stages logged no `metrics.csv` (use logger=csv or wandb).")
    lines += ["", "## Samples", ""]
    by_action: dict[str, list[Path]] = {}
    names = {slug(name): name for name in class_names}
    for path in sorted((out / "samples").glob("sample_*.*")):
        if path.suffix in (".gif", ".mp4"):
            action = path.stem.split("_", 2)[2]  # sample.py's sample_<i>_<slug of label>
            by_action.setdefault(names.get(action, action), []).append(path)
    if by_action:
        lines += [
            "Generated by the prior for each action ([samples/samples.npz](samples/samples.npz) "
            "holds them all):",
            "",
            "| action | samples |",
            "| --- | --- |",
        ]
        for action, paths in by_action.items():
            cells = " ".join(
                f"[![{action}]({_relative(p, out)})]({_relative(p, out)})"
                if p.suffix == ".gif"
                else f"[{p.name}]({_relative(p, out)})"
                for p in paths
            )
            lines.append(f"| {action} | {cells} |")
    else:
        lines.append("No renderings (pipeline.samples_per_action=0 or samples.render=none).")
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def write_summary(
    out: Path,
    stages: Mapping[str, StageRun],
    results: Mapping[str, Any],
    reconstruction: Mapping[str, Any],
    timings: Mapping[str, float],
) -> dict[str, float]:
    """``<out>/summary.json``: the checkpoints, wall times and figures of the report;
    returns the figures (``eval/<metric>``, ``eval/real/<metric>``,
    ``reconstruction/<metric>``, ``<stage>/<metric>``)."""
    scalars = flat_scalars(
        {"metrics": results["metrics"], "real": results["real"], **results.get("extra", {})}
    )
    scalars.update(
        {f"reconstruction/{k}": v for k, v in reconstruction_scalars(reconstruction).items()}
    )
    for name, run in stages.items():
        scalars.update({f"{name}/{k}": v for k, v in run.metrics.items()})
    summary = {
        "run_dir": str(out),
        "report": str(out / "report.md"),
        "checkpoints": {name: str(run.checkpoint) for name, run in stages.items()},
        "seconds": dict(timings),
        "metrics": scalars,
    }
    (out / "summary.json").write_text(json.dumps(json_safe(summary), indent=2))
    return scalars
