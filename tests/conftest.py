"""Shared fixtures: wandb off, one synthetic cache per session, config composition."""

from __future__ import annotations

import os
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


@pytest.fixture
def compose_cfg(tmp_path: Path, cache_dir: Path) -> Callable:
    """Compose a primary config as the CLI would, with every path under tmp_path."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import open_dict

    import posegpt.cli  # noqa: F401  (registers resolvers)

    def _compose(config_name: str = "train", overrides: list[str] | None = None, run: str = "run"):
        GlobalHydra.instance().clear()
        with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
            cfg = compose(
                config_name=config_name, overrides=overrides or [], return_hydra_config=True
            )
        HydraConfig.instance().set_config(cfg)
        with open_dict(cfg):
            cfg.paths.root_dir = str(tmp_path)
            cfg.paths.log_dir = str(tmp_path / "logs")
            cfg.paths.cache_dir = str(cache_dir)
            cfg.paths.output_dir = str(tmp_path / run)
            del cfg["hydra"]
        return cfg

    yield _compose
    GlobalHydra.instance().clear()
