"""Dashboards: the wandb logger, and what a run shows there beyond Lightning's curves.

- :func:`wandb_logger` builds Lightning's WandbLogger from ``conf/logger/wandb.yaml``
  (``mode`` offline / online / disabled; under a Hydra multirun the run joins the group
  named after the sweep folder and is named after its job number);
- :class:`Dashboard` (in ``conf/callbacks/default.yaml``) adds per-codebook usage and
  perplexity (scalars for every logger, a histogram of code counts for wandb) at every
  validation, and the best values (``best/<monitored metric>``, ``best/epoch``,
  ``best/step``) at the end of training, as a last row of every logger (wandb: its run
  summary);
- :func:`log_videos` publishes the GIFs of the video callbacks (:mod:`posegpt.viz.callbacks`);
- :func:`finishing_wandb` ends the wandb run when train.py or eval.py is done with it.

Every scalar goes through Lightning's loggers, so ``metrics.csv`` holds what wandb holds;
only media (videos, histograms) are wandb's alone. Media are logged by rank 0.
"""

from __future__ import annotations

import logging
import math
import sys
from collections.abc import Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.utils import instantiate
from lightning.pytorch.callbacks import ModelCheckpoint
from lightning.pytorch.loggers import Logger, WandbLogger
from omegaconf import DictConfig, OmegaConf

from posegpt.errors import ConfigError, in_multirun
from posegpt.metrics.codebook import CodebookUsage
from posegpt.models.quantizer import codebook_stats
from posegpt.reports.eval_results import log_results, write_results
from posegpt.utils.checkpoint_io import read_checkpoint

log = logging.getLogger(__name__)

# wandb's own values of ``mode`` (dryrun and run are its old names of offline and online).
WANDB_MODES = ("offline", "online", "disabled", "shared", "dryrun", "run")
OFFLINE_MODES = ("offline", "dryrun")
# wandb.Histogram holds at most this many bins.
MAX_HISTOGRAM_BINS = 512


@dataclass(frozen=True)
class SweepJob:
    """A job of a Hydra multirun: the sweep folder's name, the job number, its overrides."""

    group: str
    num: int
    overrides: str


def sweep_job() -> SweepJob | None:
    """This process's Hydra multirun job, or None outside a multirun."""
    if not in_multirun():
        return None
    hydra = HydraConfig.get()
    return SweepJob(
        group=Path(str(hydra.sweep.dir)).name,
        num=int(hydra.job.num),
        overrides=" ".join(hydra.overrides.task),
    )


def wandb_logger(
    mode: str = "offline",
    name: str | None = None,
    group: str | None = None,
    notes: str | None = None,
    log_model: bool | str = False,
    **kwargs: Any,
) -> WandbLogger:
    """Lightning's WandbLogger in wandb ``mode``; the other arguments go to it and to
    ``wandb.init`` (project, entity, save_dir, job_type, tags, ...).

    Under a Hydra multirun, ``group`` defaults to the sweep folder's name (every job of a
    sweep in one group), the run is named ``<name>-<job number>`` and ``notes`` default to
    the job's overrides. The mode goes to ``wandb.init`` itself: Lightning's ``offline``
    flag would overwrite ``WANDB_MODE`` in the environment.
    """
    if mode not in WANDB_MODES:
        raise ConfigError(
            f"logger.wandb.mode={mode!r}: must be one of {', '.join(WANDB_MODES[:3])} "
            "(its default is $WANDB_MODE when set, else offline)"
        )
    if log_model and mode in (*OFFLINE_MODES, "disabled"):
        raise ConfigError(
            f"logger.wandb.log_model={log_model!r} uploads checkpoints, which needs "
            f"logger.wandb.mode=online (it is {mode})"
        )
    job = sweep_job()
    if job is not None:
        group = group or job.group
        name = f"{name}-{job.num}" if name else str(job.num)
        notes = notes or job.overrides or None
    return WandbLogger(
        name=name, group=group, notes=notes, mode=mode, log_model=log_model, **kwargs
    )


def step_loggers(cfg: DictConfig, step: str, out: Path) -> dict[str, Any]:
    """The pipeline's logger config for ``step`` (unresolved: paths resolve in the step's
    own config); a wandb run is named ``<run_name>-<step>`` and, outside a sweep (where the
    sweep folder groups them), grouped by the pipeline's folder."""
    if not cfg.get("logger"):
        return {}
    loggers = OmegaConf.to_container(cfg.logger, resolve=False)
    if "wandb" in loggers:
        group = cfg.logger.wandb.get("group") or (None if sweep_job() else out.name)
        loggers["wandb"].update(name=f"{cfg.run_name}-{step}", group=group, job_type=step)
    return loggers


def wandb_loggers(trainer: L.Trainer) -> list[WandbLogger]:
    """The trainer's wandb loggers."""
    return [logger for logger in trainer.loggers if isinstance(logger, WandbLogger)]


def log_media(trainer: L.Trainer, media: dict[str, Any]) -> None:
    """Log ``media`` (wandb objects) to every wandb logger at the global step, on rank 0."""
    if not trainer.is_global_zero:
        return
    for logger in wandb_loggers(trainer):
        logger.experiment.log({**media, "trainer/global_step": trainer.global_step})


def log_videos(trainer: L.Trainer, key: str, paths: Sequence[Path]) -> None:
    """Log GIF files as one list of ``wandb.Video`` under ``key`` (nothing without wandb)."""
    if not wandb_loggers(trainer):
        return
    import wandb

    log_media(trainer, {key: [wandb.Video(str(p), format="gif") for p in paths]})


def code_histogram(counts: torch.Tensor) -> Any:
    """A ``wandb.Histogram`` of one codebook's code counts (one bin per code, or per run
    of adjacent codes where the codebook has more codes than wandb allows bins)."""
    import wandb

    counts = counts.detach().double().cpu()
    size = counts.numel()
    per_bin = math.ceil(size / MAX_HISTOGRAM_BINS)
    bins = math.ceil(size / per_bin)
    padded = torch.zeros(bins * per_bin, dtype=counts.dtype)
    padded[:size] = counts
    values = padded.view(bins, per_bin).sum(1).numpy()
    edges = np.minimum(np.arange(bins + 1) * per_bin, size)
    return wandb.Histogram(np_histogram=(values, edges))


def _saved_score(saved: dict[str, Any], callback: ModelCheckpoint) -> float | None:
    """The best score ``callback`` held when it wrote the checkpoint ``saved``: its state
    among the file's callback states (by its state key, else the one state with its
    monitor, as a resumed run's earlier file may have other checkpoint settings)."""
    states = saved.get("callbacks") or {}
    state = states.get(callback.state_key)
    if state is None:
        same = [
            s
            for s in states.values()
            if isinstance(s, dict) and s.get("monitor") == callback.monitor
        ]
        state = same[0] if len(same) == 1 else None
    score = state.get("best_model_score") if isinstance(state, dict) else None
    return None if score is None else float(score)


def best_values(trainer: L.Trainer) -> dict[str, float]:
    """``best/<metric>`` of every checkpoint callback that monitors one, and ``best/epoch``
    and ``best/step`` of the first one's best checkpoint (read from the file, which may be
    an earlier run's when this one resumed).

    A callback without its best score reads it from its best checkpoint: the main process
    of ``strategy=ddp_spawn`` (``trainer=ddp_cpu``) gets back only the first checkpoint
    callback's best path from rank 0, not its score (a callback with neither is left out).
    """
    values: dict[str, float] = {}
    for callback in trainer.checkpoint_callbacks:
        if not isinstance(callback, ModelCheckpoint) or not callback.monitor:
            continue
        path = Path(callback.best_model_path) if callback.best_model_path else None
        saved = None
        if path is not None and path.is_file():
            saved = read_checkpoint(path, key="best_model_path", mmap=True)
        score = callback.best_model_score
        if score is None and saved is not None:
            score = _saved_score(saved, callback)
        if score is None:
            continue
        values[f"best/{callback.monitor}"] = float(score)
        if "best/epoch" not in values and saved is not None:
            values["best/epoch"] = int(saved["epoch"])
            values["best/step"] = int(saved["global_step"])
    return values


def scalar_values(metrics: Mapping[str, Any]) -> dict[str, float]:
    """The one-element values of a trainer's metrics (``callback_metrics``, a test's
    results) as floats."""
    return {
        k: float(v)
        for k, v in metrics.items()
        if isinstance(v, torch.Tensor | float | int) and torch.as_tensor(v).numel() == 1
    }


def log_final(loggers: Sequence[Logger], values: dict[str, float], step: int) -> None:
    """One last row of ``values`` for every logger (wandb: its history and run summary)."""
    for logger in loggers:
        logger.log_metrics(values, step=step)
        logger.save()


def codebook_metrics(module: torch.nn.Module) -> list[CodebookUsage]:
    """The :class:`~posegpt.metrics.codebook.CodebookUsage` metrics among ``module``'s
    submodules, not looking into other LightningModules (a frozen VQ inside the prior)."""
    found = []
    for child in module.children():
        if isinstance(child, CodebookUsage):
            found.append(child)
        elif not isinstance(child, L.LightningModule):
            found.extend(codebook_metrics(child))
    return found


class Dashboard(L.Callback):
    """Per-codebook usage at every validation, best values at the end of training.

    Codebooks: for each :class:`~posegpt.metrics.codebook.CodebookUsage` the stage holds
    (:func:`codebook_metrics`: the VQ stage's, in its score), the epoch's counts summed over ranks give ``val/codebook_usage/<k>``
    (the fraction of codebook k's codes used) and ``val/codebook_perplexity/<k>`` (every
    logger; their means are the stage's ``val/codebook_usage`` and ``val/perplexity``), and
    ``val/codebook_counts/<k>`` (a histogram of the counts; wandb, rank 0). Read before the stage resets the metric
    (Lightning calls callbacks' ``on_validation_epoch_end`` before the module's).

    Best values: :func:`best_values`, logged by :func:`log_final` when training ends.
    """

    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.sanity_checking:
            return
        to_wandb = trainer.is_global_zero and bool(wandb_loggers(trainer))
        metrics = codebook_metrics(pl_module)
        histograms = {}
        for metric in metrics:
            with metric.sync_context():  # a collective: every rank runs it
                counts = metric.counts.clone()
            stats = codebook_stats(counts, per_codebook=True)
            for k, codebook in enumerate(counts):
                pl_module.log(f"val/codebook_usage/{k}", stats.usage[k])
                pl_module.log(f"val/codebook_perplexity/{k}", stats.perplexity[k])
                if to_wandb:
                    histograms[f"val/codebook_counts/{k}"] = code_histogram(codebook)
        if histograms:
            log_media(trainer, histograms)

    def on_train_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if not trainer.is_global_zero:
            return
        values = best_values(trainer)
        if values:
            log_final(trainer.loggers, values, trainer.global_step)


def _finish_wandb(exit_code: int) -> None:
    """Finish this process's wandb run, if any, naming an offline run's folder in the log."""
    wandb = sys.modules.get("wandb")
    run = getattr(wandb, "run", None) if wandb is not None else None
    if run is None:
        return
    offline = run.settings.mode in OFFLINE_MODES
    folder = Path(run.dir).parent
    run.finish(exit_code=exit_code)
    if offline:
        log.info("wandb: offline run; upload it with: wandb sync %s", folder)


@contextmanager
def finishing_wandb(loggers: Iterable[Logger], rank_zero: bool = True) -> Iterator[None]:
    """Finish the wandb run of ``loggers`` when the block ends (exit code 1 when it
    raised), so the next run of this process (a sweep's next job, the pipeline's next
    stage or evaluation) gets a run of its own: Lightning's WandbLogger reuses a run in
    progress. Only ``rank_zero`` holds a run (train.py passes ``trainer.is_global_zero``)."""
    if not rank_zero or not any(isinstance(logger, WandbLogger) for logger in loggers):
        yield
        return
    try:
        yield
    except BaseException:
        _finish_wandb(exit_code=1)
        raise
    _finish_wandb(exit_code=0)


def publish_results(
    out: Path,
    results: Mapping[str, Any],
    markdown: str,
    scalars: Mapping[str, float],
    logger_nodes: Mapping[str, Any] | None,
    hparams: Mapping[str, Any],
) -> None:
    """eval.py's results: metrics.json and metrics.md in ``out``; ``scalars`` and
    ``hparams`` to the ``logger`` group's loggers (built writing into ``out``), whose wandb
    run then ends (an evaluation inside a pipeline or notebook must not reuse it)."""
    write_results(out, results, markdown)
    log.info("\n%s", markdown)
    log.info("metrics written to %s", out)
    loggers = [
        instantiate(node, save_dir=str(out))
        for node in (logger_nodes or {}).values()
        if isinstance(node, Mapping) and "_target_" in node
    ]
    with finishing_wandb(loggers):
        log_results(loggers, scalars, hparams)
