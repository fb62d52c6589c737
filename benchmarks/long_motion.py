"""Long motion on the CPU: a minute of motion, and a batch of ten-second action sequences (JSON).

    python benchmarks/long_motion.py [--threads 2] [--repeats 3]

The paper-size prior and VQ (``model=paper``: its prior trained on 64-frame crops, so its
sliding windows are 64 frames with 32 of context; the VQ downsamples by 2), random weights
(the cost does not depend on them), float32, KV cache on:

1. ``minute``: 1200 frames at 20 fps of one action, batch 1;
2. ``sequences``: 32 motions of 200 frames (ten seconds), each three actions of about
   3.3 s, a new window at every switch.

Every timing is the best of ``--repeats`` runs, with the machine's matmul rate beside it.
The target: a minute of motion in at most 10 s on 2 cores. Prints and writes
benchmarks/results/long_motion.json.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch
from common import machine, matmul_gflops, timed
from omegaconf import OmegaConf

from posegpt.models.gpt import MotionGPT
from posegpt.models.vq import MotionVQ
from posegpt.sampling.long import generate_long, window_plan

ROOT = Path(__file__).resolve().parents[1]
FPS = 20.0


def models() -> tuple[MotionGPT, MotionVQ, int]:
    """The paper-size prior (12 actions) and VQ, eval mode, and the prior's crop length."""
    conf = OmegaConf.to_container(
        OmegaConf.load(ROOT / "conf" / "model" / "paper.yaml"), resolve=True
    )
    torch.manual_seed(0)
    vq_net = {k: v for k, v in conf["vq"].items() if k != "_target_"}
    vq = MotionVQ(**vq_net).eval()
    prior = {k: v for k, v in conf["prior"].items() if k != "_target_"}
    q = conf["vq"]["quantizer"]
    gpt = MotionGPT(q["num_codebooks"], q["codebook_size"], 12, **prior).eval()
    return gpt, vq, int(conf["prior_optim"]["seq_len"])


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--out", type=Path, default=ROOT / "benchmarks" / "results" / "long_motion.json"
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    gpt, vq, window = models()
    context = window // 2

    def run(labels: torch.Tensor) -> None:
        generate_long(
            gpt,
            vq,
            labels,
            labels.shape[1],
            window=window,
            context=context,
            generator=torch.Generator().manual_seed(0),
        )

    minute = torch.zeros(1, 1200, dtype=torch.long)
    thirds = torch.tensor([0] * 67 + [3] * 67 + [7] * 66)
    sequences = torch.stack([(thirds + i) % 12 for i in range(32)])
    minute_s = timed(lambda: run(minute), args.repeats, warmup=1, reduce=min)
    sequences_s = timed(lambda: run(sequences), args.repeats, warmup=1, reduce=min)
    result = {
        "benchmark": "long_motion",
        "model": "paper",
        "threads": args.threads,
        "dtype": "float32",
        "window_frames": window,
        "context_frames": context,
        "minute": {
            "frames": 1200,
            "fps": FPS,
            "batch": 1,
            "windows": len(window_plan(1200, window, context, [])),
            "seconds": round(minute_s, 3),
            "realtime_factor": round(60.0 / minute_s, 2),
            "target_s": 10.0,
        },
        "sequences": {
            "batch": 32,
            "frames": 200,
            "actions_per_sequence": 3,
            "windows": len(window_plan(200, window, context, [67, 134])),
            "seconds": round(sequences_s, 3),
            "motion_seconds_per_s": round(32 * 10.0 / sequences_s, 1),
        },
        "machine": machine(),
        "matmul_2048_gflops_per_s": matmul_gflops(),
    }
    print(json.dumps(result, indent=2))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
