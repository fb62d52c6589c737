"""Preparation throughput of data=babel on generated AMASS files (JSON).

    python benchmarks/prepare.py [--files 2000] [--seconds 10] [--fps 120] [--threads 2]

Writes ``--files`` AMASS SMPL-H npz files of ``--seconds`` s at ``--fps`` (smooth random
motion, z-up, the exact AMASS keys) with a BABEL train.json labelling each with three
overlapping frame segments, then times a cold preparation (read, SMPL-H -> SMPL 24, z-up
-> y-up, resample to 30 fps, cut into 64-frame multi-hot chunks, validate, write the
cache), the check that finds the cache up to date, and reading the train split back.
Prints and writes JSON (benchmarks/results/prepare.json) with clips and files per second.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from common import write_result

from posegpt.data.babel import BabelDataModule

ROOT = Path(__file__).resolve().parents[1]
SEGMENTS = ((0.0, 0.4, ["walk"]), (0.35, 0.6, ["walk", "turn"]), (0.6, 1.0, ["stand"]))


def smooth_noise(rng: np.random.Generator, frames: int, dims: int, scale: float) -> np.ndarray:
    """Slowly varying values: a random walk, low-passed by a moving average."""
    walk = np.cumsum(rng.standard_normal((frames + 30, dims)) * scale, axis=0)
    kernel = np.ones(30) / 30
    return np.stack(
        [np.convolve(walk[:, d], kernel, mode="valid")[:frames] for d in range(dims)], 1
    )


def write_dataset(
    base: Path, files: int, seconds: float, fps: float, seed: int
) -> tuple[Path, Path]:
    """``files`` AMASS SMPL-H npz under base/amass and their BABEL train.json / val.json."""
    rng = np.random.default_rng(seed)
    frames = round(seconds * fps)
    amass, babel = base / "amass", base / "babel"
    records = {}
    for i in range(files):
        feat_p = f"BENCH/BENCH/{i // 100:03d}/{i:05d}_poses.npz"
        path = amass / feat_p
        path.parent.mkdir(parents=True, exist_ok=True)
        poses = smooth_noise(rng, frames, 156, 0.01)
        poses[:, 0] += np.pi / 2  # stand up in AMASS's z-up frame
        trans = smooth_noise(rng, frames, 3, 0.002) + np.array([0.0, 0.0, 0.9])
        np.savez(
            path,
            trans=trans,
            gender=np.array("female"),
            mocap_framerate=np.array(fps),
            betas=rng.standard_normal(16),
            dmpls=rng.standard_normal((frames, 8)),
            poses=poses,
        )
        labels = [
            {
                "raw_label": " ".join(cats),
                "proc_label": " ".join(cats),
                "seg_id": f"{i}-{j}",
                "act_cat": cats,
                "start_t": lo * seconds,
                "end_t": hi * seconds,
            }
            for j, (lo, hi, cats) in enumerate(SEGMENTS)
        ]
        ann = {"babel_lid": str(i), "anntr_id": "bench", "mul_act": True}
        records[str(i)] = {
            "babel_sid": i,
            "url": "",
            "feat_p": feat_p,
            "dur": seconds,
            "seq_ann": {**ann, "labels": [dict(labels[0])]},
            "frame_ann": {**ann, "labels": labels},
        }
    babel.mkdir(parents=True, exist_ok=True)
    (babel / "train.json").write_text(json.dumps(records))
    (babel / "val.json").write_text(json.dumps(dict(list(records.items())[:1])))
    return babel, amass


def datamodule(babel: Path, amass: Path, cache: Path) -> BabelDataModule:
    return BabelDataModule(
        root=str(babel),
        amass_root=str(amass),
        cache_dir=str(cache),
        fps=30.0,
        seq_len=64,
        min_frames=16,
    )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--files", type=int, default=2000)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--fps", type=float, default=120.0)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--workdir", type=Path, default=None, help="default: a temporary folder")
    parser.add_argument(
        "--out", type=Path, default=ROOT / "benchmarks" / "results" / "prepare.json"
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    logging.basicConfig(level=logging.INFO, format="%(message)s")

    with tempfile.TemporaryDirectory(dir=args.workdir) as tmp:
        base = Path(tmp)
        start = time.perf_counter()
        babel, amass = write_dataset(base, args.files, args.seconds, args.fps, seed=0)
        generate_s = time.perf_counter() - start

        start = time.perf_counter()
        dm = datamodule(babel, amass, base / "cache")
        dm.prepare_data()
        prepare_s = time.perf_counter() - start
        summary = json.loads(dm.summary_path.read_text())

        start = time.perf_counter()
        datamodule(babel, amass, base / "cache").prepare_data()
        check_s = time.perf_counter() - start
        start = time.perf_counter()
        clips = datamodule(babel, amass, base / "cache").load_split("train")
        load_s = time.perf_counter() - start
        cache_mb = dm.cache_path.stat().st_size / 2**20

    kept = summary["splits"]["train"]["kept"]
    result = {
        "files": args.files,
        "seconds_per_file": args.seconds,
        "source_fps": args.fps,
        "target_fps": 30.0,
        "clips": kept,
        "frames": summary["splits"]["train"]["frames"],
        "prepare_s": round(prepare_s, 2),
        "clips_per_s": round(kept / prepare_s, 1),
        "files_per_s": round(args.files / prepare_s, 1),
        "up_to_date_check_s": round(check_s, 3),
        "load_train_split_s": round(load_s, 3),
        "loaded_clips": len(clips),
        "cache_mb": round(cache_mb, 1),
        "generate_s": round(generate_s, 1),
        "threads": args.threads,
        "cpu": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "torch": torch.__version__,
        "numpy": np.__version__,
    }
    write_result(result, args.out)


if __name__ == "__main__":
    main()
