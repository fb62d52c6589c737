"""The body of ``python train.py stage=pipeline`` (``make quickstart``): every stage in
sequence on one dataset, each feeding the next, into one folder with ``report.md``.

1. ``classifier/``: stage=classifier; its best checkpoint becomes the evaluator;
2. ``vq/``: stage=vq; its best checkpoint becomes the prior's ``vq_ckpt``;
3. ``prior/``: stage=prior, scored during training by the classifier (``val/fid``,
   ``val/accuracy_generated``);
4. ``eval/``: eval.py's generation protocol on the prior's best checkpoint with the
   classifier as evaluator (``metrics.json``, ``metrics.md``); ``reconstruction/``:
   eval.py on the VQ's best checkpoint (its joint errors and the foot skating of the
   clips and of their reconstructions, on the same split);
5. ``samples/``: sample.py's ``samples.npz`` and GIFs, ``pipeline.samples_per_action`` per
   action;
6. ``plots/<stage>.png`` (training curves from each stage's ``metrics.csv``),
   ``report.md`` and ``summary.json``.

Each stage's config is this run's config without its ``pipeline`` section, with
``pipeline.<stage>`` (the stage's own config group file plus overrides) merged over it,
then the command line's own overrides again (``trainer.max_epochs=1`` reaches every stage;
``pipeline.<stage>.<key>=...`` sets one stage's); evaluation and samples compose eval.py's and sample.py's own configs with
``pipeline.evaluation`` and ``pipeline.samples`` merged over them. Everything runs in this
process through :func:`posegpt.cli.train.train`, :func:`posegpt.cli.eval.evaluate` and
:func:`posegpt.cli.sample.sample`.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import ConfigKeyError

from posegpt.cli.eval import check_config as check_eval_config
from posegpt.cli.eval import evaluate, reconstruction_scalars, skating_rows
from posegpt.cli.sample import check_config as check_sample_config
from posegpt.cli.sample import sample
from posegpt.cli.train import train
from posegpt.errors import ConfigError
from posegpt.metrics.foot_skating import DEFINITION as SKATING_DEFINITION
from posegpt.metrics.foot_skating import skating_table
from posegpt.metrics.report import GENERATION_COLUMNS, flat_scalars, json_safe, markdown_table
from posegpt.models.evaluator import load_classifier_evaluator
from posegpt.sweeps.launch import trainer_devices, trainer_nodes
from posegpt.tracking.dashboards import sweep_job
from posegpt.utils.checkpoints import read_checkpoint
from posegpt.utils.config import to_primitive
from posegpt.utils.filenames import slug
from posegpt.viz.curves import epoch_values, plot_curves, read_metrics_csv

log = logging.getLogger(__name__)

STAGES = ("classifier", "vq", "prior")
# The repository's conf/ (for eval.py's and sample.py's configs outside a Hydra app).
CONF_DIR = Path(__file__).resolve().parents[3] / "conf"

# Curves per stage: one panel per group of keys.
PANELS = {
    "classifier": [["train/loss", "val/loss"], ["train/accuracy", "val/accuracy"]],
    "vq": [
        ["train/loss", "val/loss"],
        ["val/mpjpe_mm", "val/mpjpe_aligned_mm", "val/root_mm"],
        ["val/codebook_usage"],
    ],
    "prior": [
        ["train/loss", "val/loss"],
        ["val/fid"],
        ["val/token_accuracy", "val/accuracy_generated"],
    ],
}
# What the report shows of each stage, at the epoch of the checkpoint passed on.
REPORTED = {
    "classifier": ["val/accuracy", "val/loss", "test/accuracy"],
    "vq": [
        "val/mpjpe_mm",
        "val/mpjpe_aligned_mm",
        "val/root_mm",
        "val/codebook_usage",
        "val/perplexity",
    ],
    "prior": [
        "val/loss",
        "val/token_accuracy",
        "val/perplexity",
        "val/fid",
        "val/accuracy_generated",
    ],
}
TITLES = {
    "classifier": "Classifier (the evaluator)",
    "vq": "VQ auto-encoder",
    "prior": "GPT prior",
}


@dataclass
class StageRun:
    """A trained stage: its run dir, the checkpoint passed on (the best, else the last),
    the epoch it was saved at, the values logged in that epoch (plus test metrics), the
    wall time and the rows of its metrics.csv (none without a CSV logger)."""

    name: str
    run_dir: Path
    checkpoint: Path
    epoch: int
    metrics: dict[str, float]
    seconds: float
    rows: list[dict[str, float]]


def command_line_keys() -> list[str]:
    """The keys this run's command line sets (``trainer.max_epochs``,
    ``pipeline.vq.trainer.max_epochs``, ...; not config group choices nor deletions), when
    Hydra runs it."""
    if not HydraConfig.initialized():
        return []
    hydra_cfg = HydraConfig.get()
    groups = set(hydra_cfg.runtime.choices)
    keys = []
    for override in OverridesParser.create().parse_overrides(list(hydra_cfg.overrides.task)):
        key = override.key_or_group
        if not (override.is_delete() or key in groups or key.startswith("hydra.")):
            keys.append(key)
    return keys


def paths_into(cfg: DictConfig, out: Path) -> dict[str, Any]:
    """The pipeline's ``paths`` (unresolved) with ``output_dir`` set to a step's ``out``."""
    return {**OmegaConf.to_container(cfg.paths, resolve=False), "output_dir": str(out)}


def stage_config(
    cfg: DictConfig,
    name: str,
    out: Path,
    keep: list[str] | None = None,
    **values: Any,
) -> DictConfig:
    """The train.py config of stage ``name``: ``cfg`` without its pipeline section, with
    ``pipeline.<name>`` merged over it, then ``values``, writing to ``out``.

    The keys ``keep`` (default: the command line's) are set again afterwards, so they win
    over the stage file's own values: ``trainer.max_epochs=1`` reaches every stage, and
    ``pipeline.<name>.trainer.max_epochs=5`` wins over it for that stage.
    """
    if name not in cfg.pipeline:
        raise ConfigError(f"pipeline.{name}: missing (the stages are {', '.join(STAGES)})")
    base = OmegaConf.masked_copy(cfg, [key for key in cfg if key != "pipeline"])
    OmegaConf.set_struct(base, False)
    merged = OmegaConf.merge(base, cfg.pipeline[name])
    keys = command_line_keys() if keep is None else keep
    own = f"pipeline.{name}."
    shared = [k for k in keys if not k.startswith("pipeline.")]
    for key in shared + [k for k in keys if k.startswith(own)]:  # this stage's keys last
        value = OmegaConf.select(cfg, key, throw_on_missing=False)
        OmegaConf.update(merged, key.removeprefix(own), value, merge=False, force_add=True)
    merged = OmegaConf.merge(merged, values, {"paths": paths_into(cfg, out), "ckpt_path": None})
    OmegaConf.set_struct(merged, True)
    return merged


@contextmanager
def _hydra_context() -> Iterator[None]:
    """Hydra's config loader: the running app's, or one over the repository's conf/."""
    if GlobalHydra.instance().is_initialized():
        yield
        return
    if not CONF_DIR.is_dir():
        raise ConfigError(
            f"the pipeline composes eval.py's and sample.py's configs from {CONF_DIR}, "
            "which is missing: run it from a source checkout (python train.py stage=pipeline)"
        )
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        yield


def step_config(
    config_name: str,
    section: str,
    cfg: DictConfig,
    defaults: dict[str, Any],
    fixed: dict[str, Any],
) -> DictConfig:
    """eval.py's or sample.py's config (``config_name``), with ``defaults``, then the
    pipeline's overrides ``pipeline.<section>`` (resolved in ``cfg``), then ``fixed``."""
    with _hydra_context():
        composed = compose(config_name=config_name)
    OmegaConf.set_struct(composed, False)
    merged = OmegaConf.merge(composed, defaults)
    OmegaConf.set_struct(merged, True)
    try:  # struct: a misspelt key of pipeline.<section> is an error, not ignored
        merged = OmegaConf.merge(merged, to_primitive(cfg.pipeline[section]))
    except ConfigKeyError as err:
        key = f"pipeline.{section}.{err.full_key}" if err.full_key else f"pipeline.{section}"
        raise ConfigError(
            f"{key}: {config_name}.py has no such key (its keys are in conf/{config_name}.yaml)"
        ) from err
    OmegaConf.set_struct(merged, False)
    merged = OmegaConf.merge(merged, fixed)
    OmegaConf.set_struct(merged, True)
    return merged


def train_stage(cfg: DictConfig, name: str, out: Path, **values: Any) -> StageRun:
    """Train stage ``name`` into ``out / name``; returns what the next steps need."""
    run_dir = out / name
    log.info("pipeline: training the %s -> %s", name, run_dir)
    start = time.perf_counter()
    loggers = step_loggers(cfg, name, out)
    final = train(
        stage_config(cfg, name, run_dir, **({"logger": loggers} if loggers else {}), **values)
    )
    seconds = time.perf_counter() - start
    summary = json.loads((run_dir / "summary.json").read_text())
    checkpoint = Path(summary["best_checkpoint"] or run_dir / "checkpoints" / "last.ckpt")
    epoch = int(read_checkpoint(checkpoint)["epoch"])
    csv_path = run_dir / "metrics.csv"
    rows = read_metrics_csv(csv_path) if csv_path.is_file() else []
    at_epoch = epoch_values(rows, epoch) if rows else final
    tests = {k: v for k, v in final.items() if k.startswith("test/")}
    return StageRun(name, run_dir, checkpoint, epoch, {**at_epoch, **tests}, seconds, rows)


def _choices() -> dict[str, str]:
    """The config group choices of this run (data, model, ...), when Hydra knows them."""
    if not HydraConfig.initialized():
        return {}
    return {k: str(v) for k, v in HydraConfig.get().runtime.choices.items() if v is not None}


def _target(function: Any) -> str:
    return f"{function.__module__}.{function.__qualname__}"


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


def eval_step_config(cfg: DictConfig, out: Path, ckpt: str, evaluator: dict) -> DictConfig:
    """eval.py's config for the protocol on the prior (``pipeline.evaluation`` merged in)."""
    if cfg.pipeline.evaluation.get("eval", {}).get("task", "generation") != "generation":
        raise ConfigError(
            "pipeline.evaluation.eval.task: the pipeline reports the generation protocol; "
            "score forecasting on the prior's checkpoint afterwards (python eval.py "
            "ckpt=<pipeline dir>/prior/checkpoints/... eval.task=forecast)"
        )
    return step_config(
        "eval",
        "evaluation",
        cfg,
        {"seed": cfg.seed, "name": "PoseGPT"},
        {
            "ckpt": ckpt,
            "evaluator": evaluator,
            "out": str(out),
            "paths": paths_into(cfg, out),
            "logger": step_loggers(cfg, "eval", out.parent),
        },
    )


def reconstruction_step_config(cfg: DictConfig, out: Path, ckpt: str) -> DictConfig:
    """eval.py's config scoring the VQ's reconstructions (``pipeline.evaluation`` merged
    in: the same split as the protocol)."""
    return step_config(
        "eval",
        "evaluation",
        cfg,
        {"seed": cfg.seed},
        {
            "ckpt": ckpt,
            "out": str(out),
            "paths": paths_into(cfg, out),
            "logger": step_loggers(cfg, "reconstruction", out.parent),
        },
    )


def sample_step_config(cfg: DictConfig, out: Path, ckpt: str) -> DictConfig:
    """sample.py's config for ``pipeline.samples_per_action`` samples of every action."""
    count = int(cfg.pipeline.samples_per_action) * int(cfg.data.num_classes)
    return step_config(
        "sample",
        "samples",
        cfg,
        {"seed": cfg.seed, "num_samples": max(count, 1), "action": None},
        {"ckpt": ckpt, "out": str(out), "paths": paths_into(cfg, out)},
    )


def run_pipeline(cfg: DictConfig) -> dict[str, float]:
    """Run every stage, the evaluation and the samples into ``cfg.paths.output_dir``;
    writes report.md and summary.json there and returns the scalars (``eval/fid``, ...,
    ``<stage>/<metric>``)."""
    if cfg.get("ckpt_path"):
        raise ConfigError(
            "ckpt_path: the pipeline does not resume; resume the stage that stopped alone "
            "(python train.py stage=<stage> <its overrides> ckpt_path=...) and feed it on by hand"
        )
    processes = trainer_devices(cfg.trainer) * trainer_nodes(cfg.trainer)
    if processes > 1:
        raise ConfigError(
            f"trainer.devices x trainer.num_nodes = {processes}: the pipeline runs in one "
            "process on one device (trainer=cpu or trainer=gpu); for multi-device training "
            "run the stages one by one (python train.py stage=<stage> trainer=ddp ...)"
        )
    out = Path(cfg.paths.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    OmegaConf.save(cfg, out / "config.yaml", resolve=True)
    p = cfg.pipeline
    if int(p.samples_per_action) < 0:
        raise ConfigError(
            f"pipeline.samples_per_action must be 0 or more, got {p.samples_per_action}"
        )
    evaluator = to_primitive(p.evaluator)
    own_classifier = evaluator.get("_target_") == _target(load_classifier_evaluator)
    if not evaluator.get("ckpt") and not own_classifier:
        raise ConfigError(
            f"pipeline.evaluator.ckpt: {evaluator.get('_target_')} needs its checkpoint (only "
            "the classifier evaluator defaults to the classifier stage's)"
        )
    # eval.py's and sample.py's settings, checked before any training
    check_eval_config(eval_step_config(cfg, out / "eval", ckpt="<prior>", evaluator=evaluator))
    check_sample_config(sample_step_config(cfg, out / "samples", ckpt="<prior>"))
    started = time.perf_counter()

    classifier = train_stage(cfg, "classifier", out)
    if not evaluator.get("ckpt"):
        evaluator["ckpt"] = str(classifier.checkpoint)
    vq = train_stage(cfg, "vq", out)
    prior_values: dict[str, Any] = {"vq_ckpt": str(vq.checkpoint)}
    if p.score_prior and p.prior.stage.module.get("evaluator") is None:
        scorer = {**evaluator, "hidden_init": "zeros"}
        prior_values["stage"] = {"module": {"evaluator": scorer}}
    prior = train_stage(cfg, "prior", out, **prior_values)
    stages = {"classifier": classifier, "vq": vq, "prior": prior}

    log.info("pipeline: evaluating %s", prior.checkpoint)
    start = time.perf_counter()
    eval_dir = out / "eval"
    results = evaluate(eval_step_config(cfg, eval_dir, str(prior.checkpoint), evaluator))
    eval_seconds = time.perf_counter() - start
    log.info("pipeline: scoring the reconstructions of %s", vq.checkpoint)
    start = time.perf_counter()
    reconstruction = evaluate(
        reconstruction_step_config(cfg, out / "reconstruction", str(vq.checkpoint))
    )
    reconstruction_seconds = time.perf_counter() - start

    start = time.perf_counter()
    samples_dir = out / "samples"
    if int(p.samples_per_action):
        sample(sample_step_config(cfg, samples_dir, str(prior.checkpoint)))
    sample_seconds = time.perf_counter() - start

    plots = {}
    for name, run in stages.items():
        if run.rows:
            plots[name] = plot_curves(
                run.rows, PANELS[name], out / "plots" / f"{name}.png", TITLES[name]
            )
    timings = {name: run.seconds for name, run in stages.items()}
    timings.update(
        evaluation=eval_seconds, reconstruction=reconstruction_seconds, samples=sample_seconds
    )
    timings["total"] = time.perf_counter() - started
    report = write_report(out, cfg, stages, results, reconstruction, samples_dir, plots, timings)

    scalars = flat_scalars({"metrics": results["metrics"], "real": results["real"]})
    scalars.update(
        {f"reconstruction/{k}": v for k, v in reconstruction_scalars(reconstruction).items()}
    )
    for name, run in stages.items():
        scalars.update({f"{name}/{k}": v for k, v in run.metrics.items()})
    summary = {
        "run_dir": str(out),
        "report": str(report),
        "checkpoints": {name: str(run.checkpoint) for name, run in stages.items()},
        "seconds": timings,
        "metrics": scalars,
    }
    (out / "summary.json").write_text(json.dumps(json_safe(summary), indent=2))
    log.info("pipeline: report %s (%.0f s in all)", report, timings["total"])
    return scalars


def _format(value: float | None) -> str:
    if value is None:
        return "-"
    return f"{value:.4g}"


def _last_logged(rows: list[dict[str, float]], key: str) -> tuple[int, float]:
    """The epoch and value of the last row that logged ``key``."""
    row = max((r for r in rows if key in r), key=lambda r: (r.get("step", 0), r.get("epoch", 0)))
    return int(row.get("epoch", -1)), row[key]


def _relative(path: Path, out: Path) -> str:
    return path.resolve().relative_to(out.resolve()).as_posix()


def write_report(
    out: Path,
    cfg: DictConfig,
    stages: dict[str, StageRun],
    results: dict,
    reconstruction: dict,
    samples_dir: Path,
    plots: dict[str, Path],
    timings: dict[str, float],
) -> Path:
    """``<out>/report.md``: the protocol's table (generated vs real), the foot skating of
    the VQ's reconstructions (``reconstruction``: eval.py's results on the VQ), each
    stage's figures at the checkpoint passed on, the wall times, the curves and the
    sample GIFs."""
    choices = _choices()
    setting = ", ".join(f"{k}={choices[k]}" for k in ("data", "model", "trainer") if k in choices)
    lines = [
        "# PoseGPT pipeline",
        "",
        f"{setting or cfg.data._target_}; seed {cfg.seed}. Each stage feeds the next: the "
        "classifier is the evaluator, the VQ's checkpoint the prior's `vq_ckpt`; the "
        "checkpoint passed on is each stage's best by its monitored metric. Settings: "
        "`config.yaml` (and each stage's own).",
        "",
        "## Generated vs real",
        "",
        markdown_table(
            {"Real": results["real"], "PoseGPT": results["metrics"]}, GENERATION_COLUMNS
        ),
        "",
        f"{results['num_samples']} motions per set, mean ± 1.96 std / sqrt(n) over "
        f"n = {results['repetitions']} repetitions; real motions: {results['real_motions']}; "
        f"evaluator: {results['evaluator']}. Real row: two independent draws of real clips. "
        f"{SKATING_DEFINITION} "
        "Details: [eval/metrics.md](eval/metrics.md), [eval/metrics.json](eval/metrics.json).",
        "",
        "## Reconstructed vs real",
        "",
        skating_table(skating_rows(reconstruction)),
        "",
        f"The VQ's reconstructions of the {reconstruction['num_clips']} clips of the "
        f"{reconstruction['split']} split: MPJPE {reconstruction['mpjpe_mm']:.1f} mm, "
        f"pelvis-aligned {reconstruction['mpjpe_aligned_mm']:.1f} mm, root "
        f"{reconstruction['root_mm']:.1f} mm, codebook usage "
        f"{reconstruction['codebook_usage']:.2f}. "
        "→ : closer to the real clips is better. Details: "
        "[reconstruction/metrics.md](reconstruction/metrics.md).",
        "",
        "## Stages",
        "",
        "| step | wall time | output |",
        "| --- | --- | --- |",
    ]
    for name, run in stages.items():
        lines.append(
            f"| {name} | {run.seconds:.0f} s | `{_relative(run.checkpoint, out)}` "
            f"(epoch {run.epoch}) |"
        )
    lines += [
        f"| evaluation | {timings['evaluation']:.0f} s | `eval/metrics.json` |",
        f"| reconstruction | {timings['reconstruction']:.0f} s | `reconstruction/metrics.json` |",
        f"| samples | {timings['samples']:.0f} s | `samples/` |",
        f"| total | {timings['total']:.0f} s | |",
        "",
    ]
    for name, run in stages.items():
        cells = {}
        for key in REPORTED[name]:
            if key in run.metrics:
                cells[key] = _format(run.metrics[key])
            elif any(key in row for row in run.rows):  # not logged in that epoch
                epoch, value = _last_logged(run.rows, key)
                cells[key] = f"{_format(value)} (epoch {epoch})"
        lines += [
            f"### {TITLES[name]}",
            "",
            f"At epoch {run.epoch} (the checkpoint passed on):",
            "",
            "| " + " | ".join(f"`{k}`" for k in cells) + " |",
            "|" + " --- |" * len(cells),
            "| " + " | ".join(cells.values()) + " |",
            "",
        ]
        if name == "vq":
            lines += [
                "`val/mpjpe_mm`: mean joint error of the reconstruction in millimetres; "
                "`val/mpjpe_aligned_mm`: the same with each frame's pelvis aligned (the pose "
                "alone); `val/root_mm`: the error of the pelvis (the trajectory alone); "
                "`val/codebook_usage`: fraction of codes used over the validation set.",
                "",
            ]
    lines += ["## Training curves", ""]
    if plots:
        lines += [f"![{name}]({_relative(path, out)})" for name, path in plots.items()]
    else:
        lines.append("No curves: the stages logged no `metrics.csv` (use logger=csv or wandb).")
    lines += ["", "## Samples", ""]
    by_action: dict[str, list[Path]] = {}
    names = {slug(name): name for name in cfg.data.get("class_names") or []}
    for path in sorted(samples_dir.glob("sample_*.*")):
        if path.suffix in (".gif", ".mp4"):
            action = path.stem.split("_", 2)[2]  # sample.py's sample_<i>_<slug of label>
            by_action.setdefault(names.get(action, action), []).append(path)
    if by_action:
        lines += [
            "Generated by the prior for each action ([samples/samples.npz](samples/samples.npz) "
            "holds them all):",
            "",
            "| action | samples |",
            "| --- | --- |",
        ]
        for action, paths in by_action.items():
            cells = " ".join(
                f"[![{action}]({_relative(p, out)})]({_relative(p, out)})"
                if p.suffix == ".gif"
                else f"[{p.name}]({_relative(p, out)})"
                for p in paths
            )
            lines.append(f"| {action} | {cells} |")
    else:
        lines.append("No renderings (pipeline.samples_per_action=0 or samples.render=none).")
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path
