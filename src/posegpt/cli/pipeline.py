"""The body of ``python train.py stage=pipeline`` (``make quickstart``): every stage in
sequence on one dataset, each feeding the next, into one folder: ``classifier/`` (the
evaluator), ``style_classifier/`` (with ``pipeline.style_classifier``: the style
evaluator, a classifier of the data's styles), ``vq/`` (the prior's ``vq_ckpt``), ``prior/`` (scored during training by the
classifier), ``eval/`` (eval.py's protocol on the prior), ``reconstruction/`` (eval.py on
the VQ), ``samples/``, ``plots/``, ``report.md`` and ``summary.json``.

Every step's config is composed from conf/ with Hydra's compose API. A stage's: ``train``
with ``stage=<stage>``, ``pipeline.<stage>`` (its own overrides), this run's command line
(less ``stage`` and ``pipeline.*``: ``trainer.max_epochs=1`` reaches every stage), then
the command line's ``pipeline.<stage>.*`` again (over all the rest); eval.py's and
sample.py's take ``pipeline.evaluation`` and ``pipeline.samples``.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable, Sequence
from functools import reduce
from operator import getitem
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from posegpt.cli.eval import check_config as check_eval_config
from posegpt.cli.eval import evaluate
from posegpt.cli.sample import check_config as check_sample_config
from posegpt.cli.sample import sample
from posegpt.cli.train import train
from posegpt.errors import ConfigError
from posegpt.reports.pipeline import PANELS, TITLES, StageRun, write_report, write_summary
from posegpt.tracking.dashboards import step_loggers
from posegpt.utils.checkpoint_io import read_checkpoint
from posegpt.utils.compose import (
    compose_config,
    force_override,
    merged,
    merged_known,
    run_overrides,
    split_overrides,
)
from posegpt.utils.config import to_primitive
from posegpt.utils.config_checks import check_pipeline_config
from posegpt.viz.curves import epoch_values, plot_curves, read_metrics_csv

log = logging.getLogger(__name__)

STAGES = ("classifier", "vq", "prior")
# pipeline.style_classifier (when set): a classifier stage on the data's styles, the
# evaluation's style evaluator, trained after the action classifier
STYLE_STAGE = "style_classifier"
STAGE_CONFIGS = {STYLE_STAGE: "classifier"}


def pipeline_stages(cfg: DictConfig) -> tuple[str, ...]:
    """The stages the pipeline trains, in order: the style classifier too when
    ``pipeline.style_classifier`` is set."""
    if cfg.pipeline.get(STYLE_STAGE) is None:
        return STAGES
    return ("classifier", STYLE_STAGE, "vq", "prior")


def check_style_stage(stage: DictConfig) -> None:
    """Refuse a style stage that would not train a style classifier, before anything runs."""
    if not stage.data.get("style_from"):
        raise ConfigError(
            "pipeline.style_classifier needs data with a style: data.style_from (e.g. "
            "data.style_from=style on Bandai-Namco)"
        )
    if stage.data.get("target") != "style":
        raise ConfigError(
            "pipeline.style_classifier trains the style evaluator: give it "
            "{data: {target: style}} (experiment=real_motion_style)"
        )


def stage_overrides(cfg: DictConfig, name: str, overrides: Sequence[str]) -> list[str]:
    """The overrides composing stage ``name`` of the pipeline ``cfg`` run with
    ``overrides`` (its command line)."""
    settings = OmegaConf.to_container(cfg.pipeline[name], resolve=False)
    shared, inside = split_overrides(overrides, "pipeline", drop=["stage"])
    last = [keys[1:] for keys in inside if keys[0] == name and len(keys) > 1]
    return [
        f"stage={STAGE_CONFIGS.get(name, name)}",
        *(force_override(key, value) for key, value in settings.items()),
        *shared,
        *(force_override(".".join(keys), reduce(getitem, keys, settings)) for keys in last),
    ]


def paths_into(cfg: DictConfig, out: Path) -> dict[str, Any]:
    """The pipeline's ``paths`` (unresolved) with ``output_dir`` set to a step's ``out``."""
    return {**OmegaConf.to_container(cfg.paths, resolve=False), "output_dir": str(out)}


def stage_config(cfg: DictConfig, name: str, run_dir: Path, overrides: Sequence[str]) -> DictConfig:
    """The train.py config of stage ``name`` of the pipeline ``cfg`` composed with
    ``overrides`` (the command line: :func:`stage_overrides`), writing to ``run_dir``
    under the pipeline's paths and loggers."""
    stage = compose_config("train", stage_overrides(cfg, name, overrides))
    stage = OmegaConf.masked_copy(stage, [key for key in stage if key != "pipeline"])
    OmegaConf.set_struct(stage, True)
    stage.paths = paths_into(cfg, run_dir)
    loggers = step_loggers(cfg, name, run_dir.parent)
    if loggers:
        stage.logger = loggers
    return stage


def train_stage(stage: DictConfig, name: str) -> StageRun:
    """Train stage ``name`` with its config ``stage``; returns what the next steps need."""
    run_dir = Path(stage.paths.output_dir)
    log.info("pipeline: training the %s -> %s", name, run_dir)
    final, seconds = timed(train, stage)
    summary = json.loads((run_dir / "summary.json").read_text())
    checkpoint = Path(summary["best_checkpoint"] or run_dir / "checkpoints" / "last.ckpt")
    epoch = int(read_checkpoint(checkpoint)["epoch"])
    csv_path = run_dir / "metrics.csv"
    rows = read_metrics_csv(csv_path) if csv_path.is_file() else []
    at_epoch = epoch_values(rows, epoch) if rows else final
    tests = {k: v for k, v in final.items() if k.startswith("test/")}
    return StageRun(name, run_dir, checkpoint, epoch, {**at_epoch, **tests}, seconds, rows)


def eval_step_config(
    cfg: DictConfig, out: Path, ckpt: str, evaluator: dict, style_ckpt: str | None = None
) -> DictConfig:
    """eval.py's config for the protocol on the prior (``pipeline.evaluation`` merged in),
    with the style classifier ``style_ckpt`` as its style evaluator when given."""
    fixed = {"evaluator": evaluator, "logger": step_loggers(cfg, "eval", out.parent)}
    if style_ckpt is not None:
        fixed["style_evaluator"] = {**evaluator, "ckpt": style_ckpt}
    return step_config(cfg, "eval", "evaluation", out, ckpt, {"name": "PoseGPT"}, fixed)


def reconstruction_step_config(cfg: DictConfig, out: Path, ckpt: str) -> DictConfig:
    """eval.py's config scoring the VQ's reconstructions (``pipeline.evaluation`` merged
    in: the same split as the protocol)."""
    fixed = {"logger": step_loggers(cfg, "reconstruction", out.parent)}
    return step_config(cfg, "eval", "evaluation", out, ckpt, {}, fixed)


def sample_step_config(cfg: DictConfig, out: Path, ckpt: str) -> DictConfig:
    """sample.py's config for ``pipeline.samples_per_action`` samples of every action."""
    count = max(int(cfg.pipeline.samples_per_action) * int(cfg.data.num_classes), 1)
    defaults = {"num_samples": count, "action": None}
    return step_config(cfg, "sample", "samples", out, ckpt, defaults, {})


def step_config(
    cfg: DictConfig,
    config_name: str,
    section: str,
    out: Path,
    ckpt: str,
    defaults: dict[str, Any],
    fixed: dict[str, Any],
) -> DictConfig:
    """eval.py's or sample.py's config (``config_name``) on ``ckpt`` into ``out``: its
    file with the pipeline's seed and ``defaults``, then ``pipeline.<section>`` (keys the
    file has), then ``fixed``."""
    step = merged(compose_config(config_name), {"seed": cfg.seed, **defaults})
    unknown = f"{config_name}.py has no such key (its keys are in conf/{config_name}.yaml)"
    step = merged_known(step, to_primitive(cfg.pipeline[section]), f"pipeline.{section}", unknown)
    paths = paths_into(cfg, out)
    return merged(step, {"ckpt": ckpt, "out": str(out), "paths": paths, **fixed})


def timed(function: Callable[[DictConfig], Any], cfg: DictConfig) -> tuple[Any, float]:
    """``function(cfg)`` and its wall time in seconds."""
    start = time.perf_counter()
    return function(cfg), time.perf_counter() - start


def run_pipeline(cfg: DictConfig, overrides: Sequence[str] | None = None) -> dict[str, float]:
    """Run every stage, the evaluation and the samples into ``cfg.paths.output_dir``;
    writes report.md and summary.json there and returns the scalars (``eval/fid``, ...,
    ``<stage>/<metric>``). The stages' configs are composed with ``overrides``: the ones
    ``cfg`` was composed with (None: this Hydra run's)."""
    check_pipeline_config(cfg)
    evaluator = to_primitive(cfg.pipeline.evaluator)
    out = Path(cfg.paths.output_dir)
    overrides = run_overrides(overrides)
    stages = {name: stage_config(cfg, name, out / name, overrides) for name in pipeline_stages(cfg)}
    styled = STYLE_STAGE in stages
    if styled:
        check_style_stage(stages[STYLE_STAGE])
    check_eval_config(
        eval_step_config(cfg, out / "eval", "<prior>", evaluator, "<style>" if styled else None)
    )
    check_sample_config(sample_step_config(cfg, out / "samples", "<prior>"))
    out.mkdir(parents=True, exist_ok=True)
    OmegaConf.save(cfg, out / "config.yaml", resolve=True)
    started = time.perf_counter()

    runs = {"classifier": train_stage(stages["classifier"], "classifier")}
    evaluator["ckpt"] = evaluator.get("ckpt") or str(runs["classifier"].checkpoint)
    if styled:
        runs[STYLE_STAGE] = train_stage(stages[STYLE_STAGE], STYLE_STAGE)
    runs["vq"] = train_stage(stages["vq"], "vq")
    prior = stages["prior"]
    prior.vq_ckpt = str(runs["vq"].checkpoint)
    if cfg.pipeline.score_prior and prior.stage.module.get("evaluator") is None:
        prior.stage.module.evaluator = {**evaluator, "hidden_init": "zeros"}
    runs["prior"] = train_stage(prior, "prior")
    timings = {name: run.seconds for name, run in runs.items()}

    prior_ckpt, vq_ckpt = str(runs["prior"].checkpoint), str(runs["vq"].checkpoint)
    style_ckpt = str(runs[STYLE_STAGE].checkpoint) if styled else None
    eval_cfg = eval_step_config(cfg, out / "eval", prior_ckpt, evaluator, style_ckpt)
    results, timings["evaluation"] = timed(evaluate, eval_cfg)
    vq_cfg = reconstruction_step_config(cfg, out / "reconstruction", vq_ckpt)
    reconstruction, timings["reconstruction"] = timed(evaluate, vq_cfg)
    sample_cfg = sample_step_config(cfg, out / "samples", prior_ckpt)
    samples = int(cfg.pipeline.samples_per_action) > 0
    timings["samples"] = timed(sample, sample_cfg)[1] if samples else 0.0

    plots = {
        name: plot_curves(run.rows, PANELS[name], out / "plots" / f"{name}.png", TITLES[name])
        for name, run in runs.items()
        if run.rows
    }
    timings["total"] = time.perf_counter() - started
    choices = HydraConfig.get().runtime.choices if HydraConfig.initialized() else {}
    shown = [f"{k}={choices[k]}" for k in ("data", "model", "trainer") if choices.get(k)]
    setting = f"{', '.join(shown) or cfg.data._target_}; seed {cfg.seed}"
    class_names = cfg.data.get("class_names") or []
    report = write_report(out, setting, runs, results, reconstruction, plots, timings, class_names)
    log.info("pipeline: report %s (%.0f s in all)", report, timings["total"])
    return write_summary(out, runs, results, reconstruction, timings)
