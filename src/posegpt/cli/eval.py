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

Protocol results go to ``<out>/metrics.json`` and ``<out>/metrics.md`` and to the loggers.
"""

from __future__ import annotations

import copy
import json
import logging
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import lightning as L
import torch
from hydra.utils import instantiate
from lightning.pytorch.loggers import Logger
from omegaconf import DictConfig

from posegpt.data.datamodule import MotionDataModule, build_datamodule
from posegpt.errors import CheckpointError, ConfigError, report_user_errors
from posegpt.metrics.foot_skating import COLUMNS as SKATING
from posegpt.metrics.foot_skating import DEFINITION as SKATING_DEFINITION
from posegpt.metrics.foot_skating import skating_table
from posegpt.metrics.motion_set import MotionSet, RealClips, read_motion_set
from posegpt.metrics.protocol import (
    ForecastingStage,
    GeneratedSource,
    GeneratingStage,
    MotionPool,
    ProtocolSettings,
    from_generator,
    from_motion_set,
    run_forecast_protocol,
    run_generation_protocol,
)
from posegpt.metrics.reconstruction import per_class_table, reconstruction_scalars
from posegpt.metrics.report import (
    FORECAST_COLUMNS,
    GENERATION_COLUMNS,
    flat_scalars,
    log_results,
    markdown_table,
    write_results,
)
from posegpt.models.evaluator import FRAMES, MotionEvaluator
from posegpt.stages.base import EvalSplit, Stage
from posegpt.stages.checkpoints import load_stage
from posegpt.stages.classifier import ClassifierStage
from posegpt.stages.prior import PriorStage
from posegpt.stages.vq import VQStage
from posegpt.tracking.dashboards import finishing_wandb
from posegpt.utils.config import flat_config, to_primitive

log = logging.getLogger(__name__)

TASKS = ("generation", "forecast")


def run_test(
    module: Stage, batches: Iterable, class_names: list[str], device: torch.device
) -> dict:
    """The stage's own test step (``trainer.test``, as ``train.py test=true`` runs it) over
    ``batches`` of clips of ``class_names``, on ``device``: its full results
    (:attr:`~posegpt.stages.base.Stage.test_results`)."""
    trainer = L.Trainer(
        accelerator="gpu" if device.type == "cuda" else "cpu",
        devices=1,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
    )
    trainer.test(module, datamodule=EvalSplit(batches, class_names), verbose=False)
    return dict(module.test_results)


def _loggers(cfg: DictConfig, out: Path) -> list[Logger]:
    """The ``logger`` group's loggers, writing beside the results in ``out``."""
    nodes = cfg.get("logger") or {}
    return [
        instantiate(node, save_dir=str(out))
        for node in nodes.values()
        if isinstance(node, DictConfig) and "_target_" in node
    ]


def _log(cfg: DictConfig, out: Path, scalars: dict[str, float]) -> None:
    """Send the config and ``scalars`` to the ``logger`` group's loggers, then end their
    wandb run (an evaluation inside a pipeline or notebook must not reuse it)."""
    loggers = _loggers(cfg, out)
    with finishing_wandb(loggers):
        log_results(loggers, scalars, flat_config(cfg))


def _device(cfg: DictConfig) -> torch.device:
    name = cfg.get("device", "auto")
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name not in ("cpu", "cuda"):
        raise ConfigError(f"device must be auto, cpu or cuda; got {name!r}")
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError("device=cuda, but no CUDA device is available")
    return torch.device(name)


def score_classifier(
    cfg: DictConfig, module: ClassifierStage, stored: dict[str, Any], device: torch.device
) -> dict:
    """``ckpt=<classifier ckpt>``: accuracy on ``split`` of its data (or ``data=...``)."""
    if cfg.get("hidden_init"):
        if cfg.hidden_init not in ("randn", "zeros"):
            raise ConfigError(f"hidden_init must be randn or zeros, got {cfg.hidden_init!r}")
        module.net.hidden_init = cfg.hidden_init
    data_cfg = to_primitive(cfg.data) if cfg.get("data") else stored["data"]
    datamodule = build_datamodule(data_cfg)
    datamodule.prepare_data()
    results = run_test(
        module, datamodule.eval_dataloader(cfg.split), datamodule.class_names, device
    )
    results.update({"ckpt": str(cfg.ckpt), "split": cfg.split})
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(results, indent=2))
    scalars = {"eval/accuracy": results["accuracy"]}
    if "map" in results:
        scalars["eval/map"] = results["map"]
    _log(cfg, out, scalars)
    log.info(
        "%s accuracy on %s (%d clips): %.4f",
        type(module).__name__,
        cfg.split,
        results["num_clips"],
        results["accuracy"],
    )
    log.info("metrics written to %s", out / "metrics.json")
    return results


def skating_rows(results: dict[str, Any]) -> dict[str, dict[str, float]]:
    """The foot skating of a VQ's :func:`run_test` results, real clips and
    reconstructions, as rows of :func:`~posegpt.metrics.foot_skating.skating_table`."""
    return {
        "Real clips": {k: results[f"real_{k}"] for k in SKATING},
        "Reconstructed": {k: results[k] for k in SKATING},
    }


def score_vq(
    cfg: DictConfig, module: VQStage, stored: dict[str, Any], device: torch.device
) -> dict:
    """``ckpt=<vq ckpt>``: the reconstruction errors on ``split`` of its data (or
    ``data=...``, at the VQ's frame rate), to metrics.json, metrics.md and the loggers."""
    data_cfg = to_primitive(cfg.data) if cfg.get("data") else stored["data"]
    datamodule = build_datamodule(data_cfg)
    datamodule.require_rotations("a VQ")
    trained = stored["data"]
    datamodule.require_fps(float(trained["fps"]), f"the VQ (ckpt={cfg.ckpt})")
    if datamodule.seq_len > module.net.max_frames:
        raise ConfigError(
            f"data.seq_len={datamodule.seq_len} exceeds the VQ's "
            f"model.vq.max_frames={module.net.max_frames}"
        )
    if datamodule.seq_len != int(trained["seq_len"]):
        log.warning(
            "scoring crops of up to data.seq_len=%d frames; the VQ was trained and "
            "validated on %d (data.seq_len=%d scores those)",
            datamodule.seq_len,
            int(trained["seq_len"]),
            int(trained["seq_len"]),
        )
    datamodule.prepare_data()
    results = run_test(
        module, datamodule.eval_dataloader(cfg.split), datamodule.class_names, device
    )
    results.update({"ckpt": str(cfg.ckpt), "split": cfg.split})
    markdown = per_class_table(results, datamodule.class_names) + (
        f"\n\nCodebook usage {results['codebook_usage']:.3f}, perplexity "
        f"{results['perplexity']:.1f} ({results['num_frames']} frames of {results['num_clips']} "
        f"clips, split {cfg.split})."
    )
    if results["bypass"]:
        markdown += " Quantizer bypassed (model.vq.quantizer.bypass=true): no quantization."
    markdown += (
        f"\n\n{skating_table(skating_rows(results))}\n\n{SKATING_DEFINITION} → : closer to "
        "the real clips is better."
    )
    out = Path(cfg.out)
    json_path, md_path = write_results(out, results, markdown)
    _log(cfg, out, {f"eval/{k}": v for k, v in reconstruction_scalars(results).items()})
    log.info("%s reconstruction on %s:\n%s", type(module).__name__, cfg.split, markdown)
    log.info("metrics written to %s and %s", json_path, md_path)
    return results


def build_evaluator(cfg: DictConfig, device: torch.device) -> MotionEvaluator:
    """The ``evaluator`` group's evaluator, on ``device``."""
    node = cfg.get("evaluator")
    if not node:
        raise ConfigError(
            "the protocol needs an evaluator: evaluator=classifier evaluator.ckpt=<classifier "
            "ckpt> (python train.py stage=classifier ...), or evaluator=a2m_humanact12 "
            "evaluator.ckpt=<the published Action2Motion GRU> for HumanAct12"
        )
    if node.get("ckpt", None) in (None, "???", ""):
        raise ConfigError(f"evaluator.ckpt is required (evaluator: {node._target_})")
    evaluator = instantiate(node)
    if not isinstance(evaluator, MotionEvaluator):
        raise ConfigError(
            f"evaluator._target_ must build a MotionEvaluator, got {type(evaluator).__name__}"
        )
    return evaluator.to(device)


def _datamodule(cfg: DictConfig, fallback: dict[str, Any] | None, what: str) -> MotionDataModule:
    data_cfg = to_primitive(cfg.data) if cfg.get("data") else fallback
    if not data_cfg:
        raise ConfigError(
            f"{what}: which real clips? give data=<name> (or reference=<npz> for motions=...)"
        )
    datamodule = build_datamodule(data_cfg)
    datamodule.prepare_data()
    return datamodule


def _check_labels(
    evaluator: MotionEvaluator, num_classes: int, multi_label: bool, what: str
) -> None:
    if num_classes != evaluator.num_classes:
        raise ConfigError(
            f"{what} has {num_classes} classes, the evaluator ({evaluator.description}) "
            f"{evaluator.num_classes}"
        )
    if evaluator.class_names is not None and multi_label != evaluator.multi_label:
        raise ConfigError(f"{what} and the evaluator disagree on multi-label classes")


def _real_pool(
    cfg: DictConfig, evaluator: MotionEvaluator, fallback_data: dict[str, Any] | None
) -> tuple[MotionPool, str]:
    """The real motions (a reference file or a split of a dataset) and their description."""
    frame = cfg.get("motions_frame", "posegpt")
    if cfg.get("reference"):
        pool = read_motion_set(cfg.reference, "reference", frame, evaluator.num_classes)
        return pool, f"reference={cfg.reference}"
    datamodule = _datamodule(cfg, fallback_data or evaluator.data_config, "eval.py")
    _check_labels(
        evaluator,
        datamodule.num_classes,
        datamodule.multi_label,
        f"data ({type(datamodule).__name__})",
    )
    if evaluator.class_names is not None and list(evaluator.class_names) != datamodule.class_names:
        log.warning(
            "the evaluator's classes (%s) differ from the data's (%s)",
            ", ".join(evaluator.class_names),
            ", ".join(datamodule.class_names),
        )
    pool = RealClips(datamodule.dataset(cfg.split), datamodule.fps)
    return pool, f"{type(datamodule).__name__} {cfg.split} split ({len(pool)} clips)"


def _settings(cfg: DictConfig, num_samples: int | None = None) -> ProtocolSettings:
    e = cfg.eval
    return ProtocolSettings(
        num_samples=num_samples if num_samples is not None else int(e.num_samples),
        repetitions=int(e.repetitions),
        diversity_pairs=int(e.diversity_pairs),
        multimodality_pairs=int(e.multimodality_pairs),
        batch_size=int(e.batch_size),
        pad_short=bool(e.pad_short),
    )


def run_generation(
    cfg: DictConfig,
    evaluator: MotionEvaluator,
    generated: GeneratedSource | None,
    name: str,
    fallback_data: dict[str, Any] | None = None,
    num_available: int | None = None,
) -> dict:
    """The generation protocol (or the real row alone when ``generated`` is None);
    writes metrics.json and metrics.md to ``out`` and logs the scalars."""
    real, real_desc = _real_pool(cfg, evaluator, fallback_data)
    num = int(cfg.eval.num_samples)
    if num_available is not None and num_available < num:
        log.info(
            "eval.num_samples=%d, but the file has %d motions: using all of them",
            num,
            num_available,
        )
        num = num_available
    settings = _settings(cfg, num)
    result = run_generation_protocol(evaluator, real, settings, generated)
    rows = {"Real": result.real}
    if generated is not None:
        rows[name] = result.metrics
    n = settings.repetitions
    scored = min(s["multimodality_classes"] for row in result.repetitions for s in row.values())
    note = (
        f" Multimodality over as few as {scored} of {evaluator.num_classes} classes (those "
        "with two or more motions in a set)."
        if scored < evaluator.num_classes
        else ""
    )
    markdown = "\n".join(
        [
            f"# Evaluation: {name if generated is not None else 'real motions'}",
            "",
            markdown_table(rows, GENERATION_COLUMNS),
            "",
            f"Mean ± 1.96 std / sqrt(n) over n = {n} repetitions (seeds 0..{n - 1}), "
            f"{settings.num_samples} motions per set. Real motions: {real_desc}. Evaluator: "
            f"{evaluator.description}, hidden_init={evaluator.hidden_init}. Real row: two "
            f"independent draws of real motions. → : closer to the real row is better. "
            f"{SKATING_DEFINITION}{note}",
        ]
    )
    results = {
        "metrics": result.metrics,
        "real": result.real,
        "num_samples": settings.num_samples,
        "repetitions": n,
        "real_motions": real_desc,
        "evaluator": evaluator.description,
        "per_repetition": result.repetitions,
        "config": to_primitive(cfg),
    }
    _finish(cfg, results, markdown, {"metrics": result.metrics, "real": result.real})
    return results


def run_forecast(
    cfg: DictConfig, module: ForecastingStage, stored: dict[str, Any], name: str
) -> dict:
    """``eval.task=forecast``: best-of-N ADE / FDE and APD on the held-out clips of ``split``."""
    datamodule = _datamodule(cfg, stored.get("data"), f"ckpt={cfg.ckpt}")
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
    n = int(e.repetitions)
    markdown = "\n".join(
        [
            f"# Forecasting: {name}",
            "",
            markdown_table({name: result.metrics}, FORECAST_COLUMNS),
            "",
            f"Metres; best of N = {e.samples_per_input} samples after {e.observed_frames} "
            f"observed frames, distance={e.distance}, over {result.num_inputs} clips of the "
            f"{cfg.split} split ({result.skipped} too short, skipped). Mean ± 1.96 std / "
            f"sqrt(n) over n = {n} repetitions (seeds 0..{n - 1}).",
        ]
    )
    results = {
        "metrics": result.metrics,
        "num_inputs": result.num_inputs,
        "skipped": result.skipped,
        "per_repetition": result.repetitions,
        "config": to_primitive(cfg),
    }
    _finish(cfg, results, markdown, {"metrics": result.metrics})
    return results


def _finish(cfg: DictConfig, results: dict, markdown: str, sections: dict) -> None:
    out = Path(cfg.out)
    json_path, md_path = write_results(out, results, markdown)
    _log(cfg, out, flat_scalars(sections))
    log.info("\n%s", markdown)
    log.info("metrics written to %s and %s", json_path, md_path)


def _at_trained_length(cfg: DictConfig, module: Any) -> DictConfig:
    """``cfg`` with ``data.seq_len`` cut to the length a prior was trained on where
    ``data=`` crops longer (a data config's own seq_len, e.g. synthetic's 120, is no
    request for motions the prior refuses to generate); unchanged otherwise."""
    trained = module.trained_frames if isinstance(module, PriorStage) else None
    if trained is None or not cfg.get("data") or int(cfg.data.seq_len) <= trained:
        return cfg
    log.info(
        "data.seq_len=%d exceeds the %d frames the prior was trained on: scoring crops of %d",
        int(cfg.data.seq_len),
        trained,
        trained,
    )
    cfg = copy.deepcopy(cfg)
    cfg.data.seq_len = trained
    return cfg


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
    _settings(cfg)  # the protocol's numbers, checked before any data is loaded


@report_user_errors
def evaluate(cfg: DictConfig) -> dict:
    """Evaluate what ``cfg`` names (see the module docstring); returns the results."""
    L.seed_everything(cfg.seed, verbose=False)
    check_config(cfg)
    device = _device(cfg)
    if cfg.get("ckpt"):
        module, stored = load_stage(cfg.ckpt)
        if cfg.eval.task == "forecast" and not isinstance(module, ForecastingStage):
            raise CheckpointError(
                f"ckpt={cfg.ckpt}: a {type(module).__name__} checkpoint cannot forecast "
                "(eval.task=forecast needs a prior)"
            )
        if isinstance(module, ClassifierStage):
            return score_classifier(cfg, module, stored, device)
        if isinstance(module, VQStage):
            return score_vq(cfg, module, stored, device)
        name = cfg.get("name") or Path(cfg.ckpt).stem
        cfg = _at_trained_length(cfg, module)
        if cfg.eval.task == "forecast":
            return run_forecast(cfg, module.to(device), stored, name)
        if not isinstance(module, GeneratingStage):
            raise CheckpointError(
                f"ckpt={cfg.ckpt}: a {type(module).__name__} checkpoint neither classifies nor "
                "generates motion"
            )
        evaluator = build_evaluator(cfg, device)
        generator = module.to(device).motion_generator(**to_primitive(cfg.eval.sampling))
        source = from_generator(generator, int(cfg.eval.batch_size))
        return run_generation(cfg, evaluator, source, name, fallback_data=stored.get("data"))
    evaluator = build_evaluator(cfg, device)
    if cfg.get("motions"):
        motions: MotionSet = read_motion_set(
            cfg.motions, "motions", cfg.get("motions_frame", "posegpt"), evaluator.num_classes
        )
        name = cfg.get("name") or Path(cfg.motions).stem
        return run_generation(
            cfg, evaluator, from_motion_set(motions), name, num_available=len(motions)
        )
    return run_generation(cfg, evaluator, None, "real")
