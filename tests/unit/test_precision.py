"""bfloat16 where the CPU only emulates it (AVX2 only): training and sampling fall back to
float32 with a warning, the benchmarks skip their bf16 timings and say so. The host of
these tests has native bf16, so the detection is mocked."""

import importlib.util
import json
import sys
from types import ModuleType

import pytest
import torch

from posegpt.models.gpt import MotionGPT
from posegpt.sampling import SamplingSettings, sample_indices
from posegpt.utils import precision
from tests.conftest import ROOT

BENCHMARKS = ROOT / "benchmarks"


def script(name: str) -> ModuleType:
    """A benchmark script as a module (they import their ``common`` from their folder)."""
    if str(BENCHMARKS) not in sys.path:
        sys.path.append(str(BENCHMARKS))
    spec = importlib.util.spec_from_file_location(f"benchmark_{name}", BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


common, train_step, sampling_benchmark = (script(n) for n in ("common", "train_step", "sampling"))


@pytest.fixture
def emulated(monkeypatch):
    """A CPU without native bfloat16."""
    monkeypatch.setattr(precision, "cpu_bf16_native", lambda: False)


def test_detection_reads_onednn():
    assert precision.cpu_bf16_native() == bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())


@pytest.mark.parametrize("accelerator", ["cpu", "auto"])
def test_bf16_training_falls_back_to_float32_where_emulated(emulated, accelerator, monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.warns(RuntimeWarning, match="trainer.precision=bf16-mixed.*no native bfloat16"):
        assert precision.training_precision("bf16-mixed", accelerator) == "32-true"
    with pytest.warns(RuntimeWarning, match="trainer.precision=bf16-true"):
        assert precision.training_precision("bf16-true", accelerator) == "32-true"


def test_training_precision_is_kept_otherwise(monkeypatch, recwarn):
    monkeypatch.setattr(precision, "cpu_bf16_native", lambda: True)  # a CPU with native bf16
    assert precision.training_precision("bf16-mixed", "cpu") == "bf16-mixed"
    monkeypatch.setattr(precision, "cpu_bf16_native", lambda: False)
    assert precision.training_precision("bf16-mixed", "gpu") == "bf16-mixed"
    assert precision.training_precision("32-true", "cpu") == "32-true"
    assert precision.training_precision(32, "cpu") == 32
    assert precision.training_precision("16-mixed", "cpu") == "16-mixed"
    assert not recwarn.list


def tiny_gpt() -> MotionGPT:
    torch.manual_seed(0)
    return MotionGPT(
        2, 16, 5, width=32, num_layers=2, heads=2, head_dim=8, ff_dim=64, dropout=0.0
    ).eval()


def test_bf16_sampling_falls_back_to_float32_where_emulated(emulated):
    gpt = tiny_gpt()
    action, length = torch.tensor([0, 3]), torch.tensor([20, 20])

    def draw(setting: str) -> torch.Tensor:
        generator = torch.Generator().manual_seed(0)
        sampling = SamplingSettings(precision=setting)
        return sample_indices(gpt, 10, action, length, sampling=sampling, generator=generator)

    with pytest.warns(RuntimeWarning, match="precision=bf16.*no native bfloat16"):
        fallback = draw("bf16")
    assert torch.equal(fallback, draw("32"))


def test_benchmarks_skip_bf16_where_emulated(emulated, tmp_path, monkeypatch):
    assert common.bf16_skipped() is not None and "emulated" in common.bf16_skipped()
    assert common.bf16_matmul_gflops() is None
    out = tmp_path / "step.json"
    monkeypatch.setattr(
        sys, "argv", ["train_step.py", "--precision", "bf16-mixed", "--out", str(out)]
    )
    train_step.main()
    result = json.loads(out.read_text())
    assert result["bf16"] == common.bf16_skipped()
    assert "train_step_s" not in result and result["precision"] == "bf16-mixed"
    runs = sampling_benchmark.official_runs(tiny_gpt())
    assert set(runs) == {"batch32", "batch1"}


@pytest.mark.skipif(
    not precision.cpu_bf16_native(),
    reason="this CPU emulates bfloat16 (test_benchmarks_skip_bf16_where_emulated covers it)",
)
def test_benchmarks_time_bf16_where_native():
    assert common.bf16_skipped() is None
    runs = sampling_benchmark.official_runs(tiny_gpt())
    assert set(runs) == {"batch32", "batch1", "batch32_bf16", "batch1_bf16"}


def test_train_py_takes_the_fallback(emulated, compose_cfg):
    from posegpt.cli.train import train
    from tests.conftest import TINY_CLASSIFIER

    overrides = [
        *TINY_CLASSIFIER,
        "trainer.precision=bf16-mixed",
        "trainer.max_steps=1",
        "trainer.limit_val_batches=1",
    ]
    with pytest.warns(RuntimeWarning, match="trainer.precision=bf16-mixed.*float32 instead"):
        train(compose_cfg("train", overrides))
