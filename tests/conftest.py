"""Shared fixtures: wandb off, one synthetic cache per session, config composition."""

from __future__ import annotations

import logging
import os
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

os.environ.setdefault("WANDB_MODE", "disabled")
os.environ.setdefault("HYDRA_FULL_ERROR", "0")

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "conf"
SHARED_DATA = ROOT.parent / "shared" / "data"

# Small but real: every class present in every split, short clips, quick epochs.
TINY_DATA = [
    "data.num_clips=120",
    "data.clip_frames=[40,60]",
    "data.batch_size=16",
]


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """../shared/data next to the project; tests that need it skip where it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip("../shared/data is absent (only developers' checkouts have it)")
    return SHARED_DATA


@pytest.fixture(scope="session")
def cache_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One dataset cache for the whole session, so synthetic data is generated once."""
    return tmp_path_factory.mktemp("cache")


def compose_config(
    root: Path,
    cache_dir: Path,
    config_name: str = "train",
    overrides: list[str] | None = None,
    run: str = "run",
):
    """Compose a primary config as the CLI would, with every path under ``root``."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import open_dict

    import posegpt.cli  # noqa: F401  (registers resolvers)

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name=config_name, overrides=overrides or [], return_hydra_config=True)
    HydraConfig.instance().set_config(cfg)
    with open_dict(cfg):
        cfg.paths.root_dir = str(root)
        cfg.paths.log_dir = str(root / "logs")
        cfg.paths.cache_dir = str(cache_dir)
        cfg.paths.output_dir = str(root / run)
        del cfg["hydra"]
    return cfg


@pytest.fixture
def compose_cfg(tmp_path: Path, cache_dir: Path) -> Callable:
    """Compose a primary config as the CLI would, with every path under tmp_path."""
    from hydra.core.global_hydra import GlobalHydra

    def _compose(config_name: str = "train", overrides: list[str] | None = None, run: str = "run"):
        return compose_config(tmp_path, cache_dir, config_name, overrides, run)

    yield _compose
    GlobalHydra.instance().clear()


@pytest.fixture(autouse=True)
def _log_streams_open() -> None:
    """Loggers' stream handlers whose stream was closed write to the process's stderr:
    Lightning binds one to ``sys.stderr`` when first imported, which is a ``capsys`` stream
    when a test that captures imports it, closed once that test ends; logging would then
    print its own traceback into every later test's output."""
    for logger in logging.Logger.manager.loggerDict.values():
        for handler in getattr(logger, "handlers", []):
            if type(handler) is logging.StreamHandler and handler.stream.closed:
                handler.stream = sys.__stderr__  # not setStream: it flushes the closed one


@pytest.fixture
def user_error(capsys: pytest.CaptureFixture) -> Callable:
    """Run an entry point (``train_main``, ``sample``, ...) in-process on a config that it
    must refuse: it exits with status 2; returns what it wrote to stderr."""

    def _run(entry: Callable, cfg) -> str:
        with pytest.raises(SystemExit) as stop:
            entry(cfg)
        assert stop.value.code == 2
        return capsys.readouterr().err

    return _run


def train_in(root: Path, cache_dir: Path, overrides: list[str]) -> dict[str, float]:
    """``python train.py <overrides>`` with every path under ``root`` (the run in
    ``root / "run"``); its final metrics."""
    from hydra.core.global_hydra import GlobalHydra

    from posegpt.cli.train import train

    metrics = train(compose_config(root, cache_dir, "train", overrides))
    GlobalHydra.instance().clear()
    return metrics


# A tiny causal VQ, trained for a few steps: enough to encode and decode for the prior.
TINY_VQ = [
    *TINY_DATA,
    "stage=vq",
    "logger=none",
    "trainer=cpu",
    "trainer.max_epochs=1",
    "trainer.limit_train_batches=3",
    "trainer.num_sanity_val_steps=0",
    "data.seq_len=32",
    "model.vq.causal=true",
    "callbacks.reconstruction_videos.every_n_epochs=0",
]


@pytest.fixture(scope="session")
def tiny_vq_ckpt(tmp_path_factory: pytest.TempPathFactory, cache_dir: Path) -> Path:
    """A stage=vq checkpoint of the tiny causal VQ, trained once per session."""
    root = tmp_path_factory.mktemp("tiny_vq")
    train_in(root, cache_dir, TINY_VQ)
    return root / "run" / "checkpoints" / "last.ckpt"


# A tiny classifier, trained for a few steps: an evaluator for the prior's scores.
TINY_CLASSIFIER = [
    *TINY_DATA,
    "stage=classifier",
    "logger=none",
    "trainer=cpu",
    "trainer.max_epochs=1",
    "trainer.limit_train_batches=3",
    "trainer.num_sanity_val_steps=0",
]


@pytest.fixture(scope="session")
def tiny_classifier_ckpt(tmp_path_factory: pytest.TempPathFactory, cache_dir: Path) -> Path:
    """A stage=classifier checkpoint on the tiny synthetic data, trained once per session."""
    root = tmp_path_factory.mktemp("tiny_classifier")
    train_in(root, cache_dir, TINY_CLASSIFIER)
    return root / "run" / "checkpoints" / "last.ckpt"


# A tiny prior over the tiny VQ, scored in training by the tiny classifier.
def prior_overrides(vq_ckpt: Path, classifier_ckpt: Path | None = None) -> list[str]:
    """Overrides of a tiny prior run over ``vq_ckpt``; with ``classifier_ckpt``, that
    classifier scores its generated motions every 2 epochs and selects by val/fid."""
    overrides = [
        *TINY_DATA,
        "stage=prior",
        f"vq_ckpt={vq_ckpt}",
        "trainer=cpu",
        "trainer.max_epochs=3",
        "trainer.limit_train_batches=2",
        "trainer.num_sanity_val_steps=0",
        "trainer.log_every_n_steps=1",
        "data.seq_len=32",
        "data.token_copies=1",
        "model.prior.num_layers=2",
        "model.prior.width=64",
        "callbacks.sample_videos.every_n_epochs=0",
    ]
    if classifier_ckpt is not None:
        overrides += [
            "+evaluator@stage.module.evaluator=classifier",
            f"stage.module.evaluator.ckpt={classifier_ckpt}",
            "stage.module.evaluator.hidden_init=zeros",
            "stage.module.score_every_n_epochs=2",
            "stage.monitor=val/fid",
            "stage.mode=min",
        ]
    return overrides


@pytest.fixture(scope="session")
def scored_prior(
    tmp_path_factory: pytest.TempPathFactory,
    cache_dir: Path,
    tiny_vq_ckpt: Path,
    tiny_classifier_ckpt: Path,
) -> tuple[Path, dict[str, float]]:
    """A tiny prior trained 3 epochs with the classifier scoring it every 2, selecting
    checkpoints by val/fid, once per session: its run dir and final metrics (the prior
    evaluation tests check it; the notebooks sample from it)."""
    root = tmp_path_factory.mktemp("scored_prior")
    overrides = [
        *prior_overrides(tiny_vq_ckpt, tiny_classifier_ckpt),
        "logger=csv",
        f"stage.module.token_cache_dir={root / 'tokens'}",  # not the session's cache
    ]
    return root / "run", train_in(root, cache_dir, overrides)


@pytest.fixture(scope="session")
def demo(tmp_path_factory: pytest.TempPathFactory, scored_prior: tuple[Path, dict]):
    """``python demo.py`` over the tiny scored prior, once per session: a queue of 2, 400
    frames (20 s) per request at most, 4 samples, 2 s for a request body to arrive, and
    BVH downloads on the CMU-style rig too."""
    from tests.demo_server import demo_server
    from tests.fixtures.cmu import write_cmu_bvh

    run_dir = tmp_path_factory.mktemp("demo")
    ckpt = scored_prior[0] / "checkpoints" / "last.ckpt"
    overrides = [
        "demo.queue_size=2",
        "demo.max_frames=400",
        "demo.max_samples=4",
        "demo.body_timeout_s=2",
        "demo.rig=cmu",
        f"demo.rig_reference={write_cmu_bvh(run_dir / 'cmu.bvh')}",
    ]
    with demo_server(ckpt, run_dir, overrides) as server:
        yield server
