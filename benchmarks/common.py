"""Helpers the benchmark scripts share: timing, the machine's description and its matmul rate
(beside every figure, to tell a quiet run from one on a shared machine)."""

from __future__ import annotations

import json
import os
import platform
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import torch

from posegpt.utils.precision import bf16_emulated


def timed(
    fn: Callable[[], object],
    repeats: int,
    warmup: int = 2,
    reduce: Callable[[list[float]], float] = statistics.median,
) -> float:
    """Wall-clock seconds of fn() over repeats, after warm-up calls: their median, or what
    ``reduce`` makes of them (``min``: the best run)."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return reduce(times)


def machine() -> dict:
    """CPU count, platform and torch version."""
    return {"cpus": os.cpu_count(), "platform": platform.platform(), "torch": torch.__version__}


def matmul_gflops(dtype: torch.dtype = torch.float32) -> float:
    """GFLOP/s of a 2048 x 2048 matmul in ``dtype`` now (median of 10)."""
    a, m = torch.randn(2048, 2048, dtype=dtype), torch.randn(2048, 2048, dtype=dtype)
    return round(2 * 2048**3 / timed(lambda: a @ m, 10) / 1e9, 1)


def bf16_skipped() -> str | None:
    """Why this machine's bfloat16 timings are skipped, for the JSON (None: they run). A
    CPU that only emulates bf16 is far slower per product than in float32, so its bf16
    runs would take hours and time nothing a user should run there."""
    if not bf16_emulated("cpu"):
        return None
    return (
        "skipped: bfloat16 is emulated on this CPU (torch.ops.mkldnn."
        "_is_mkldnn_bf16_supported() is False), hundreds of times slower than float32"
    )


def bf16_matmul_gflops() -> float | None:
    """GFLOP/s of a 2048 x 2048 bf16 matmul now; None where bf16 is emulated."""
    return None if bf16_skipped() else matmul_gflops(torch.bfloat16)


def write_result(result: dict, out: Path) -> None:
    """Print a benchmark's figures as JSON and write them to ``out`` (its folder made)."""
    text = json.dumps(result, indent=2)
    print(text)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text + "\n")
