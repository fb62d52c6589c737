"""Dashboards: what a tiny VQ run (as a sweep job) and a tiny prior run write to offline
wandb, read back from the run files, and that metrics.csv carries the same scalars."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import pytest
import torch
from hydra.core.global_hydra import GlobalHydra
from lightning.pytorch.loggers import WandbLogger
from omegaconf import OmegaConf

from posegpt.cli.eval import evaluate
from posegpt.cli.train import train
from posegpt.errors import ConfigError
from posegpt.tracking.dashboards import wandb_logger
from posegpt.utils.config import RUN_ID, build_group, flatten
from posegpt.viz.curves import read_metrics_csv
from tests.conftest import TINY_DATA, compose_config
from tests.integration.test_prior_stage import prior_fast
from tests.wandb_records import OfflineRun, read_offline_run

TWO_EPOCHS = [
    "logger=wandb",
    "trainer=cpu",
    "trainer.max_epochs=2",
    "trainer.limit_train_batches=2",
    "trainer.limit_val_batches=1",
    "trainer.num_sanity_val_steps=0",
    "trainer.log_every_n_steps=1",
]
VQ = [
    *TINY_DATA,
    "stage=vq",
    *TWO_EPOCHS,
    "data.seq_len=32",
    "callbacks.reconstruction_videos.every_n_epochs=1",
    "callbacks.reconstruction_videos.num_samples=1",
    # job 1 of a simulated `-m` sweep
    "hydra.mode=MULTIRUN",
    "hydra.job.num=1",
]


def offline_wandb(env: pytest.MonkeyPatch, home: Path) -> None:
    """Offline wandb, silent, with its own files under ``home``."""
    env.setenv("WANDB_MODE", "offline")
    env.setenv("WANDB_SILENT", "true")
    for var in ("WANDB_DIR", "WANDB_CACHE_DIR", "WANDB_CONFIG_DIR", "WANDB_DATA_DIR"):
        env.setenv(var, str(home))


def prior(vq_ckpt: Path, tokens: Path) -> list[str]:
    return [
        *prior_fast(vq_ckpt),
        *TWO_EPOCHS,
        "data.token_copies=1",
        f"stage.module.token_cache_dir={tokens}",
        "callbacks.sample_videos.every_n_epochs=1",
    ]


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory, cache_dir: Path) -> dict:
    """One offline VQ run and one offline prior run (over that VQ), shared by the tests:
    name -> (run dir, train()'s metrics, the wandb run read back)."""
    root = tmp_path_factory.mktemp("dashboards")
    out = {}
    with pytest.MonkeyPatch.context() as env:
        offline_wandb(env, root / "wandb_home")
        vq_ckpt = root / "vq" / "checkpoints" / "last.ckpt"
        for name, overrides in (("vq", VQ), ("prior", prior(vq_ckpt, root / "tokens"))):
            metrics = train(compose_config(root, cache_dir, "train", overrides, run=name))
            (folder,) = (root / name / "wandb").glob("offline-run-*")
            out[name] = (root / name, metrics, read_offline_run(folder))
    GlobalHydra.instance().clear()
    return out


def test_sweep_jobs_are_grouped_by_sweep_folder_and_named_by_job(runs):
    vq = runs["vq"][2].run
    assert re.fullmatch(rf"multirun-\d{{4}}-\d\d-\d\d_\d\d-\d\d-\d\d-{RUN_ID}", vq.run_group)
    assert vq.display_name == "vq-1" and vq.job_type == "vq"
    assert "stage=vq" in vq.notes and "trainer.max_epochs=2" in vq.notes
    alone = runs["prior"][2].run  # not a sweep: no group, the run name as it is
    assert alone.run_group == "" and alone.display_name == "prior" and alone.job_type == "prior"


def test_the_flattened_config_is_the_run_config(runs):
    for run_dir, _, wandb_run in runs.values():
        saved = flatten(OmegaConf.to_container(OmegaConf.load(run_dir / "config.yaml")))
        missing = [key for key in saved if key not in wandb_run.config]
        assert not missing, missing[:5]
    config = runs["vq"][2].config
    assert config["model/vq/quantizer/num_codebooks"] == 2 and config["stage/name"] == "vq"
    assert config["logger/wandb/mode"] == "offline"
    assert runs["prior"][2].config["vq_ckpt"].endswith("last.ckpt")


@pytest.mark.parametrize(("name", "monitor"), [("vq", "val/mpjpe_mm"), ("prior", "val/loss")])
def test_best_and_final_values_in_the_summary_csv_and_summary_json(runs, name, monitor):
    run_dir, metrics, wandb_run = runs[name]
    rows = read_metrics_csv(run_dir / "metrics.csv")
    epochs = [(row[monitor], int(row["epoch"])) for row in rows if monitor in row]
    assert len(epochs) == 2
    best, best_epoch = min(epochs)
    summary = wandb_run.summary
    assert summary[f"best/{monitor}"] == pytest.approx(best)
    assert summary["best/epoch"] == best_epoch and summary["best/step"] == 2 * (best_epoch + 1)
    assert summary[monitor] == pytest.approx(metrics[monitor])  # the final value
    # the CSV's last row and summary.json hold the same best values
    assert (
        rows[-1][f"best/{monitor}"] == pytest.approx(best) and rows[-1]["best/epoch"] == best_epoch
    )
    stored = json.loads((run_dir / "summary.json").read_text())["best"]
    assert stored == {
        f"best/{monitor}": pytest.approx(best),
        "best/epoch": best_epoch,
        "best/step": 2 * (best_epoch + 1),
    }


@pytest.mark.parametrize("name", ["vq", "prior"])
def test_csv_carries_every_scalar_wandb_got(runs, name):
    run_dir, _, wandb_run = runs[name]
    with open(run_dir / "metrics.csv") as f:
        csv_keys = set(f.readline().strip().split(",")) - {"step"}
    assert wandb_run.scalar_keys() - {"trainer/global_step"} == csv_keys
    assert {"train/loss", "val/loss", "epoch", "best/epoch"} <= csv_keys
    assert any(key.startswith("train/lr") for key in csv_keys)


def test_reconstruction_and_sample_videos(runs):
    recons = runs["vq"][2].media("videos")
    assert len(recons) == 2 and all(p.name.startswith("reconstructions_") for p in recons)
    samples = runs["prior"][2].media("videos")
    assert len(samples) == 2 and all(p.name.startswith("samples_") for p in samples)
    assert all(p.suffix == ".gif" and p.stat().st_size > 0 for p in recons + samples)
    assert runs["vq"][2].summary["val/reconstructions"]["_type"] == "videos"


def histograms(wandb_run: OfflineRun, key: str) -> list[dict]:
    return [row[key] for row in wandb_run.history if key in row]


def test_codebook_histograms_match_the_per_codebook_usage_in_the_csv(runs):
    run_dir, _, wandb_run = runs["vq"]
    rows = [r for r in read_metrics_csv(run_dir / "metrics.csv") if "val/codebook_usage" in r]
    assert len(rows) == 2
    for k in range(2):
        hists = histograms(wandb_run, f"val/codebook_counts/{k}")
        assert len(hists) == 2 and all(h["_type"] == "histogram" for h in hists)
        for hist, row in zip(hists, rows, strict=True):
            values = torch.tensor(hist["values"], dtype=torch.float64)
            assert hist["bins"] == list(range(65)) and values.sum() > 0
            assert (values > 0).double().mean() == pytest.approx(row[f"val/codebook_usage/{k}"])
    per_codebook = {
        "val/codebook_usage": "val/codebook_usage",
        "val/perplexity": "val/codebook_perplexity",
    }
    for row in rows:  # the stage's usage and perplexity are the means over codebooks
        for key, prefix in per_codebook.items():
            mean = (row[f"{prefix}/0"] + row[f"{prefix}/1"]) / 2
            assert row[key] == pytest.approx(mean, rel=1e-5), key
    assert not histograms(runs["prior"][2], "val/codebook_counts/0")  # the prior's VQ is frozen


def test_mode_default_follows_wandb_mode_and_the_command_line_wins(compose_cfg, monkeypatch):
    monkeypatch.delenv("WANDB_MODE", raising=False)
    assert compose_cfg("train", ["logger=wandb"]).logger.wandb.mode == "offline"
    monkeypatch.setenv("WANDB_MODE", "disabled")
    cfg = compose_cfg("train", ["logger=wandb"])
    assert cfg.logger.wandb.mode == "disabled"
    online = compose_cfg("train", ["logger=wandb", "logger.wandb.mode=online"], run="online")
    logger = next(g for g in build_group(online.logger) if isinstance(g, WandbLogger))
    assert logger._wandb_init["mode"] == "online"  # goes to wandb.init, nothing started yet


def test_disabled_wandb_writes_nothing_and_leaves_the_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_MODE", "disabled")
    logger = wandb_logger(mode="disabled", save_dir=str(tmp_path), project="p")
    logger.log_metrics({"x": 1.0}, step=0)
    logger.experiment.finish()
    assert not (tmp_path / "wandb").exists()
    assert os.environ["WANDB_MODE"] == "disabled"


def test_bad_wandb_settings_name_the_key():
    with pytest.raises(ConfigError, match="logger.wandb.mode='sometimes'"):
        wandb_logger(mode="sometimes")
    with pytest.raises(ConfigError, match="logger.wandb.log_model.*mode=online"):
        wandb_logger(mode="offline", log_model=True)


def test_eval_logs_to_a_wandb_run_of_its_own_and_finishes_it(
    tmp_path, cache_dir, tiny_classifier_ckpt, monkeypatch
):
    import wandb

    offline_wandb(monkeypatch, tmp_path / "wandb_home")
    cfg = compose_config(
        tmp_path, cache_dir, "eval", [f"ckpt={tiny_classifier_ckpt}", "logger=wandb"], run="eval"
    )
    results = evaluate(cfg)
    GlobalHydra.instance().clear()
    assert wandb.run is None  # finished: the next run in this process gets its own
    (folder,) = (tmp_path / "eval" / "wandb").glob("offline-run-*")
    run = read_offline_run(folder)
    assert run.run.job_type == "eval" and run.run.display_name == "test"
    assert run.summary["eval/accuracy"] == pytest.approx(results["accuracy"])
    assert run.config["ckpt"] == str(tiny_classifier_ckpt)
