"""Every evaluation metric gives the single-process value when its inputs are split over
two gloo processes (unevenly, and strided as the evaluation sampler shards)."""

import os
import socket

import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from posegpt.metrics.classification import MeanAveragePrecision, label_accuracy
from posegpt.metrics.diversity import Diversity, Multimodality
from posegpt.metrics.fid import FrechetDistance
from posegpt.metrics.forecast import ForecastMetrics
from posegpt.metrics.generated import GeneratedMotionScore
from posegpt.metrics.reconstruction import ReconstructionError
from tests.evaluation_helpers import motion_set, tiny_evaluator

N = 101  # uneven over two ranks


def _data():
    g = torch.Generator().manual_seed(0)
    return {
        "real": torch.randn(N, 30, generator=g).tanh(),
        "gen": (torch.randn(N, 30, generator=g) + 0.3).tanh(),
        "labels": torch.randint(0, 5, (N,), generator=g),
        "logits": torch.randn(N, 5, generator=g),
        "hot": (torch.rand(N, 5, generator=g) < 0.3).long(),
        "pred": torch.randn(N, 3, 6, 24, 3, generator=g),
        "target": torch.randn(N, 6, 24, 3, generator=g),
        "frames": torch.rand(N, 6, generator=g) < 0.8,
    }


def _values(part: torch.Tensor) -> dict[str, float]:
    """All metrics over the samples ``part`` of the shared data (all of them: one process)."""
    d = _data()
    index = torch.arange(N)[part]
    fid = FrechetDistance(num_features=30)
    fid.update(d["real"][part], real=True)
    fid.update(d["gen"][part], real=False)
    diversity = Diversity(num_pairs=50, seed=3)
    diversity.update(d["gen"][part], index=index)
    multimodality = Multimodality(num_classes=5, pairs_per_class=10, seed=3)
    multimodality.update(d["gen"][part], d["labels"][part], index=index)
    accuracy = label_accuracy(5, multi_label=False)
    accuracy.update(d["logits"][part], d["labels"][part])
    ap = MeanAveragePrecision(num_labels=5)
    ap.update(d["logits"][part], d["hot"][part])
    forecast = ForecastMetrics()
    forecast.update(d["pred"][part], d["target"][part], torch.ones(len(index), 6, dtype=torch.bool))
    reconstruction = ReconstructionError(num_classes=5)
    reconstruction.update(
        d["pred"][part, 0], d["target"][part], d["frames"][part], d["labels"][part]
    )
    recon = reconstruction.compute()
    motions = motion_set(num=N, num_classes=4)
    score = GeneratedMotionScore(tiny_evaluator(num_classes=4))
    score.update(motions.joints[part], motions.length[part], real=True)
    score.update(motions.joints[part].flip(1), motions.length[part], motions.action[part])
    values = {
        "fid": fid.compute(),
        "diversity": diversity.compute(),
        "multimodality": multimodality.compute(),
        "accuracy": accuracy.compute(),
        "map": ap.compute(),
        **{f"forecast_{k}": v for k, v in forecast.compute().items()},
        **{f"generated_{k}": v for k, v in score.compute().items()},
        "reconstruction_mpjpe": recon["mpjpe_mm"],
        "reconstruction_root_class3": recon["root_mm_per_class"][3],
    }
    return {k: float(v) for k, v in values.items()}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _worker(rank: int, world: int, port: int, out: str) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    dist.init_process_group("gloo", rank=rank, world_size=world)
    torch.set_num_threads(1)
    values = _values(torch.arange(rank, N, world))  # strided shards: 51 and 50 samples
    torch.save(values, f"{out}/rank{rank}.pt")
    dist.destroy_process_group()


def test_metrics_agree_between_ranks_and_with_one_process(tmp_path):
    mp.spawn(_worker, args=(2, _free_port(), str(tmp_path)), nprocs=2, join=True)
    ranks = [torch.load(tmp_path / f"rank{r}.pt") for r in (0, 1)]
    single = _values(torch.arange(N))
    assert ranks[0] == ranks[1]  # every rank computes the same value
    for key, value in single.items():
        assert abs(ranks[0][key] - value) <= 1e-6 * max(1.0, abs(value)), key
