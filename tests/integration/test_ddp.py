"""Two CPU processes (gloo): a stage trains under DDP with the self-sharding sampler."""

import json

import pytest
import torch

from posegpt.cli.train import train
from posegpt.utils.checkpoint_io import read_checkpoint
from posegpt.viz.curves import read_metrics_csv
from tests.conftest import TINY_DATA


@pytest.mark.slow  # 10-14 s; the VQ's DDP test below stays in the default suite
def test_classifier_trains_under_ddp_cpu(compose_cfg, tmp_path):
    cfg = compose_cfg(
        "train",
        [
            *TINY_DATA,
            "trainer=ddp_cpu",
            "logger=csv",
            "trainer.max_epochs=1",
            "trainer.limit_train_batches=2",
            "trainer.limit_val_batches=1",
            "trainer.num_sanity_val_steps=0",
        ],
    )
    train(cfg)
    run = tmp_path / "run"
    ckpt = read_checkpoint(run / "checkpoints" / "last.ckpt")
    assert ckpt["global_step"] == 2
    assert all(torch.isfinite(v).all() for v in ckpt["state_dict"].values())
    # the main process of ddp_spawn gets no best score back from rank 0: summary.json's
    # best values come from the best checkpoint, and match the CSV's best row (rank 0's)
    best = json.loads((run / "summary.json").read_text())["best"]
    last_row = read_metrics_csv(run / "metrics.csv")[-1]
    assert best == {
        "best/val/accuracy": pytest.approx(last_row["best/val/accuracy"]),
        "best/epoch": last_row["best/epoch"],
        "best/step": last_row["best/step"],
    }
    assert (best["best/epoch"], best["best/step"]) == (0, 2)


def test_vq_trains_under_ddp_cpu_with_rank_zero_videos(compose_cfg, tmp_path):
    cfg = compose_cfg(
        "train",
        [
            *TINY_DATA,
            "stage=vq",
            "trainer=ddp_cpu",
            "logger=csv",
            "trainer.max_epochs=1",
            "trainer.limit_train_batches=2",
            "trainer.num_sanity_val_steps=0",
            "data.seq_len=32",
            "data.eval_batch_size=4",
            "callbacks.reconstruction_videos.every_n_epochs=1",
            "callbacks.reconstruction_videos.num_samples=1",
        ],
    )
    train(cfg)  # an evaluation-time collective on rank 0 alone would hang here
    ckpt = read_checkpoint(tmp_path / "run" / "checkpoints" / "last.ckpt")
    assert ckpt["global_step"] == 2
    assert (tmp_path / "run" / "videos" / "recon_epoch000_0.gif").is_file()


@pytest.mark.slow
def test_prior_trains_under_ddp_cpu_on_cached_tokens_with_rank_zero_videos(
    compose_cfg, tmp_path, cache_dir, tiny_vq_ckpt
):
    cfg = compose_cfg(
        "train",
        [
            *TINY_DATA,
            "stage=prior",
            f"vq_ckpt={tiny_vq_ckpt}",
            "trainer=ddp_cpu",
            "logger=csv",
            "trainer.max_epochs=1",
            "trainer.limit_train_batches=2",
            "trainer.num_sanity_val_steps=0",
            "data.seq_len=32",
            "data.token_copies=3",
            "model.prior.num_layers=1",
            "callbacks.sample_videos.every_n_epochs=1",
            "callbacks.sample_videos.max_actions=1",
        ],
    )
    metrics = train(cfg)  # rank 0 builds the token cache while rank 1 waits at the barrier
    ckpt = read_checkpoint(tmp_path / "run" / "checkpoints" / "last.ckpt")
    assert ckpt["global_step"] == 2 and "val/loss" in metrics
    assert (tmp_path / "run" / "videos" / "samples_epoch000_walk.gif").is_file()
    assert any((cache_dir / "tokens").glob("tokens-*.npz"))
