"""Every config group composes; bad keys and values fail with Hydra's clear messages."""

import subprocess
import sys
from pathlib import Path

import pytest
from hydra.utils import get_class
from omegaconf import OmegaConf

from posegpt.data.datamodule import build_datamodule
from posegpt.utils.config import build_group, build_module, to_primitive
from tests.conftest import CONF, ROOT

# stage=pipeline runs these in sequence (tests/integration/test_pipeline.py)
STAGES = sorted(p.stem for p in (CONF / "stage").glob("*.yaml") if p.stem != "pipeline")
MODELS = ["tiny", "paper", "official"]
DATA = sorted(p.stem for p in (CONF / "data").glob("*.yaml"))
# what a data config leaves to the user (data=bvh: the class names of one's own library)
DATA_REQUIRES = {"bvh": ["data.class_names=[walk,turn-left,turn-right]"]}
GROUPS = [
    "stage",
    "data",
    "model",
    "trainer",
    "logger",
    "callbacks",
    "experiment",
    "hparams_search",
    "launcher",
    "paths",
    "debug",
    "local",
]


def test_every_config_group_exists():
    for group in GROUPS:
        assert (CONF / group).is_dir(), group


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("stage", STAGES)
def test_stage_by_model_composes_on_synthetic(compose_cfg, stage, model):
    overrides = [f"stage={stage}", "data=synthetic", f"model={model}"]
    if stage == "prior":  # an untrained VQ of the size, as a prior checkpoint rebuilds it
        overrides += ["+stage.module.vq_net=${model.vq}", "+stage.module.vq_data.fps=20.0"]
    cfg = compose_cfg("train", overrides)
    OmegaConf.resolve(cfg)
    assert cfg.stage.name == stage
    module = build_module(cfg.stage.module)  # every size builds every stage
    assert isinstance(module, get_class(cfg.stage.module._target_))
    assert cfg.trainer.use_distributed_sampler is False
    assert cfg.callbacks.model_checkpoint.monitor == cfg.stage.monitor


@pytest.mark.parametrize("data", DATA)
def test_every_data_config_composes_and_builds(compose_cfg, data):
    cfg = compose_cfg("train", [f"data={data}", "stage=classifier", *DATA_REQUIRES.get(data, [])])
    module = to_primitive(cfg.stage.module)
    data_cfg = to_primitive(cfg.data)
    assert len(data_cfg["class_names"]) == data_cfg["num_classes"] == module["num_classes"]
    assert module["class_names"] == data_cfg["class_names"]
    datamodule = build_datamodule(data_cfg)  # reads no file
    assert datamodule.class_names == data_cfg["class_names"]


@pytest.mark.parametrize(
    "overrides",
    [
        ["logger=csv"],
        ["logger=none"],
        ["logger=tensorboard"],
        ["logger=wandb"],
        ["trainer=cpu"],
        ["trainer=ddp_cpu"],
        ["trainer=gpu"],
        ["trainer=ddp"],
        ["debug=default"],
        ["debug=fast_dev_run"],
        ["experiment=quickstart"],
        ["launcher=local"],
    ],
)
def test_group_options_compose(compose_cfg, overrides):
    cfg = compose_cfg("train", overrides)
    OmegaConf.resolve(cfg)


@pytest.mark.parametrize("logger", ["csv", "none", "tensorboard", "wandb"])
def test_every_logger_instantiates(compose_cfg, logger):
    loggers = build_group(compose_cfg("train", [f"logger={logger}"]).get("logger"))
    expected = {"csv": 1, "none": 0, "tensorboard": 2, "wandb": 2}[logger]
    assert len(loggers) == expected


def test_eval_with_wandb_composes_and_builds_its_loggers(compose_cfg):
    # eval.yaml has no stage: the wandb run's job type is the task, train's is the stage
    cfg = compose_cfg("eval", ["ckpt=x.ckpt", "logger=wandb"])
    OmegaConf.resolve(cfg)
    assert cfg.logger.wandb.job_type == "eval"
    loggers = build_group(cfg.logger)
    assert sorted(type(logger).__name__ for logger in loggers) == ["CSVLogger", "WandbLogger"]
    assert compose_cfg("train", ["stage=vq"]).logger.wandb.job_type == "vq"


def test_eval_and_sample_configs_compose(compose_cfg):
    cfg = compose_cfg("eval", ["ckpt=x.ckpt", "data=synthetic"])
    assert cfg.split == "test" and cfg.data._target_.endswith("SyntheticDataModule")
    cfg = compose_cfg("sample", ["num_samples=2", "action=jump"])
    assert cfg.num_samples == 2 and cfg.action == "jump"


def run_cli(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, *args], cwd=cwd, capture_output=True, text=True, timeout=120
    )


def test_cfg_job_prints_the_composed_config():
    proc = run_cli("train.py", "--cfg", "job", "stage=classifier", "data=synthetic", "model=tiny")
    assert proc.returncode == 0, proc.stderr
    printed = OmegaConf.create(proc.stdout)
    assert printed.stage.name == "classifier" and printed.data.num_classes == 12
    assert printed.model.classifier.hidden_dim == 128


def test_wrong_key_and_wrong_group_value_fail_clearly(compose_cfg):
    """Hydra's composition errors, which train.py prints as they are (composed in-process:
    test_cfg_job_prints_the_composed_config runs train.py as a process)."""
    from hydra.errors import HydraException

    with pytest.raises(HydraException, match="no_such_key"):
        compose_cfg("train", ["data.no_such_key=1"])
    with pytest.raises(HydraException, match="Could not find 'model/huge'") as err:
        compose_cfg("train", ["model=huge"])
    assert "tiny" in str(err.value)
