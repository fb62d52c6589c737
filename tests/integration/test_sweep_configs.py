"""The ablation experiments expand, with Hydra's own sweeper, into the jobs they name, on
every dataset; launcher=slurm composes with the keys a cluster user sets and becomes the
right sbatch script; SLURM's ranks reach Lightning; a local DDP sweep is refused."""

import os
import runpy

import pytest
import yaml
from hydra import compose, initialize_config_dir
from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.global_hydra import GlobalHydra
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import ConfigCompositionException
from hydra.types import RunMode
from hydra.utils import instantiate
from omegaconf import OmegaConf

import posegpt.cli  # noqa: F401  (registers the resolvers)
from posegpt.errors import ConfigError
from posegpt.sweeps.launch import (
    SLURM_LAUNCHER,
    check_launch,
    check_slurm_tasks,
    relaunches_command,
)
from posegpt.utils.config import build_module
from tests.conftest import CONF, ROOT, compose_config

DATASETS = ["synthetic", "babel", "humanact12", "grab"]
# experiment -> (the stage its jobs train, the swept key, its values)
ABLATIONS = {
    "ablation_codebooks": ("vq", "model.vq.quantizer.num_codebooks", [1, 2, 4]),
    "ablation_codebook_size": ("vq", "model.vq.quantizer.codebook_size", [64, 128, 256, 512]),
    "ablation_downsampling": ("vq", "model.vq.downsample", [2, 4, 8]),
    "ablation_conditioning": ("prior", "model.prior.conditioning", ["token", "sum", "concat"]),
    "ablation_prediction_head": (
        "prior",
        "model.prior.head",
        ["autoregressive", "independent", "flattened"],
    ),
}
# a prior built without a VQ checkpoint: an untrained VQ of the model's size
PRIOR_WITHOUT_CKPT = ["+stage.module.vq_net=${model.vq}", "+stage.module.vq_data.fps=20.0"]


def expand(config_name: str, argv: list[str]) -> list[list[str]]:
    """The jobs Hydra's basic sweeper makes of a ``-m`` command line: the sweep params of
    the composed config, then the command line (which wins), as a cartesian product."""
    parser = OverridesParser.create()
    fixed = [o.input_line for o in parser.parse_overrides(argv) if not o.is_sweep_override()]
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name=config_name, overrides=fixed, return_hydra_config=True)
    GlobalHydra.instance().clear()
    assert cfg.hydra.mode == RunMode.MULTIRUN  # the experiment sweeps without -m too
    params = [f"{k}={v}" for k, v in (cfg.hydra.sweeper.params or {}).items()]
    return BasicSweeper.split_arguments(parser.parse_overrides(params + argv), None)[0]


@pytest.mark.parametrize("experiment", sorted(ABLATIONS))
def test_ablation_expands_into_one_job_per_value_on_any_dataset(tmp_path, cache_dir, experiment):
    stage, key, values = ABLATIONS[experiment]
    extra = PRIOR_WITHOUT_CKPT if stage == "prior" else []
    jobs = expand("train", [f"experiment={experiment}", "model=tiny", *extra])
    assert len(jobs) == len(values)
    for job, value in zip(jobs, values, strict=True):
        cfg = compose_config(tmp_path, cache_dir, "train", job)  # as the sweeper checks it
        assert OmegaConf.select(cfg, key) == value and cfg.stage.name == stage
        assert cfg.run_name == experiment
        module = build_module(cfg.stage.module)  # the knob reaches the model
        net = module.gpt if stage == "prior" else module.net
        if key.endswith("num_codebooks"):
            assert net.quantizer.num_codebooks == value
        elif key.endswith("downsample"):
            assert net.downsample == value
        elif key.endswith("head"):
            assert net.flattened == (value == "flattened")
        elif key.endswith("conditioning"):
            assert net.cond.strategy == value
    for data in DATASETS[1:]:
        cfg = compose_config(tmp_path, cache_dir, "train", [*jobs[-1], f"data={data}"])
        assert cfg.data._target_.startswith(f"posegpt.data.{data}.")
        OmegaConf.to_container(cfg, resolve=True)
    GlobalHydra.instance().clear()


def test_swept_values_can_be_replaced_and_f8_fits_every_size(tmp_path, cache_dir):
    jobs = expand(
        "train", ["experiment=ablation_codebooks", "model.vq.quantizer.num_codebooks=1,8"]
    )
    assert [j[0] for j in jobs] == [
        "model.vq.quantizer.num_codebooks=1",
        "model.vq.quantizer.num_codebooks=8",
    ]
    # stage=pipeline on the command line runs classifier, VQ, prior and evaluation per value
    cfg = compose_config(
        tmp_path, cache_dir, "train", ["experiment=ablation_codebooks", "stage=pipeline"]
    )
    assert cfg.stage.name == "pipeline"
    # f = 8 needs 3 blocks: model=paper has them, model=official as its comment says
    for overrides in (
        ["model=paper"],
        ["model=official", "model.vq.num_blocks=3", "model.vq.layers_per_block=[0,3,3]"],
    ):
        cfg = compose_config(
            tmp_path,
            cache_dir,
            "train",
            ["experiment=ablation_downsampling", "model.vq.downsample=8", *overrides],
        )
        assert build_module(cfg.stage.module).net.downsample == 8
    GlobalHydra.instance().clear()


def test_observed_frames_ablation_is_an_eval_sweep(tmp_path, cache_dir):
    jobs = expand("eval", ["experiment=ablation_observed_frames", "ckpt=prior.ckpt", "data=babel"])
    assert [j[0] for j in jobs] == [f"eval.observed_frames={k}" for k in (5, 10, 20, 30)]
    cfg = compose_config(tmp_path, cache_dir, "eval", jobs[1])
    assert cfg.eval.task == "forecast" and cfg.eval.observed_frames == 10
    assert cfg.run_name == "forecast_observed_frames" and cfg.get("evaluator") is None
    with pytest.raises(ConfigCompositionException, match="ablation_observed_frames.*evaluator"):
        compose_config(tmp_path, cache_dir, "train", ["experiment=ablation_observed_frames"])
    GlobalHydra.instance().clear()


SLURM_ARGS = [
    "launcher=slurm",
    "trainer=ddp",
    "trainer.num_nodes=2",
    "hydra.launcher.partition=gpu",
    "hydra.launcher.account=vision",
    "hydra.launcher.qos=normal",
    "hydra.launcher.timeout_min=2880",
    "hydra.launcher.constraint=a100",
    "hydra.launcher.setup=[module load cuda]",
    "+hydra.launcher.additional_parameters.mail-type=END",
]


def test_slurm_launcher_prints_with_cfg_hydra(monkeypatch, capsys):
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher", reason='pip install -e ".[slurm]"')
    monkeypatch.setattr("sys.argv", ["train.py", *SLURM_ARGS, "--cfg", "hydra"])
    runpy.run_path(str(ROOT / "train.py"), run_name="__main__")  # python train.py ...
    GlobalHydra.instance().clear()
    launcher = yaml.safe_load(capsys.readouterr().out)["hydra"]["launcher"]
    assert launcher["_target_"] == SLURM_LAUNCHER
    assert launcher["partition"] == "gpu" and launcher["account"] == "vision"
    assert launcher["timeout_min"] == 2880 and launcher["qos"] == "normal"
    assert launcher["tasks_per_node"] == launcher["gpus_per_node"] == "${trainer.devices}"
    assert launcher["nodes"] == "${trainer.num_nodes}"


def test_slurm_launcher_writes_the_sbatch_script(tmp_path, monkeypatch):
    """The resolved launcher config, mapped to submitit as the plugin maps it, gives the
    sbatch flags a cluster user expects (a stand-in srun makes submitit's executor build
    without a cluster; nothing is submitted)."""
    submitit = pytest.importorskip("submitit", reason='pip install -e ".[slurm]"')
    from hydra_plugins.hydra_submitit_launcher.config import BaseQueueConf

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("train", overrides=SLURM_ARGS, return_hydra_config=True)
    GlobalHydra.instance().clear()
    OmegaConf.update(cfg, "hydra.sweep.dir", str(tmp_path / "sweep"))
    OmegaConf.update(cfg, "hydra.job.name", "train")
    launcher = instantiate(cfg.hydra.launcher)  # the plugin's SlurmLauncher
    assert type(launcher).__name__ == "SlurmLauncher"
    params = dict(launcher.params)
    assert params["tasks_per_node"] == params["gpus_per_node"] == 2 and params["nodes"] == 2
    fake_bin = tmp_path / "bin"
    fake_bin.mkdir()
    (fake_bin / "srun").write_text("#!/bin/sh\n")
    (fake_bin / "srun").chmod(0o755)
    monkeypatch.setenv("PATH", f"{fake_bin}{os.pathsep}{os.environ['PATH']}")
    executor = submitit.AutoExecutor(folder=params.pop("submitit_folder"), cluster="slurm")
    params.pop("max_num_timeout")
    base = set(OmegaConf.structured(BaseQueueConf).keys())
    executor.update_parameters(**{k if k in base else f"slurm_{k}": v for k, v in params.items()})
    script = executor._executor._make_submission_file_text("python -u job.py", "uid")
    for flag in (
        "--partition=gpu",
        "--account=vision",
        "--qos=normal",
        "--time=2880",
        "--nodes=2",
        "--ntasks-per-node=2",
        "--gpus-per-node=2",
        "--cpus-per-task=8",
        "--mem=64GB",
        "--constraint=a100",
        "--mail-type=END",
    ):
        assert f"#SBATCH {flag}\n" in script, flag
    assert "module load cuda" in script and "srun " in script


SLURM_TASK = {
    "SLURM_NTASKS": "4",
    "SLURM_NTASKS_PER_NODE": "2",
    "SLURM_NNODES": "2",
    "SLURM_PROCID": "3",
    "SLURM_LOCALID": "1",
    "SLURM_NODEID": "1",
    "SLURM_JOB_NAME": "train",
    "SLURM_JOB_ID": "1234",
    "SLURM_NODELIST": "node[1-2]",
}


def test_slurm_starts_the_ranks_lightning_runs(tmp_path, cache_dir, monkeypatch):
    """In a SLURM task (rank 3 of 2 nodes x 2 tasks), trainer=ddp reads its rank and world
    from SLURM and starts no process of its own."""
    from lightning.fabric.plugins.environments import SLURMEnvironment
    from lightning.pytorch.utilities import rank_zero_only

    for key, value in SLURM_TASK.items():
        monkeypatch.setenv(key, value)
    # the trainer sets the process-wide rank (3 here): restored for the tests after this one
    monkeypatch.setattr(rank_zero_only, "rank", rank_zero_only.rank)
    cfg = compose_config(
        tmp_path,
        cache_dir,
        "train",
        ["trainer=ddp", "trainer.accelerator=cpu", "trainer.num_nodes=2"],
    )
    GlobalHydra.instance().clear()
    check_slurm_tasks(cfg.trainer)
    trainer = instantiate(cfg.trainer, logger=False, callbacks=[], enable_progress_bar=False)
    env = trainer.strategy.cluster_environment
    assert isinstance(env, SLURMEnvironment) and env.creates_processes_externally
    assert (trainer.world_size, trainer.global_rank, trainer.local_rank, trainer.node_rank) == (
        4,
        3,
        1,
        1,
    )
    with pytest.raises(
        ConfigError, match="trainer.devices=4, but this SLURM job has 2 tasks per node"
    ):
        check_slurm_tasks(OmegaConf.create({"devices": 4, "num_nodes": 2}), SLURM_TASK)
    with pytest.raises(ConfigError, match="trainer.num_nodes=1, but this SLURM job has 2 nodes"):
        check_slurm_tasks(OmegaConf.create({"devices": 2}), SLURM_TASK)


@pytest.mark.parametrize(
    ("trainer", "relaunches"),
    [
        ({"devices": 2, "strategy": "ddp"}, True),
        ({"devices": "0,1", "accelerator": "gpu"}, True),
        ({"devices": [0, 1], "strategy": "ddp_find_unused_parameters_true"}, True),
        ({"devices": 1, "num_nodes": 2}, True),
        ({"devices": 2, "strategy": "ddp_spawn"}, False),
        ({"devices": 2, "strategy": {"_target_": "DDPStrategy", "start_method": "spawn"}}, False),
        ({"devices": 1, "strategy": "ddp"}, False),
        ({"devices": "auto", "accelerator": "cpu"}, False),
    ],
)
def test_which_trainers_relaunch_the_command(trainer, relaunches):
    assert relaunches_command(OmegaConf.create(trainer)) is relaunches


def test_local_ddp_sweep_is_refused_naming_the_alternatives(tmp_path, cache_dir, capsys):
    from posegpt.cli.train import train_main

    cfg = compose_config(tmp_path, cache_dir, "train", ["trainer=ddp", "hydra.mode=MULTIRUN"])
    with pytest.raises(SystemExit) as stop:
        train_main(cfg)  # refused before any data is built or process started
    GlobalHydra.instance().clear()
    err = capsys.readouterr().err
    assert stop.value.code == 2 and err.startswith(
        "error: trainer.devices=2 with trainer.strategy=ddp"
    )
    for alternative in ("launcher=slurm", "without -m", "trainer.devices=1", "ddp_spawn"):
        assert alternative in err, alternative
    assert not (tmp_path / "run").exists()
    hydra_cfg = OmegaConf.create(
        {"mode": RunMode.MULTIRUN, "launcher": {"_target_": SLURM_LAUNCHER}}
    )
    check_launch(cfg, hydra_cfg)  # SLURM starts the ranks: allowed
    check_launch(cfg, OmegaConf.create({"mode": RunMode.RUN, "launcher": {}}))  # one run: allowed
