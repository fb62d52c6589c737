"""Sampling speed of the GPT prior on CPU, with and without the KV cache (JSON).

    python benchmarks/sampling.py [--threads 2] [--repeats 5]

1. The paper-size prior (``model=paper``: 8 layers, 4 heads of 256, width 256, the
   autoregressive head, K = 2 codebooks of 512), batch 32, 64 latent steps:
   ``sequences_per_s`` with the cache and with full recompute at every step,
   ``speedup_kv_cache``, and the autoregressive head's cost relative to independent heads
   (same model, cached).
2. The reference README recipe (``model=official``: K = 2 codebooks of 256, independent
   heads), 32 latent steps at batch 32 and batch 1, with the cache, its steps' products in
   float32 and in bfloat16 (sampling's ``precision=bf16``), and batch 32 without the
   cache (the cost of a sampler that recomputes everything, for scale on this machine).

Weights are random (the cost does not depend on them); every timing is the best of
``--repeats`` runs, the runs of the variants interleaved so a noisy machine slows them
alike. On a CPU that only emulates bfloat16 (AVX2 only) the bf16 runs are skipped (their
figures are null) and the JSON's ``bf16`` says so; elsewhere it reads ``native``. Prints and
writes benchmarks/results/sampling.json.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import torch
from common import bf16_skipped, write_result
from omegaconf import OmegaConf

from posegpt.models.gpt import MotionGPT
from posegpt.sampling import SamplingSettings, sample_indices

ROOT = Path(__file__).resolve().parents[1]


def build(model: str, **overrides) -> MotionGPT:
    """The prior of conf/model/<model>.yaml with its VQ's K and V, 12 actions, eval mode."""
    conf = OmegaConf.to_container(
        OmegaConf.load(ROOT / "conf" / "model" / f"{model}.yaml"), resolve=True
    )
    net = {**conf["prior"], **overrides}
    net.pop("_target_")
    q = conf["vq"]["quantizer"]
    torch.manual_seed(0)
    return MotionGPT(q["num_codebooks"], q["codebook_size"], 12, **net).eval()


def runner(gpt: MotionGPT, batch: int, steps: int, use_cache: bool = True, precision: str = "32"):
    """A closure that samples (batch, steps) grids and returns its wall-clock seconds."""
    action = torch.arange(batch) % 12
    length = torch.full((batch,), 2 * steps)
    sampling = SamplingSettings(use_cache=use_cache, precision=precision)

    def run() -> float:
        start = time.perf_counter()
        sample_indices(
            gpt,
            steps,
            action,
            length,
            sampling=sampling,
            generator=torch.Generator().manual_seed(0),
        )
        return time.perf_counter() - start

    return run


def official_runs(official: MotionGPT) -> dict:
    """The cached runs of the official recipe: batch 32 and 1, in float32 and (where the
    CPU has native bfloat16) with ``precision=bf16``."""
    runs = {"batch32": runner(official, 32, 32), "batch1": runner(official, 1, 32)}
    if bf16_skipped() is None:
        runs["batch32_bf16"] = runner(official, 32, 32, precision="bf16")
        runs["batch1_bf16"] = runner(official, 1, 32, precision="bf16")
    return runs


def best_of(runs: dict, repeats: int) -> dict[str, float]:
    """Best wall-clock seconds of each closure, over interleaved repeats (after a warm-up)."""
    for run in runs.values():
        run()
    best = {name: float("inf") for name in runs}
    for _ in range(repeats):
        for name, run in runs.items():
            best[name] = min(best[name], run())
    return best


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--uncached-repeats", type=int, default=1)
    parser.add_argument(
        "--out", type=Path, default=ROOT / "benchmarks" / "results" / "sampling.json"
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    paper_ar = build("paper")
    paper_indep = build("paper", head="independent")
    paper = best_of(
        {
            "cached": runner(paper_ar, 32, 64),
            "independent": runner(paper_indep, 32, 64),
        },
        args.repeats,
    )
    paper["uncached"] = best_of(
        {"uncached": runner(paper_ar, 32, 64, False)}, args.uncached_repeats
    )["uncached"]
    official = build("official")
    off = best_of(official_runs(official), args.repeats)
    off["batch32_uncached"] = best_of(
        {"u": runner(official, 32, 32, False)}, max(args.uncached_repeats, 2)
    )["u"]
    a, m = torch.randn(2048, 2048), torch.randn(2048, 2048)
    matmul = best_of({"mm": lambda: _timed(lambda: a @ m)}, 10)["mm"]

    result = {
        "benchmark": "prior_sampling",
        "threads": args.threads,
        "dtype": "float32",
        "bf16": bf16_skipped() or "native",
        "machine": {
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "torch": torch.__version__,
        },
        "paper": {
            "batch": 32,
            "latent_steps": 64,
            "codebooks": paper_ar.num_codebooks,
            "codebook_size": paper_ar.codebook_size,
            "parameters": sum(p.numel() for p in paper_ar.parameters()),
            "seconds_cached": round(paper["cached"], 4),
            "seconds_uncached": round(paper["uncached"], 4),
            "sequences_per_s": round(32 / paper["cached"], 2),
            "sequences_per_s_uncached": round(32 / paper["uncached"], 2),
            "speedup_kv_cache": round(paper["uncached"] / paper["cached"], 2),
            "seconds_independent_heads": round(paper["independent"], 4),
            "autoregressive_vs_independent_cost": round(paper["cached"] / paper["independent"], 3),
        },
        "official": {
            "latent_steps": 32,
            "codebooks": official.num_codebooks,
            "codebook_size": official.codebook_size,
            "head": "independent",
            "batch32_s": round(off["batch32"], 4),
            "batch1_s": round(off["batch1"], 4),
            "batch32_bf16_s": _rounded(off.get("batch32_bf16")),
            "batch1_bf16_s": _rounded(off.get("batch1_bf16")),
            "batch32_uncached_s": round(off["batch32_uncached"], 4),
            "targets_s": {"batch32": 0.14, "batch1": 0.05},
            "reference_full_recompute_s": {"batch32": 1.43, "batch1": 0.17},
        },
        "matmul_2048_gflops_per_s": round(2 * 2048**3 / matmul / 1e9, 1),
    }
    write_result(result, args.out)


def _rounded(seconds: float | None) -> float | None:
    return None if seconds is None else round(seconds, 4)


def _timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


if __name__ == "__main__":
    main()
