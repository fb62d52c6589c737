"""bfloat16 on the CPU: native (AVX512-BF16, AMX) or emulated (AVX2 only).

Where oneDNN has no native bfloat16 kernels (``torch.ops.mkldnn._is_mkldnn_bf16_supported()``
is False, e.g. an AVX2-only AMD EPYC host), torch emulates bf16 products, far slower
than float32's (benchmarks/RESULTS.md). ``trainer.precision=bf16-*`` and
sampling's ``precision=bf16`` would crawl, so on such a CPU both
run in float32 instead, with a warning that says why.
"""

from __future__ import annotations

import warnings

import torch


def cpu_bf16_native() -> bool:
    """Whether this CPU multiplies bfloat16 natively (oneDNN's own check)."""
    return bool(
        torch.backends.mkldnn.is_available() and torch.ops.mkldnn._is_mkldnn_bf16_supported()
    )


def bf16_emulated(device: str | torch.device) -> bool:
    """Whether bfloat16 products on ``device`` are emulated (a CPU without native bf16)."""
    return torch.device(device).type == "cpu" and not cpu_bf16_native()


def warn_bf16_fallback(setting: str) -> None:
    """Say that ``setting`` (e.g. ``precision=bf16``) runs in float32 on this CPU, and why."""
    warnings.warn(
        f"{setting}: this CPU has no native bfloat16 (torch.ops.mkldnn."
        "_is_mkldnn_bf16_supported() is False, e.g. AVX2 only), where bf16 products are "
        "emulated hundreds of times slower than float32; running in float32 instead",
        RuntimeWarning,
        stacklevel=3,
    )


def _runs_on_cpu(accelerator: str) -> bool:
    """Whether Lightning runs ``trainer.accelerator`` on the CPU."""
    if accelerator == "auto":
        mps = getattr(torch.backends, "mps", None)
        return not torch.cuda.is_available() and not (mps is not None and mps.is_available())
    return accelerator == "cpu"


def training_precision(precision: str | int, accelerator: str) -> str | int:
    """``trainer.precision`` as configured, or ``'32-true'`` (with the warning) for a bf16
    setting on a CPU that only emulates bfloat16."""
    bf16 = str(precision).startswith("bf16")
    if bf16 and _runs_on_cpu(str(accelerator)) and bf16_emulated("cpu"):
        warn_bf16_fallback(f"trainer.precision={precision}")
        return "32-true"
    return precision
