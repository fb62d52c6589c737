"""The markdown of a VQ's reconstruction results
(:class:`posegpt.metrics.reconstruction.ReconstructionScore`): errors per class, codebook
use, and the motion quality of the clips and of their reconstructions."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from posegpt.metrics.motion_quality import QUALITY_DEFINITION, QUALITY_KEYS
from posegpt.metrics.reconstruction import ERRORS
from posegpt.reports.tables import quality_table


def quality_rows(results: Mapping[str, Any]) -> dict[str, dict[str, float]]:
    """The motion quality of a VQ's reconstruction results (``real_<key>`` for the clips,
    ``<key>`` for their reconstructions) as rows of :func:`quality_table`."""
    return {
        "Real clips": {k: results[f"real_{k}"] for k in QUALITY_KEYS},
        "Reconstructed": {k: results[k] for k in QUALITY_KEYS},
    }


def per_class_table(results: dict[str, Any], class_names: Sequence[str]) -> str:
    """Markdown: one row per class that has clips, then the whole split."""
    lines = [
        "| class | clips | MPJPE (mm) ↓ | pelvis-aligned (mm) ↓ | root (mm) ↓ |",
        "| --- | --- | --- | --- | --- |",
    ]
    for name in class_names:
        row = results["per_class"][name]
        if row["clips"]:
            cells = [f"{row[f'{k}_mm']:.1f}" for k in ERRORS]
            lines.append(f"| {name} | {row['clips']} | " + " | ".join(cells) + " |")
    cells = [f"{results[f'{k}_mm']:.1f}" for k in ERRORS]
    lines.append(f"| all | {results['num_clips']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def reconstruction_report(results: dict[str, Any], class_names: Sequence[str], split: str) -> str:
    """Markdown of a VQ's results on ``split``: the per-class errors, the codebook use, and
    the motion quality of the clips and of their reconstructions."""
    markdown = per_class_table(results, class_names) + (
        f"\n\nCodebook usage {results['codebook_usage']:.3f}, perplexity "
        f"{results['perplexity']:.1f} ({results['num_frames']} frames of {results['num_clips']} "
        f"clips, split {split})."
    )
    if results["bypass"]:
        markdown += " Quantizer bypassed (model.vq.quantizer.bypass=true): no quantization."
    return markdown + (
        f"\n\n{quality_table(quality_rows(results))}\n\n{QUALITY_DEFINITION} Closer to the "
        "real clips is better; in brackets the ratio to them."
    )
