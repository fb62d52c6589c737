"""Checks of a composed ``train.py`` config before any data is built, for what the stages
need of it: an ``optimized_metric`` the run logs (a prior's generated-motion scores only
with an evaluator), and ``stage=pipeline``'s settings (one process, the generation
protocol, an evaluator it can load). ``train.py`` runs them, and a ``-m`` sweep before any
job (:mod:`posegpt.sweeps.launch`)."""

from __future__ import annotations

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from posegpt.errors import ConfigError
from posegpt.utils.device import trainer_devices, trainer_nodes

# What stage=pipeline returns (posegpt.cli.pipeline.run_pipeline): the protocol's
# eval/<metric> and each stage's <stage>/<metric>.
PIPELINE_PREFIXES = ("eval/", "classifier/", "vq/", "prior/")
# The evaluator stage=pipeline loads from the checkpoint of the classifier it trains.
PIPELINE_EVALUATOR = "posegpt.models.evaluator.load_classifier_evaluator"
# What a prior logs only with an evaluator (stage.module.evaluator).
GENERATED_SCORES = ("val/fid", "val/accuracy_generated")


def check_train_config(cfg: DictConfig) -> None:
    """train.py's checks before any data is built: an eval.py experiment (its ``eval``
    settings) given to train.py, and an ``optimized_metric`` the run can never log."""
    if "eval" in cfg:
        choice = _choice(cfg, "experiment") or "<it>"
        raise ConfigError(
            f"experiment={choice} is an eval.py experiment (it sets eval.*, which train.py "
            f"does not read): run python eval.py -m experiment={choice} ckpt=<checkpoint>"
        )
    name = cfg.get("optimized_metric")
    if not name:
        return
    stage = cfg.stage.get("name")
    if stage == "pipeline":
        logged = str(name).startswith(PIPELINE_PREFIXES)
        forms = "eval/<metric> (eval/fid, ...) or <stage>/<metric> (vq/val/mpjpe_mm, ...)"
    else:
        prefixes = ("train/", "val/", "test/") if cfg.get("test") else ("train/", "val/")
        logged = str(name).startswith(prefixes)
        forms = "train/<metric>, val/<metric>, or with test=true test/<metric>"
    if not logged:
        raise ConfigError(f"optimized_metric={name}: stage={stage} never logs it; it gives {forms}")
    if stage == "prior" and name in GENERATED_SCORES and not cfg.stage.module.get("evaluator"):
        raise ConfigError(
            f"optimized_metric={name} needs an evaluator to score generated motions: "
            "stage.module.evaluator (e.g. +evaluator@stage.module.evaluator=classifier "
            "stage.module.evaluator.ckpt=<classifier ckpt>)"
        )


def check_pipeline_config(cfg: DictConfig) -> None:
    """stage=pipeline's checks before anything runs: it neither resumes nor spreads over
    devices, it reports the generation protocol, and an evaluator other than the
    classifier it trains needs its checkpoint."""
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
    if int(cfg.pipeline.samples_per_action) < 0:
        raise ConfigError(
            f"pipeline.samples_per_action must be 0 or more, got {cfg.pipeline.samples_per_action}"
        )
    if cfg.pipeline.evaluation.get("eval", {}).get("task", "generation") != "generation":
        raise ConfigError(
            "pipeline.evaluation.eval.task: the pipeline reports the generation protocol; "
            "score forecasting on the prior's checkpoint afterwards (python eval.py "
            "ckpt=<pipeline dir>/prior/checkpoints/... eval.task=forecast)"
        )
    evaluator = cfg.pipeline.evaluator
    if not evaluator.get("ckpt") and evaluator.get("_target_") != PIPELINE_EVALUATOR:
        raise ConfigError(
            f"pipeline.evaluator.ckpt: {evaluator.get('_target_')} needs its checkpoint (only "
            "the classifier evaluator defaults to the classifier stage's)"
        )


def _choice(cfg: DictConfig, group: str) -> str | None:
    """The option of config group ``group`` this run composed (None when unknown)."""
    if "hydra" in cfg:  # a sweep's config, before Hydra's own is set
        return OmegaConf.select(cfg, f"hydra.runtime.choices.{group}")
    if not HydraConfig.initialized():
        return None
    return HydraConfig.get().runtime.choices.get(group)
