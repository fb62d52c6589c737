"""The body of ``python -m posegpt.cli.prepare data=<name> data.root=...``.

Composes ``conf/train.yaml`` with the command line's overrides (any ``data.*`` key,
``paths.cache_dir=...``), builds the datamodule and prepares its cache, then prints
what was kept and skipped per split (the same as ``<cache_dir>/summary.json``).
"""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra.errors import HydraException
from omegaconf import DictConfig
from omegaconf.errors import OmegaConfBaseException

from posegpt.data.datamodule import build_datamodule
from posegpt.data.preparation import PreparedDataModule
from posegpt.errors import ConfigError, report_user_errors
from posegpt.utils.config import register_resolvers, to_primitive

USAGE = """usage: python -m posegpt.cli.prepare data=<humanact12|babel|grab|bandai_namco|bvh> data.root=<folder> [key=value ...]

Prepares a dataset's clip cache once (it is also done on first use by train.py) and
prints the clips kept and skipped per split. Any data.* key can be set, e.g.
data.amass_root=... (BABEL), data.format=a2m_joints (HumanAct12), data.subset=1
(Bandai-Namco Dataset-1), data.class_names=[...] (bvh), data.on_bad=skip, paths.cache_dir=...
"""


def config_dir() -> Path:
    """``conf/`` of the working directory, else the one beside this source checkout."""
    for candidate in (Path.cwd() / "conf", Path(__file__).resolve().parents[3] / "conf"):
        if (candidate / "train.yaml").is_file():
            return candidate
    raise ConfigError("cannot find the conf/ folder with train.yaml: run from the project root")


def compose_config(overrides: list[str]) -> DictConfig:
    """conf/train.yaml with the overrides, composed without starting a Hydra run."""
    register_resolvers()
    try:
        with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
            return compose(config_name="train", overrides=overrides)
    except (HydraException, OmegaConfBaseException) as err:
        raise ConfigError(str(err).strip().splitlines()[0]) from err


def format_summary(summary: dict) -> str:
    """The per-split lines printed after a preparation."""
    lines = [f"{summary['dataset']}: {summary['cache']} ({summary['fps']:g} fps)"]
    for split, info in summary["splits"].items():
        skipped = ", ".join(f"{n} {reason}" for reason, n in info["skipped"].items()) or "none"
        lines.append(
            f"  {split}: {info['kept']} clips ({info['frames']} frames); skipped or dropped: {skipped}"
        )
    return "\n".join(lines)


@report_user_errors
def prepare(cfg: DictConfig) -> dict | None:
    """Prepare ``cfg.data``'s cache; returns its summary (None for the synthetic data)."""
    try:
        data_cfg = to_primitive(cfg.data)
    except OmegaConfBaseException as err:  # a value left missing (???), say
        key = f" ({err.full_key})" if getattr(err, "full_key", None) else ""
        raise ConfigError(str(err).strip().splitlines()[0] + key) from err
    datamodule = build_datamodule(data_cfg)
    datamodule.prepare_data()
    if not isinstance(datamodule, PreparedDataModule):
        print(f"{type(datamodule).__name__}: ready")
        return None
    summary = json.loads(datamodule.summary_path.read_text())
    print(format_summary(summary))
    print(f"summary: {datamodule.summary_path}")
    return summary


@report_user_errors
def main(argv: list[str] | None = None) -> None:
    """Entry of ``python -m posegpt.cli.prepare``."""
    args = sys.argv[1:] if argv is None else argv
    if any(a in ("-h", "--help") for a in args):
        print(USAGE)
        return
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    cfg = compose_config(args)
    prepare(cfg)


if __name__ == "__main__":
    main()
