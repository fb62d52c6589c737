"""The Dashboard callback on its own: per-codebook usage for every logger, histograms on
rank 0 only, counts summed over two gloo processes, wide codebooks rebinned."""

from __future__ import annotations

import os
from types import SimpleNamespace

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp
from lightning.pytorch.loggers import WandbLogger

from posegpt.metrics.codebook import CodebookUsage
from posegpt.models.quantizer import codebook_perplexity
from posegpt.tracking.dashboards import Dashboard, code_histogram
from tests.unit.test_metrics_ddp import _free_port


class _Experiment:
    """Stands in for a wandb run: keeps what is logged."""

    def __init__(self) -> None:
        self.logged: list[dict] = []

    def log(self, values: dict) -> None:
        self.logged.append(values)


class _Stage(torch.nn.Module):
    """A stage with a codebook usage metric, keeping what it is asked to log."""

    def __init__(self, codebook_size: int) -> None:
        super().__init__()
        self.val_usage = CodebookUsage(2, codebook_size)
        self.scalars: dict[str, float] = {}

    def log(self, key: str, value: torch.Tensor) -> None:
        self.scalars[key] = float(value)


def _validation_end(stage: _Stage, rank_zero: bool) -> _Experiment:
    experiment = _Experiment()
    trainer = SimpleNamespace(
        sanity_checking=False,
        is_global_zero=rank_zero,
        global_step=7,
        loggers=[WandbLogger(experiment=experiment)],
    )
    Dashboard().on_validation_epoch_end(trainer, stage)
    return experiment


@pytest.mark.parametrize("rank_zero", [True, False])
def test_histograms_on_rank_zero_only_and_wide_codebooks_rebinned(rank_zero):
    stage = _Stage(codebook_size=1000)
    indices = torch.randint(0, 1000, (4, 50, 2))
    stage.val_usage.update(indices, torch.ones(4, 50, dtype=torch.bool))
    experiment = _validation_end(stage, rank_zero)
    counts = stage.val_usage.counts
    used, perplexity = (counts > 0).double().mean(1), codebook_perplexity(counts)
    assert stage.scalars == {
        **{f"val/codebook_usage/{k}": pytest.approx(float(used[k])) for k in (0, 1)},
        **{f"val/codebook_perplexity/{k}": pytest.approx(float(perplexity[k])) for k in (0, 1)},
    }
    if not rank_zero:
        assert experiment.logged == []
        return
    (logged,) = experiment.logged
    assert logged["trainer/global_step"] == 7
    hist = logged["val/codebook_counts/1"]  # 1000 codes in 500 bins of 2 (wandb allows 512)
    assert len(hist.histogram) == 500 and hist.bins[0] == 0 and hist.bins[-1] == 1000
    assert sum(hist.histogram) == 200
    exact = code_histogram(torch.arange(5.0))
    assert exact.histogram == [0, 1, 2, 3, 4] and exact.bins == [0, 1, 2, 3, 4, 5]


def _worker(rank: int, world: int, port: int, out: str) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    dist.init_process_group("gloo", rank=rank, world_size=world)
    torch.set_num_threads(1)
    stage = _Stage(codebook_size=64)
    # rank 0 uses codes 0..9 of both codebooks, rank 1 codes 10..29, on 3 and 2 clips
    codes = torch.arange(10) if rank == 0 else torch.arange(10, 30)
    clips = 3 - rank
    indices = codes.repeat(clips, 1)[..., None].expand(-1, -1, 2)
    stage.val_usage.update(indices, torch.ones(clips, len(codes), dtype=torch.bool))
    experiment = _validation_end(stage, rank_zero=rank == 0)
    histograms = [
        {k: v.histogram for k, v in values.items() if k.startswith("val/codebook_counts/")}
        for values in experiment.logged
    ]
    local = stage.val_usage.counts.clone()  # the metric's own state is left as it was
    torch.save(
        {"scalars": stage.scalars, "histograms": histograms, "local": local}, f"{out}/{rank}.pt"
    )
    dist.destroy_process_group()


def test_counts_are_summed_over_ranks_and_only_rank_zero_logs_histograms(tmp_path):
    # fork: the children need not import torch and lightning again
    mp.start_processes(
        _worker, args=(2, _free_port(), str(tmp_path)), nprocs=2, join=True, start_method="fork"
    )
    ranks = [torch.load(tmp_path / f"{r}.pt") for r in (0, 1)]
    expected = [3] * 10 + [2] * 20 + [0] * 34
    # 30 codes used of 64; the perplexity of 10 codes at 3 / 70 and 20 at 2 / 70
    probs = torch.tensor([3 / 70] * 10 + [2 / 70] * 20)
    perplexity = float((-(probs * probs.log()).sum()).exp())
    for rank in ranks:
        assert rank["scalars"] == {
            **{f"val/codebook_usage/{k}": pytest.approx(30 / 64) for k in (0, 1)},
            **{f"val/codebook_perplexity/{k}": pytest.approx(perplexity) for k in (0, 1)},
        }
    (hists,) = ranks[0]["histograms"]
    assert hists == {f"val/codebook_counts/{k}": expected for k in (0, 1)}
    assert ranks[1]["histograms"] == []
    assert ranks[0]["local"][0].sum() == 30 and ranks[1]["local"][0].sum() == 40
