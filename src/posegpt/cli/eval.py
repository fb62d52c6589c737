"""The body of ``python eval.py``: score a classifier checkpoint, or run the protocol.

What is scored depends on what the config names:

- ``ckpt=<classifier ckpt>``: its accuracy on ``split``, per class, and the confusion;
- ``ckpt=<vq ckpt>``: its reconstruction error on ``split`` (joint error with the
  trajectory, with each frame's pelvis aligned, and of the root alone), overall and per
  class, its codebook usage there, and the foot skating of the clips and of their
  reconstructions;
- ``ckpt=<generating ckpt>``: the generation protocol on motions it generates (a stage
  implementing :class:`~posegpt.metrics.protocol.GeneratingStage`), or with
  ``eval.task=forecast`` the forecasting protocol (``ForecastingStage``);
- ``motions=<npz>``: the generation protocol on motions made by any model, against the
  real clips of ``data`` (or a ``reference=<npz>``), with the ``evaluator``;
- only an ``evaluator``: the real row (two independent draws of real clips).

The classifier's and the VQ's scores are their stages' test steps; results go to
``<out>/metrics.json`` and ``<out>/metrics.md`` and to the loggers.
"""

from __future__ import annotations

import copy
import logging
from pathlib import Path
from typing import Any

import lightning as L
from omegaconf import DictConfig

from posegpt.data.datamodule import build_datamodule, prepared_datamodule
from posegpt.errors import CheckpointError, ConfigError, report_user_errors
from posegpt.metrics.motion_set import MotionSet, read_motion_set
from posegpt.metrics.protocol import (
    ForecastingStage,
    GeneratedSource,
    GeneratingStage,
    ProtocolSettings,
    from_generator,
    from_motion_set,
    real_motions,
    run_forecast_protocol,
    run_generation_protocol,
)
from posegpt.metrics.reconstruction import reconstruction_report, reconstruction_scalars
from posegpt.metrics.report import flat_scalars, forecast_report, generation_report, write_results
from posegpt.models.evaluator import FRAMES, MotionEvaluator, build_evaluator
from posegpt.stages.base import Stage, run_test_step
from posegpt.stages.checkpoints import load_stage
from posegpt.stages.classifier import ClassifierStage
from posegpt.stages.prior import PriorStage
from posegpt.stages.vq import VQStage
from posegpt.tracking.dashboards import log_evaluation
from posegpt.utils.config import flat_config, to_primitive
from posegpt.utils.device import resolve_device

log = logging.getLogger(__name__)

TASKS = ("generation", "forecast")


def _finish(cfg: DictConfig, results: dict, markdown: str, scalars: dict[str, float]) -> dict:
    """Write metrics.json and metrics.md, log the scalars, return the results."""
    out = Path(cfg.out)
    write_results(out, results, markdown)
    log.info("\n%s", markdown)
    log_evaluation(cfg.get("logger"), out, scalars, flat_config(cfg))
    log.info("metrics written to %s", out)
    return results


def score_stage(cfg: DictConfig, module: Stage, stored: dict[str, Any]) -> dict:
    """``ckpt=<classifier or VQ ckpt>``: its test step on ``split`` of its data (or
    ``data=...``; for a VQ at its frame rate and within its frames)."""
    datamodule = build_datamodule(to_primitive(cfg.data) if cfg.get("data") else stored["data"])
    if isinstance(module, ClassifierStage) and cfg.get("hidden_init"):
        if cfg.hidden_init not in ("randn", "zeros"):
            raise ConfigError(f"hidden_init must be randn or zeros, got {cfg.hidden_init!r}")
        module.net.hidden_init = cfg.hidden_init
    if isinstance(module, VQStage):
        module.check_data(datamodule, stored["data"], f"ckpt={cfg.ckpt}")
    datamodule.prepare_data()
    batches = datamodule.eval_dataloader(cfg.split)
    results = run_test_step(
        module, batches, datamodule.class_names, resolve_device(cfg.get("device", "auto"))
    )
    results.update({"ckpt": str(cfg.ckpt), "split": cfg.split})
    if isinstance(module, ClassifierStage):
        scalars = {f"eval/{k}": results[k] for k in ("accuracy", "map") if k in results}
        markdown = (
            f"Accuracy {results['accuracy']:.4f} on {cfg.split} ({results['num_clips']} clips)"
        )
        return _finish(cfg, results, markdown, scalars)
    markdown = reconstruction_report(results, datamodule.class_names, cfg.split)
    scalars = {f"eval/{k}": v for k, v in reconstruction_scalars(results).items()}
    return _finish(cfg, results, markdown, scalars)


def run_generation(
    cfg: DictConfig,
    evaluator: MotionEvaluator,
    generated: GeneratedSource | None,
    name: str,
    fallback_data: dict[str, Any] | None = None,
    num_available: int | None = None,
) -> dict:
    """The generation protocol (or the real row alone when ``generated`` is None)."""
    data_cfg = to_primitive(cfg.data) if cfg.get("data") else fallback_data
    real, real_desc = real_motions(
        evaluator, data_cfg, cfg.split, cfg.get("reference"), cfg.get("motions_frame", "posegpt")
    )
    num = int(cfg.eval.num_samples)
    if num_available is not None and num_available < num:
        log.info("eval.num_samples=%d, but the file has %d motions: using all", num, num_available)
        num = num_available
    settings = ProtocolSettings.from_config(cfg.eval, num)
    result = run_generation_protocol(evaluator, real, settings, generated)
    results, markdown = generation_report(
        name, result, settings, real_desc, evaluator, generated is not None
    )
    scalars = flat_scalars({"metrics": result.metrics, "real": result.real})
    return _finish(cfg, {**results, "config": to_primitive(cfg)}, markdown, scalars)


def run_forecast(
    cfg: DictConfig, module: ForecastingStage, stored: dict[str, Any], name: str
) -> dict:
    """``eval.task=forecast``: best-of-N ADE / FDE and APD on the held-out clips of ``split``."""
    data_cfg = to_primitive(cfg.data) if cfg.get("data") else stored.get("data")
    datamodule = prepared_datamodule(data_cfg, f"ckpt={cfg.ckpt}")
    e = cfg.eval
    result = run_forecast_protocol(
        module.forecaster(**to_primitive(e.sampling)),
        datamodule.dataset(cfg.split),
        observed_frames=int(e.observed_frames),
        samples_per_input=int(e.samples_per_input),
        repetitions=int(e.repetitions),
        batch_size=int(e.batch_size),
        distance=e.distance,
    )
    results, markdown = forecast_report(name, result, e, cfg.split)
    scalars = flat_scalars({"metrics": result.metrics})
    return _finish(cfg, {**results, "config": to_primitive(cfg)}, markdown, scalars)


def check_config(cfg: DictConfig) -> None:
    """The settings' own checks (before any checkpoint or data is read)."""
    if cfg.eval.task not in TASKS:
        raise ConfigError(f"eval.task must be one of {', '.join(TASKS)}; got {cfg.eval.task!r}")
    frame = cfg.get("motions_frame", "posegpt")
    if frame not in FRAMES:
        raise ConfigError(f"motions_frame={frame!r}: frames are {', '.join(FRAMES)}")
    if cfg.get("motions") and cfg.get("ckpt"):
        raise ConfigError("give ckpt=... or motions=..., not both")
    if cfg.eval.task == "forecast" and not cfg.get("ckpt"):
        raise ConfigError(
            "eval.task=forecast scores a model that forecasts: give ckpt=<its checkpoint>"
        )
    ProtocolSettings.from_config(cfg.eval)  # the protocol's numbers, checked before any data


@report_user_errors
def evaluate(cfg: DictConfig) -> dict:
    """Evaluate what ``cfg`` names (see the module docstring); returns the results."""
    L.seed_everything(cfg.seed, verbose=False)
    check_config(cfg)
    device = resolve_device(cfg.get("device", "auto"))
    if not cfg.get("ckpt"):
        evaluator = build_evaluator(cfg.get("evaluator"), device)
        if not cfg.get("motions"):
            return run_generation(cfg, evaluator, None, "real")
        frame = cfg.get("motions_frame", "posegpt")
        motions: MotionSet = read_motion_set(cfg.motions, "motions", frame, evaluator.num_classes)
        name = cfg.get("name") or Path(cfg.motions).stem
        source = from_motion_set(motions)
        return run_generation(cfg, evaluator, source, name, num_available=len(motions))
    module, stored = load_stage(cfg.ckpt)
    if cfg.eval.task == "forecast" and not isinstance(module, ForecastingStage):
        raise CheckpointError(
            f"ckpt={cfg.ckpt}: a {type(module).__name__} checkpoint cannot forecast "
            "(eval.task=forecast needs a prior)"
        )
    if isinstance(module, ClassifierStage | VQStage):
        return score_stage(cfg, module, stored)
    name = cfg.get("name") or Path(cfg.ckpt).stem
    if isinstance(module, PriorStage) and cfg.get("data"):
        cfg = copy.deepcopy(cfg)
        cfg.data.seq_len = module.scoring_crop(int(cfg.data.seq_len))
    if cfg.eval.task == "forecast":
        return run_forecast(cfg, module.to(device), stored, name)
    if not isinstance(module, GeneratingStage):
        raise CheckpointError(
            f"ckpt={cfg.ckpt}: a {type(module).__name__} checkpoint neither classifies nor "
            "generates motion"
        )
    evaluator = build_evaluator(cfg.get("evaluator"), device)
    generator = module.to(device).motion_generator(**to_primitive(cfg.eval.sampling))
    source = from_generator(generator, int(cfg.eval.batch_size))
    return run_generation(cfg, evaluator, source, name, fallback_data=stored.get("data"))
