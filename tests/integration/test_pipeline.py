"""stage=pipeline: its config composes every stage, and `python train.py
experiment=quickstart` on even tinier settings runs classifier, VQ, prior, evaluation and
samples into one folder with report.md, plots, GIFs and metrics.json."""

import json
import re

import pytest
from omegaconf import OmegaConf

from posegpt.cli.pipeline import (
    eval_step_config,
    reconstruction_step_config,
    run_pipeline,
    stage_config,
)
from posegpt.errors import ConfigError
from posegpt.metrics.novelty import NOVELTY_KEYS
from posegpt.models.evaluator import load_classifier_evaluator
from posegpt.stages.classifier import ClassifierStage
from posegpt.stages.vq import VQStage
from posegpt.utils.checkpoint_io import checkpoint_config
from posegpt.utils.config import build_module
from posegpt.utils.config_checks import PIPELINE_EVALUATOR
from tests.conftest import TINY_DATA
from tests.integration.test_eval_protocol import REAL_SKATING_RATIO, SCORES

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("model", ["tiny", "paper"])
def test_pipeline_config_holds_every_stage(compose_cfg, tmp_path, model):
    overrides = [
        "experiment=quickstart",
        f"model={model}",
        "pipeline.vq.trainer.max_epochs=7",
        "+pipeline.prior.stage.module.optim.lr=3e-4",  # a key the quickstart does not list
    ]
    cfg = compose_cfg("train", overrides)
    assert cfg.stage.name == "pipeline" and cfg.optimized_metric is None
    configs = {}
    for name in ("classifier", "vq", "prior"):
        stage = stage_config(cfg, name, tmp_path / name, overrides)
        if name == "prior":
            stage.vq_ckpt = "vq.ckpt"
        OmegaConf.resolve(stage)
        assert "pipeline" not in stage and stage.stage.name == name
        assert stage.paths.output_dir == str(tmp_path / name)
        assert stage.paths.cache_dir == cfg.paths.cache_dir  # the pipeline's paths
        assert stage.callbacks.model_checkpoint.monitor == stage.stage.monitor
        assert stage.callbacks.model_checkpoint.dirpath == str(tmp_path / name / "checkpoints")
        configs[name] = stage
    assert configs["classifier"].trainer.max_epochs == 6 and configs["classifier"].test
    # the evaluator trains on crops as long as the motions it will score
    assert configs["classifier"].data.seq_len == configs["prior"].data.seq_len
    assert configs["vq"].trainer.max_epochs == 7  # the command line over the experiment
    assert configs["vq"].data.seq_len == configs["vq"].model.vq_optim.seq_len
    prior = configs["prior"]
    assert prior.stage.module.vq_ckpt == "vq.ckpt" and prior.stage.module.optim.lr == 3e-4
    assert prior.data.batch_size == prior.model.prior_optim.batch_size
    assert "sample_videos" in prior.callbacks and "sample_videos" not in configs["vq"].callbacks
    assert "reconstruction_videos" not in configs["classifier"].callbacks
    assert isinstance(build_module(configs["vq"].stage.module), VQStage)
    assert isinstance(build_module(configs["classifier"].stage.module), ClassifierStage)
    resolved = OmegaConf.to_container(cfg, resolve=True)
    assert resolved["pipeline"]["evaluator"]["_target_"] == PIPELINE_EVALUATOR
    assert (
        f"{load_classifier_evaluator.__module__}.{load_classifier_evaluator.__qualname__}"
    ) == PIPELINE_EVALUATOR


def test_command_line_overrides_reach_every_stage(compose_cfg, tmp_path):
    overrides = [
        "experiment=quickstart",
        "trainer.max_epochs=1",
        "data.batch_size=8",
        "data.seq_len=48",
        "pipeline.vq.trainer.max_epochs=3",
        "+pipeline.prior.trainer.limit_train_batches=2",
        "+pipeline.prior.stage.module.sampling.top_k=5",
    ]
    cfg = compose_cfg("train", overrides)
    stages = {}
    for name in ("classifier", "vq", "prior"):
        stages[name] = stage_config(cfg, name, tmp_path / name, overrides)
    stages["prior"].vq_ckpt = "vq.ckpt"
    for stage in stages.values():
        OmegaConf.resolve(stage)
    # the quickstart's own per-stage epochs (6, 25, 25) and the stage files' batch sizes
    # and crop lengths give way to the command line; a pipeline.<stage> key wins over it
    assert [stages[n].trainer.max_epochs for n in stages] == [1, 3, 1]
    assert {stages[n].data.batch_size for n in stages} == {8}
    assert {stages[n].data.seq_len for n in stages} == {48}
    assert [stages[n].trainer.limit_train_batches for n in stages] == [None, None, 2]
    sampling = stages["prior"].stage.module.sampling
    assert sampling.top_k == 5 and sampling.temperature == 1.0  # merged into the stage file's
    # composed again from the overrides alone: the experiment's epochs
    untouched = stage_config(cfg, "classifier", tmp_path / "classifier", overrides[:1])
    assert OmegaConf.to_container(untouched, resolve=True)["trainer"]["max_epochs"] == 6


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["trainer=ddp_cpu"], "the pipeline runs in one process on one device"),
        (
            ["evaluator@pipeline.evaluator=a2m_humanact12"],
            "pipeline.evaluator.ckpt: .*load_a2m_evaluator needs its checkpoint",
        ),
        (
            ["+pipeline.evaluation.eval.num_sample=10"],
            "pipeline.evaluation.eval.num_sample: eval.py has no such key",
        ),
        (["+pipeline.evaluation.eval.task=forecast"], "pipeline.evaluation.eval.task"),
        (["pipeline.samples.render=png"], "render must be gif, mp4 or none"),
    ],
)
def test_pipeline_refuses_bad_settings_before_training(compose_cfg, tmp_path, overrides, message):
    overrides = ["experiment=quickstart", *overrides]
    cfg = compose_cfg("train", overrides)
    with pytest.raises(ConfigError, match=message):
        run_pipeline(cfg, overrides)
    assert not (tmp_path / "run" / "classifier").exists()  # nothing trained


def test_pipeline_names_its_wandb_runs_after_its_steps(compose_cfg, tmp_path):
    overrides = ["stage=pipeline", "logger=wandb", "run_name=demo"]
    cfg = compose_cfg("train", overrides)
    out = tmp_path / "run"
    vq = stage_config(cfg, "vq", out / "vq", overrides)
    wandb = OmegaConf.to_container(vq.logger.wandb, resolve=True)
    assert (wandb["name"], wandb["group"], wandb["job_type"]) == ("demo-vq", "run", "vq")
    assert wandb["save_dir"] == str(out / "vq")
    evaluation = eval_step_config(cfg, out / "eval", "prior.ckpt", {"_target_": "x", "ckpt": "c"})
    wandb = OmegaConf.to_container(evaluation.logger.wandb, resolve=True)
    assert (wandb["name"], wandb["group"], wandb["save_dir"]) == (
        "demo-eval",
        "run",
        str(out / "eval"),
    )
    assert "csv" in evaluation.logger
    scoring = reconstruction_step_config(cfg, out / "reconstruction", "vq.ckpt")
    assert scoring.ckpt == "vq.ckpt" and scoring.split == evaluation.split
    wandb = OmegaConf.to_container(scoring.logger.wandb, resolve=True)
    assert (wandb["name"], wandb["save_dir"]) == (
        "demo-reconstruction",
        str(out / "reconstruction"),
    )


def test_pipeline_refuses_to_resume(compose_cfg):
    overrides = ["stage=pipeline", "ckpt_path=x.ckpt"]
    cfg = compose_cfg("train", overrides)
    with pytest.raises(ConfigError, match="the pipeline does not resume"):
        run_pipeline(cfg, overrides)


def test_quickstart_pipeline_end_to_end(tmp_path, compose_cfg):
    run = tmp_path / "run"  # compose_cfg's output_dir
    tiny = [
        *TINY_DATA,
        "trainer.num_sanity_val_steps=0",
        "trainer.log_every_n_steps=1",
        "trainer.limit_train_batches=3",
        "model.vq_optim.batch_size=16",
        "model.vq_optim.seq_len=32",
        "model.prior_optim.batch_size=16",
        "model.prior_optim.seq_len=32",
        "model.prior.num_layers=2",
        "model.prior.width=64",
        "pipeline.classifier.trainer.max_epochs=2",
        "pipeline.vq.trainer.max_epochs=1",
        "pipeline.prior.trainer.max_epochs=2",
        "+pipeline.prior.trainer.limit_train_batches=2",  # a key prior.yaml does not set
        "pipeline.prior.data.token_copies=1",
        "pipeline.prior.stage.module.score_every_n_epochs=1",
        "pipeline.evaluation.eval.num_samples=16",
        "pipeline.evaluation.eval.repetitions=2",
        "pipeline.samples.length=8",
        f"+pipeline.prior.stage.module.token_cache_dir={tmp_path / 'tokens'}",
        # the style as a second condition (the synthetic clips' tempo), with its classifier
        "data.style_from=tempo",
        "pipeline.style_classifier={data:{target:style},trainer:{max_epochs:1},test:true}",
    ]
    # in-process (make quickstart runs train.py experiment=quickstart as a process)
    overrides = ["experiment=quickstart", *tiny]
    run_pipeline(compose_cfg("train", overrides), overrides)

    report = (run / "report.md").read_text()
    assert "| Real |" in report and "| PoseGPT |" in report and "FID ↓" in report
    assert "Skating ratio →" in report and "| Reconstructed |" in report
    assert "## Novelty" in report and "Nearest training clip, joints (m) →" in report
    for key in ("val/mpjpe_mm", "val/mpjpe_aligned_mm", "val/codebook_usage", "val/fid"):
        assert f"`{key}`" in report, key
    for name in ("classifier", "style_classifier", "vq", "prior"):
        png = run / "plots" / f"{name}.png"
        assert png.read_bytes()[:8] == PNG and f"]({png.relative_to(run).as_posix()})" in report
    gifs = sorted((run / "samples").glob("sample_*.gif"))
    assert len(gifs) == 12  # one per action
    for gif in gifs:
        assert gif.read_bytes()[:6] == b"GIF89a" and f"](samples/{gif.name})" in report
    actions = re.findall(r"^\| (\w+) \| \[!\[", report, flags=re.M)
    assert len(actions) == 12 and {"walk", "sit_down", "bow"} <= set(actions)

    results = json.loads((run / "eval" / "metrics.json").read_text())
    styles = {"style_accuracy", "style_fid"}
    for section in ("metrics", "real"):  # the test split: novelty against the train split
        assert set(results[section]) == SCORES | set(NOVELTY_KEYS) | styles
    assert "## Style" in report and "Style accuracy per (action, style) cell" in report
    assert 0 < results["real"]["skating_ratio"]["mean"] < REAL_SKATING_RATIO
    reconstruction = json.loads((run / "reconstruction" / "metrics.json").read_text())
    assert reconstruction["split"] == "test" and reconstruction["ckpt"].endswith(".ckpt")
    assert 0 < reconstruction["real_skating_ratio"] < REAL_SKATING_RATIO
    assert 0 <= reconstruction["contact_fraction"] <= 1
    assert results["num_samples"] == 16 and results["repetitions"] == 2
    summary = json.loads((run / "summary.json").read_text())
    ckpts = summary["checkpoints"]
    # each stage fed the next: the classifier scored, the VQ encoded for the prior
    assert ckpts["classifier"] in results["evaluator"]
    style = checkpoint_config(ckpts["style_classifier"])
    assert style["stage"]["module"]["class_names"] == ["slow", "fast"]
    assert checkpoint_config(ckpts["prior"])["stage"]["module"]["style_names"] == ["slow", "fast"]
    prior = checkpoint_config(ckpts["prior"])
    assert prior["stage"]["module"]["vq_ckpt"] == ckpts["vq"]
    assert prior["stage"]["module"]["evaluator"]["ckpt"] == ckpts["classifier"]
    assert summary["metrics"]["eval/fid"] == results["metrics"]["fid"]["mean"]
    assert summary["metrics"]["reconstruction/real_skating_ratio"] == pytest.approx(
        reconstruction["real_skating_ratio"]
    )
    assert ckpts["vq"] == reconstruction["ckpt"]
    assert set(summary["seconds"]) >= {
        "classifier",
        "vq",
        "prior",
        "evaluation",
        "reconstruction",
        "total",
    }
    with open(run / "prior" / "metrics.csv") as f:
        assert {"val/fid", "val/accuracy_generated"} <= set(f.readline().strip().split(","))
