"""Time for the classifier to reach a validation accuracy on the synthetic data (CPU).

    python benchmarks/classifier_synthetic.py [--target 0.95] [--epochs 15] [--out FILE]

Runs ``train.py stage=classifier data=synthetic model=tiny trainer=cpu`` in a fresh
process and reads its metrics.csv: prints and writes JSON with the first epoch whose
val/accuracy reaches the target, the wall-clock seconds until then (from fit start), the
best accuracy and the whole run's time. Synthetic data generation is included when the
cache is cold (it is reported separately).
"""

from __future__ import annotations

import argparse
import csv
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import write_result

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--target", type=float, default=0.95)
    parser.add_argument("--epochs", type=int, default=15)
    parser.add_argument(
        "--out", type=Path, default=ROOT / "benchmarks" / "results" / "classifier_synthetic.json"
    )
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / "run"
        env = {
            **os.environ,
            "WANDB_MODE": "disabled",
            "POSEGPT_CACHE_DIR": str(Path(tmp) / "cache"),
        }
        gen_start = time.perf_counter()
        subprocess.run(
            [
                sys.executable,
                "-c",
                "from posegpt.data.synthetic import SyntheticDataModule as S;"
                f"S(cache_dir={str(Path(tmp) / 'cache' / 'synthetic')!r}, fps=20, seq_len=120).prepare_data()",
            ],
            check=True,
            env=env,
        )
        generation_s = time.perf_counter() - gen_start
        start = time.perf_counter()
        subprocess.run(
            [
                sys.executable,
                "train.py",
                "stage=classifier",
                "data=synthetic",
                "model=tiny",
                "trainer=cpu",
                "logger=csv",
                f"trainer.max_epochs={args.epochs}",
                f"hydra.run.dir={run}",
            ],
            cwd=ROOT,
            env=env,
            check=True,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        total_s = time.perf_counter() - start
        with open(run / "metrics.csv") as f:
            logged = list(csv.DictReader(f))
        rows = [r for r in logged if r.get("val/accuracy")]
        elapsed = {
            int(r["epoch"]): float(r["time/elapsed_s"]) for r in logged if r.get("time/elapsed_s")
        }
    reached = next((r for r in rows if float(r["val/accuracy"]) >= args.target), None)
    result = {
        "benchmark": "classifier_synthetic",
        "machine": {
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "python": platform.python_version(),
        },
        "target_val_accuracy": args.target,
        "epochs": args.epochs,
        "synthetic_generation_s": round(generation_s, 2),
        "first_epoch_reaching_target": int(reached["epoch"]) if reached else None,
        "seconds_to_target": round(elapsed[int(reached["epoch"])], 2) if reached else None,
        "best_val_accuracy": max(float(r["val/accuracy"]) for r in rows),
        "final_val_accuracy": float(rows[-1]["val/accuracy"]),
        "train_process_s": round(total_s, 2),
    }
    write_result(result, args.out)


if __name__ == "__main__":
    main()
