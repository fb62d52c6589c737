"""The real-motion run: every stage on the full Bandai-Namco Dataset-2, timed and scored.

    python benchmarks/real_motion.py [--run DIR] [--out FILE] [overrides ...]

Runs ``python train.py experiment=real_motion`` (classifier, VQ, prior, evaluation,
reconstruction, samples on real motion capture retargeted to SMPL; the data must be in
``data/``, see the README's Bandai-Namco section) in a fresh process, or with ``--run``
reads a finished run's folder instead, and writes the figures the issue asks for to JSON
(``benchmarks/results/real_motion.json``): the wall time (whole and per stage), the
classifier's test accuracy on real clips, the generated motions' accuracy, FID and
diversity, the motion quality (skating ratio, foot sliding, floating, penetration,
acceleration, jerk) of real, reconstructed and generated motions with the generated /
real ratios, the novelty of generated and real test motions, the reconstruction errors
(full, pelvis-aligned, root) and codebook usage, beside the machine and its matmul rate.
Extra arguments are passed to train.py as overrides.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from common import machine, matmul_gflops, write_result

ROOT = Path(__file__).resolve().parents[1]
BUDGET_S = 3600.0

# name in the JSON -> key of the run's summary.json metrics
FIGURES = {
    "classifier_test_accuracy": "classifier/test/accuracy",
    "generated_accuracy": "eval/accuracy",
    "real_accuracy": "eval/real/accuracy",
    "generated_fid": "eval/fid",
    "real_fid": "eval/real/fid",
    "generated_diversity": "eval/diversity",
    "real_diversity": "eval/real/diversity",
    "generated_multimodality": "eval/multimodality",
    "real_multimodality": "eval/real/multimodality",
    "reconstruction_mpjpe_mm": "reconstruction/mpjpe_mm",
    "reconstruction_mpjpe_aligned_mm": "reconstruction/mpjpe_aligned_mm",
    "reconstruction_root_mm": "reconstruction/root_mm",
    "codebook_usage": "reconstruction/codebook_usage",
}
# The motion quality (posegpt.metrics.motion_quality) and novelty figures, each for the
# generated motions, the real draws, the reconstructions and the real test clips.
QUALITY = (
    "skating_ratio",
    "foot_sliding_cm_s",
    "floating_fraction",
    "penetration_fraction",
    "acceleration_m_s2",
    "jerk_m_s3",
    "contact_fraction",
)
NOVELTY = ("novelty_features", "novelty_joints_m")
for _key in (*QUALITY, *NOVELTY):
    FIGURES[f"generated_{_key}"] = f"eval/{_key}"
    FIGURES[f"real_{_key}"] = f"eval/real/{_key}"
for _key in QUALITY:
    FIGURES[f"reconstructed_{_key}"] = f"reconstruction/{_key}"
    FIGURES[f"real_test_clips_{_key}"] = f"reconstruction/real_{_key}"


def cpu_model() -> str | None:
    """The CPU's model name (Linux), so figures from different hosts can be told apart."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return None
    return next((line.split(":", 1)[1].strip() for line in lines if "model name" in line), None)


def figures(run: Path) -> dict:
    """The figures of a finished run folder (its summary.json)."""
    summary = json.loads((run / "summary.json").read_text())
    metrics = summary["metrics"]
    out = {name: metrics.get(key) for name, key in FIGURES.items()}
    for key in (*QUALITY, *NOVELTY):  # generated against the real draws: closer to 1 is better
        real, generated = out[f"real_{key}"], out[f"generated_{key}"]
        out[f"{key}_vs_real"] = generated / real if real and generated is not None else None
    out["stage_seconds"] = {k: round(v, 1) for k, v in summary["seconds"].items()}
    out["report"] = str(run / "report.md")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--run", type=Path, help="a finished run folder to read instead")
    parser.add_argument(
        "--out", type=Path, default=ROOT / "benchmarks" / "results" / "real_motion.json"
    )
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()
    result = {
        "machine": {**machine(), "cpu": cpu_model()},
        "matmul_gflops_fp32_before": matmul_gflops(),
    }
    if args.run is None:
        run = ROOT / "logs" / "benchmarks" / f"real_motion-{time.strftime('%Y%m%d_%H%M%S')}"
        start = time.perf_counter()
        subprocess.run(
            [
                sys.executable,
                "train.py",
                "experiment=real_motion",
                f"hydra.run.dir={run}",
                *args.overrides,
            ],
            check=True,
            cwd=ROOT,
            env={**os.environ, "WANDB_MODE": os.environ.get("WANDB_MODE", "disabled")},
        )
        result["wall_s"] = round(time.perf_counter() - start, 1)
        result["within_budget"] = result["wall_s"] <= BUDGET_S
        result["overrides"] = args.overrides
    else:
        run = args.run
    result.update(figures(run))
    result["matmul_gflops_fp32_after"] = matmul_gflops()
    write_result(result, args.out)


if __name__ == "__main__":
    main()
