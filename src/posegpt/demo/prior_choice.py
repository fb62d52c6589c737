"""Which prior the demo serves: ``ckpt=``, ``run=`` or the newest ``make quickstart`` run."""

from __future__ import annotations

from pathlib import Path

from posegpt.errors import CheckpointError, ConfigError
from posegpt.utils.runs import newest_checkpoint, run_checkpoint


def demo_checkpoint(ckpt: str | None, run: str | None, log_dir: str | Path) -> Path:
    """The prior checkpoint: ``ckpt`` itself; else the one of ``run`` (a pipeline run's
    ``prior/`` stage, or a stage=prior run folder); else the newest stage=prior run under
    ``<log_dir>/train/quickstart``. With none, the error says to run ``make quickstart``."""
    if ckpt and run:
        raise ConfigError("give ckpt=<prior checkpoint> or run=<pipeline run dir>, not both")
    if ckpt:
        if not Path(ckpt).is_file():
            raise CheckpointError(f"ckpt={ckpt}: no such file")
        return Path(ckpt)
    if run:
        folder = Path(run)
        if not folder.is_dir():
            raise ConfigError(f"run={run}: no such folder")
        found = run_checkpoint(folder / "prior") if (folder / "prior").is_dir() else None
        found = found or run_checkpoint(folder)
        if found is None:
            raise CheckpointError(
                f"run={run}: no prior checkpoint (expected prior/checkpoints/*.ckpt in a "
                "stage=pipeline run, or checkpoints/*.ckpt in a stage=prior run)"
            )
        return found
    quickstart = Path(log_dir) / "train" / "quickstart"
    found = newest_checkpoint(quickstart, "prior") if quickstart.is_dir() else None
    if found is None:
        raise ConfigError(
            f"no trained prior under {quickstart}: run `make quickstart` first "
            "(or give ckpt=<prior checkpoint> or run=<pipeline run dir>)"
        )
    return found
