"""Helpers the benchmark scripts share: timing, the machine's description and its matmul rate
(beside every figure, to tell a quiet run from one on a shared machine)."""

from __future__ import annotations

import os
import platform
import statistics
import time
from collections.abc import Callable

import torch


def timed(fn: Callable[[], object], repeats: int, warmup: int = 2) -> float:
    """Median wall-clock seconds of fn() over repeats, after warm-up calls."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def machine() -> dict:
    """CPU count, platform and torch version."""
    return {"cpus": os.cpu_count(), "platform": platform.platform(), "torch": torch.__version__}


def matmul_gflops() -> float:
    """GFLOP/s of a 2048 x 2048 fp32 matmul now (median of 10)."""
    a, m = torch.randn(2048, 2048), torch.randn(2048, 2048)
    return round(2 * 2048**3 / timed(lambda: a @ m, 10) / 1e9, 1)
