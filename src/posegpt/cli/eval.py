"""The body of ``python eval.py``; what is scored depends on what the config names:

- ``ckpt=<classifier or VQ ckpt>``: the stage's own test step on ``split`` (accuracy per
  class and the confusion; reconstruction errors per class, codebook usage, foot skating);
- ``ckpt=<prior ckpt>``: the generation protocol on motions it generates (its
  :class:`~posegpt.stages.inference.PriorSampler`, or any stage that is a
  :class:`~posegpt.evaluation.protocol.GeneratingStage`), drawn with the ``sampling:``
  block; ``eval.task=forecast``: the forecasting protocol; ``eval.task=sequence``:
  sequences of actions (:mod:`posegpt.evaluation.sequence`);
- ``motions=<npz>``: the generation protocol on any model's motions, against the real
  clips of ``data`` (or a ``reference=<npz>``), with the ``evaluator``;
- only an ``evaluator``: the real row (two independent draws of real clips).

With ``style_evaluator.ckpt`` (a style classifier: ``train.py stage=classifier
data.target=style``) and real clips with styles (``data.style_from``), every row also gets
its style accuracy and FID, the FID per style and the (action, style) cells
(:mod:`posegpt.evaluation.styles`); a prior with styles is asked for the real draw's (on
data without styles it makes motions in any style).

Results go to ``<out>/metrics.json`` and ``<out>/metrics.md`` and to the loggers."""

from __future__ import annotations

import copy
import logging
from pathlib import Path
from typing import Any

import lightning as L
from omegaconf import DictConfig

from posegpt.data.datamodule import (
    MotionDataModule,
    MotionDataset,
    build_datamodule,
    prepared_datamodule,
)
from posegpt.errors import CheckpointError, ConfigError, report_user_errors
from posegpt.evaluation.motion_set import RealClips, read_motion_set
from posegpt.evaluation.protocol import (
    ForecastingStage,
    GeneratedSource,
    GeneratingStage,
    ProtocolSettings,
    from_generator,
    from_motion_set,
    novelty_reference,
    real_motions,
    run_forecast_protocol,
    run_generation_protocol,
)
from posegpt.evaluation.sequence import run_sequence_protocol
from posegpt.models.evaluator import FRAMES, MotionEvaluator, build_evaluator
from posegpt.reports.eval_results import (
    flat_scalars,
    forecast_report,
    generation_report,
    sequence_report,
)
from posegpt.sampling.settings import SamplingSettings
from posegpt.stages.base import Stage, run_test_step
from posegpt.stages.classifier import ClassifierStage
from posegpt.stages.inference import PriorSampler
from posegpt.stages.loading import load_stage
from posegpt.stages.prior import PriorStage
from posegpt.stages.vq import VQStage
from posegpt.tracking.dashboards import publish_results
from posegpt.utils.config import flat_config, to_primitive
from posegpt.utils.device import resolve_device

log = logging.getLogger(__name__)

TASKS = ("generation", "forecast", "sequence")


def _finish(cfg: DictConfig, results: dict, markdown: str, scalars: dict[str, float]) -> dict:
    """Write metrics.json and metrics.md, log the scalars, return the results."""
    publish_results(Path(cfg.out), results, markdown, scalars, cfg.get("logger"), flat_config(cfg))
    return results


def score_stage(cfg: DictConfig, module: Stage, stored: dict[str, Any]) -> dict:
    """``ckpt=<classifier or VQ ckpt>``: its test step on ``split`` of its data (or
    ``data=...``; for a VQ at its frame rate and within its frames)."""
    datamodule = build_datamodule(to_primitive(cfg.data) if cfg.get("data") else stored["data"])
    module.check_data(datamodule, stored["data"], f"ckpt={cfg.ckpt}")
    if isinstance(module, ClassifierStage) and cfg.get("hidden_init"):
        module.set_hidden_init(cfg.hidden_init)
    datamodule.prepare_data()
    device, batches = (
        resolve_device(cfg.get("device", "auto")),
        datamodule.eval_dataloader(cfg.split),
    )
    results = run_test_step(module, batches, datamodule.label_names, device)
    results.update({"ckpt": str(cfg.ckpt), "split": cfg.split})
    markdown, scalars = module.report(results, datamodule.label_names, cfg.split)
    return _finish(cfg, results, markdown, scalars)


def run_generation(
    cfg: DictConfig,
    evaluator: MotionEvaluator,
    generated: GeneratedSource | None,
    name: str,
    fallback_data: dict[str, Any] | None = None,
    num_available: int = 2**62,
    extra: dict[str, GeneratedSource] | None = None,
) -> dict:
    """The generation protocol (or the real row alone when ``generated`` is None), on at
    most ``num_available`` motions (a motions= file's), with ``extra`` generated rows."""
    data_cfg = to_primitive(cfg.data) if cfg.get("data") else fallback_data
    frame = cfg.get("motions_frame", "posegpt")
    settings = ProtocolSettings.from_config(cfg.eval, min(cfg.eval.num_samples, num_available))
    reference = cfg.get("reference")
    datamodule = (
        None if reference else prepared_datamodule(data_cfg or evaluator.data_config, "eval.py")
    )
    real, real_desc = real_motions(evaluator, datamodule, cfg.split, reference, frame)
    novelty = None
    if cfg.eval.get("novelty", True) and isinstance(real, RealClips) and cfg.split != "train":
        train = datamodule.dataset("train")
        if len(train):
            novelty = novelty_reference(train, real.fps, evaluator, settings)
        else:
            log.warning("eval.novelty: the data has no train split to compare with; skipped")
    style_evaluator = _style_evaluator(cfg, evaluator, datamodule)
    result = run_generation_protocol(
        evaluator, real, settings, generated, novelty, extra, style_evaluator
    )
    results, markdown = generation_report(
        name, result, settings, real_desc, evaluator, generated is not None
    )
    scalars = flat_scalars({"metrics": result.metrics, "real": result.real, **result.extra})
    return _finish(cfg, {**results, "config": to_primitive(cfg)}, markdown, scalars)


def _style_evaluator(
    cfg: DictConfig, evaluator: MotionEvaluator, datamodule: MotionDataModule | None
) -> MotionEvaluator | None:
    """The style evaluator of ``style_evaluator.ckpt`` (a style classifier), on the action
    evaluator's device; None when no checkpoint is given. Refused for real clips without
    styles, and for a classifier of other labels than the data's styles."""
    node = cfg.get("style_evaluator")
    if not node or node.get("ckpt") in (None, ""):
        return None
    if datamodule is None or not datamodule.style_names:
        raise ConfigError(
            "style_evaluator.ckpt scores styles against real clips that have them: give "
            "data=... with data.style_from (e.g. data.style_from=style on Bandai-Namco)"
        )
    style = build_evaluator(node, evaluator.rotation.device)
    if style.class_names is not None and list(style.class_names) != datamodule.style_names:
        raise ConfigError(
            f"style_evaluator.ckpt={node['ckpt']} classifies {', '.join(style.class_names)}; "
            f"the data's styles are {', '.join(datamodule.style_names)} (train it with "
            "stage=classifier data.target=style)"
        )
    if (
        style.fps is not None
        and evaluator.fps is not None
        and abs(style.fps - evaluator.fps) > 1e-6
    ):
        raise ConfigError(
            f"style_evaluator ({style.description}) expects {style.fps:g} fps motions, the "
            f"action evaluator {evaluator.fps:g}"
        )
    return style


def _split(cfg: DictConfig, stored: dict[str, Any]) -> MotionDataset:
    """The clips of ``split`` of ``data=`` or of the data the checkpoint was trained on."""
    data_cfg = to_primitive(cfg.data) if cfg.get("data") else stored.get("data")
    return prepared_datamodule(data_cfg, f"ckpt={cfg.ckpt}").dataset(cfg.split)


def run_forecast(cfg: DictConfig, model: ForecastingStage, stored: dict, name: str) -> dict:
    """``eval.task=forecast``: best-of-N ADE / FDE and APD on the held-out clips of ``split``."""
    e = cfg.eval
    result = run_forecast_protocol(
        model.forecaster(SamplingSettings.from_config(cfg.sampling)),
        _split(cfg, stored),
        observed_frames=int(e.observed_frames),
        samples_per_input=int(e.samples_per_input),
        repetitions=int(e.repetitions),
        batch_size=int(e.batch_size),
        distance=e.distance,
    )
    results, markdown = forecast_report(name, result, e, cfg.split)
    scalars = flat_scalars({"metrics": result.metrics})
    return _finish(cfg, {**results, "config": to_primitive(cfg)}, markdown, scalars)


def run_sequences(
    cfg: DictConfig, prior: PriorSampler, evaluator: MotionEvaluator, stored: dict, name: str
) -> dict:
    """``eval.task=sequence``: per-segment recognition and the switches' peak accelerations."""
    metrics = run_sequence_protocol(
        prior.sequence_generator(SamplingSettings.from_config(cfg.sampling)),
        evaluator,
        RealClips(_split(cfg, stored), prior.fps),
        prior.fps,
        cfg.eval.sequence,
        int(cfg.eval.batch_size),
        int(cfg.seed),
    )
    results, markdown = sequence_report(name, metrics, f"{cfg.split} split", evaluator)
    scalars = {f"eval/{k}": v for k, v in metrics.items() if isinstance(v, float)}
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
    if cfg.eval.task != "generation" and not cfg.get("ckpt"):
        raise ConfigError(f"eval.task={cfg.eval.task} scores a model: give ckpt=<its checkpoint>")
    ProtocolSettings.from_config(cfg.eval)  # the protocol's numbers, checked before any data
    for key in ("novelty", "foot_lock_row"):
        if not isinstance(cfg.eval.get(key, True), bool):
            raise ConfigError(f"eval.{key} must be true or false, got {cfg.eval[key]!r}")
    SamplingSettings.from_config(cfg.get("sampling"))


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
        frame, num_classes = cfg.get("motions_frame", "posegpt"), evaluator.num_classes
        motions = read_motion_set(cfg.motions, "motions", frame, num_classes)
        name = cfg.get("name") or Path(cfg.motions).stem
        return run_generation(cfg, evaluator, from_motion_set(motions), name, None, len(motions))
    module, stored = load_stage(cfg.ckpt)
    # a prior generates through its sampler (over its own modules); another stage, itself
    model = module.sampler() if isinstance(module, PriorStage) else module
    needs = {"forecast": ForecastingStage, "sequence": PriorSampler}.get(cfg.eval.task, object)
    if not isinstance(model, needs):
        raise CheckpointError(
            f"ckpt={cfg.ckpt}: a {type(module).__name__} checkpoint cannot "
            f"{'forecast' if cfg.eval.task == 'forecast' else 'make sequences'} "
            f"(eval.task={cfg.eval.task} needs a prior)"
        )
    if isinstance(module, ClassifierStage | VQStage):
        return score_stage(cfg, module, stored)
    module.to(device)  # in place: the sampler's modules with it
    name = cfg.get("name") or Path(cfg.ckpt).stem
    if isinstance(model, PriorSampler) and cfg.get("data"):
        cfg = copy.deepcopy(cfg)
        cfg.data.seq_len = model.scoring_crop(int(cfg.data.seq_len))
    if cfg.eval.task == "forecast":
        return run_forecast(cfg, model, stored, name)
    if not isinstance(model, GeneratingStage):
        raise CheckpointError(
            f"ckpt={cfg.ckpt}: {type(module).__name__} neither scores nor generates"
        )
    evaluator = build_evaluator(cfg.get("evaluator"), device)
    if cfg.eval.task == "sequence":
        return run_sequences(cfg, model, evaluator, stored, name)
    sampling = SamplingSettings.from_config(cfg.sampling)
    batch = int(cfg.eval.batch_size)
    source = from_generator(model.motion_generator(sampling), batch)
    extra = {}
    if isinstance(model, PriorSampler) and cfg.eval.get("foot_lock_row", True):
        locked = model.motion_generator(sampling, foot_locked=True)  # the same seeds
        extra["foot_locked"] = from_generator(locked, batch)
    return run_generation(cfg, evaluator, source, name, stored.get("data"), extra=extra)
