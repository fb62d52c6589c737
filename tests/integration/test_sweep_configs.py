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
from hydra.types import RunMode
from hydra.utils import instantiate
from omegaconf import OmegaConf

import posegpt.cli  # noqa: F401  (registers the resolvers)
from posegpt.errors import ConfigError, JobFailed
from posegpt.models.heads import AutoregressiveHead, FlattenedHead, IndependentHeads
from posegpt.sweeps.launch import (
    SLURM_LAUNCHER,
    SweepChecks,
    _strategy_name,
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
HEAD_CLASSES = {
    "autoregressive": AutoregressiveHead,
    "independent": IndependentHeads,
    "flattened": FlattenedHead,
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
        elif key.endswith("codebook_size"):
            assert net.quantizer.codebook_size == value
        elif key.endswith("downsample"):
            assert net.downsample == value
        elif key.endswith("head"):
            assert type(net.head) is HEAD_CLASSES[value]
            assert net.flattened == (value == "flattened")
        elif key.endswith("conditioning"):
            assert net.cond.strategy == value
    for data in DATASETS[1:]:
        cfg = compose_config(tmp_path, cache_dir, "train", [*jobs[-1], f"data={data}"])
        assert cfg.data._target_.startswith(f"posegpt.data.{data}.")
        OmegaConf.to_container(cfg, resolve=True)
    GlobalHydra.instance().clear()


def test_the_style_ablation_builds_a_prior_with_and_without_the_style(tmp_path, cache_dir):
    argv = ["experiment=ablation_style", "model=tiny", *PRIOR_WITHOUT_CKPT]
    jobs = expand("train", argv)
    assert [job[0].lower() for job in jobs] == [
        "model.prior.style_cond=true",
        "model.prior.style_cond=false",
    ]
    styles = {}
    for job in jobs:  # on Bandai-Namco by default, and on the synthetic clips' tempo
        cfg = compose_config(tmp_path, cache_dir, "train", job)
        assert cfg.data.style_from == "style" and len(cfg.stage.module.style_names) == 7
        synthetic = [*job, "data=synthetic", "data.style_from=tempo"]
        module = build_module(compose_config(tmp_path, cache_dir, "train", synthetic).stage.module)
        styles[job[0].lower()] = (module.gpt.num_styles, module.style_names)
    assert styles == {
        "model.prior.style_cond=true": (2, ["slow", "fast"]),
        "model.prior.style_cond=false": (0, []),
    }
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
    GlobalHydra.instance().clear()


def sweep_config(overrides: list[str]) -> OmegaConf:
    """The config a ``-m`` sweep starts with (Hydra's own included), as SweepChecks gets it."""
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("train", overrides=overrides, return_hydra_config=True)
    GlobalHydra.instance().clear()
    OmegaConf.update(cfg, "hydra.mode", RunMode.MULTIRUN)
    return cfg


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (
            ["experiment=ablation_observed_frames"],
            "experiment=ablation_observed_frames is an eval.py experiment (it sets eval.*, "
            "which train.py does not read): run python eval.py -m "
            "experiment=ablation_observed_frames",
        ),
        (
            ["hparams_search=optuna", "stage=pipeline"],
            "hparams_search=optuna with stage=pipeline: the search needs a metric and its "
            "direction, and this stage monitors none (stage.mode=null); set optimized_metric=",
        ),
        (
            ["stage=prior", "optimized_metric=val/fid"],
            "optimized_metric=val/fid needs an evaluator to score generated motions",
        ),
        (["optimized_metric=fid"], "optimized_metric=fid: stage=classifier never logs it"),
        (
            ["stage=pipeline", "optimized_metric=val/fid"],
            "optimized_metric=val/fid: stage=pipeline never logs it; it gives eval/<metric>",
        ),
        (
            ["launcher=slurm", "trainer=ddp", "trainer.devices=auto"],
            "trainer.devices='auto' under launcher=slurm: SLURM is asked for tasks",
        ),
        (["trainer=ddp"], "trainer.devices=2 with trainer.strategy=ddp under a -m sweep"),
    ],
)
def test_a_sweep_that_cannot_work_is_refused_before_any_job(overrides, message, capsys):
    """SweepChecks (hydra.callbacks) runs when a -m sweep starts: one error line, exit 2,
    before the sweeper opens a study or the launcher submits or runs anything."""
    if "launcher=slurm" in overrides:
        pytest.importorskip("hydra_plugins.hydra_submitit_launcher", reason="the slurm extra")
    if "hparams_search=optuna" in overrides:
        pytest.importorskip("hydra_plugins.hydra_optuna_sweeper", reason="the sweep extra")
    cfg = sweep_config(overrides)
    with pytest.raises(SystemExit) as stop:
        SweepChecks().on_multirun_start(config=cfg)
    assert stop.value.code == 2
    assert capsys.readouterr().err.startswith(f"error: {message}")


def test_sweeps_that_can_work_pass_the_checks(capsys):
    pytest.importorskip("hydra_plugins.hydra_optuna_sweeper", reason="the sweep extra")
    for overrides in (
        ["hparams_search=optuna", "stage=vq"],
        # the pipeline returns the protocol's scalars: eval/fid can be optimized
        [
            "hparams_search=optuna",
            "stage=pipeline",
            "optimized_metric=eval/fid",
            "hydra.sweeper.direction=minimize",
        ],
        ["stage=prior", "optimized_metric=val/fid", "+stage.module.evaluator.ckpt=c.ckpt"],
        ["experiment=ablation_codebooks"],
    ):
        SweepChecks().on_multirun_start(config=sweep_config(overrides))
    assert capsys.readouterr().err == ""


def test_an_optuna_study_is_per_sweep_unless_named(tmp_path):
    """The default storage is the sweep folder's own SQLite file (two searches never mix
    their trials); a storage and study name on the command line continue a study."""
    pytest.importorskip("hydra_plugins.hydra_optuna_sweeper", reason="the sweep extra")
    cfg = sweep_config(["hparams_search=optuna", "stage=vq", f"hydra.sweep.dir={tmp_path}/s1"])
    assert cfg.hydra.sweeper.storage == f"sqlite:///{tmp_path}/s1/optuna.db"
    assert cfg.hydra.sweeper.study_name == "vq" and cfg.hydra.sweeper.direction == "minimize"
    assert (tmp_path / "s1").is_dir()  # created for the study before the sweep's first job
    named = sweep_config(
        [
            "hparams_search=optuna",
            "hydra.sweeper.storage=sqlite:///old.db",
            "hydra.sweeper.study_name=mine",
        ]
    )
    assert (named.hydra.sweeper.storage, named.hydra.sweeper.study_name) == (
        "sqlite:///old.db",
        "mine",
    )


def test_the_run_id_travels_with_a_pickled_config(monkeypatch):
    """The sweep dir resolved by the launcher's process is the one a job process (SLURM:
    another machine, another RUN_ID) resolves from the pickled config's cache, as Hydra's
    load_sweep_config copies it (OmegaConf.copy_cache)."""
    import pickle

    from posegpt.utils import config as config_module

    cfg = sweep_config([])
    folder = cfg.hydra.sweep.dir
    assert folder.endswith(config_module.RUN_ID)
    received = pickle.loads(pickle.dumps(cfg))
    monkeypatch.setattr(config_module, "RUN_ID", "another1")
    OmegaConf.clear_resolver("run_id")
    config_module.register_resolvers()
    try:
        fresh = sweep_config([])
        assert fresh.hydra.sweep.dir.endswith("another1")  # a fresh process's own id
        fresh = sweep_config([])
        OmegaConf.copy_cache(from_config=received, to_config=fresh)
        assert fresh.hydra.sweep.dir == folder
    finally:
        monkeypatch.undo()
        OmegaConf.clear_resolver("run_id")
        config_module.register_resolvers()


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
    assert launcher["tasks_per_node"] == "${trainer.devices}"
    assert launcher["gpus_per_node"] == "${slurm_gpus:${trainer.accelerator},${trainer.devices}}"
    assert launcher["nodes"] == "${trainer.num_nodes}"


def sbatch_script(tmp_path, monkeypatch, overrides: list[str]) -> str:
    """The sbatch script the resolved launcher config gives, mapped to submitit as the
    plugin maps it (a stand-in srun makes submitit's executor build without a cluster;
    nothing is submitted)."""
    submitit = pytest.importorskip("submitit", reason='pip install -e ".[slurm]"')
    from hydra_plugins.hydra_submitit_launcher.config import BaseQueueConf

    cfg = sweep_config(overrides)
    OmegaConf.update(cfg, "hydra.sweep.dir", str(tmp_path / "sweep"))
    OmegaConf.update(cfg, "hydra.job.name", "train")
    launcher = instantiate(cfg.hydra.launcher)  # the plugin's SlurmLauncher
    assert type(launcher).__name__ == "SlurmLauncher"
    params = dict(launcher.params)
    fake_bin = tmp_path / "bin"
    fake_bin.mkdir(exist_ok=True)
    (fake_bin / "srun").write_text("#!/bin/sh\n")
    (fake_bin / "srun").chmod(0o755)
    monkeypatch.setenv("PATH", f"{fake_bin}{os.pathsep}{os.environ['PATH']}")
    executor = submitit.AutoExecutor(folder=params.pop("submitit_folder"), cluster="slurm")
    params.pop("max_num_timeout")
    base = set(OmegaConf.structured(BaseQueueConf).keys())
    executor.update_parameters(**{k if k in base else f"slurm_{k}": v for k, v in params.items()})
    return executor._executor._make_submission_file_text("python -u job.py", "uid")


def test_slurm_launcher_writes_the_sbatch_script(tmp_path, monkeypatch):
    """The sbatch flags a cluster user expects; a CPU trainer requests no GPU."""
    script = sbatch_script(tmp_path, monkeypatch, SLURM_ARGS)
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
    cpu = sbatch_script(tmp_path, monkeypatch, [*SLURM_ARGS, "trainer.accelerator=cpu"])
    assert "#SBATCH --ntasks-per-node=2\n" in cpu and "--gpus-per-node" not in cpu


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
        ({"devices": 2, "strategy": {"_target_": "x.FSDPStrategy"}}, True),
        ({"devices": 1, "strategy": "ddp"}, False),
        ({"devices": "auto", "accelerator": "cpu"}, False),
    ],
)
def test_which_trainers_relaunch_the_command(trainer, relaunches):
    assert relaunches_command(OmegaConf.create(trainer)) is relaunches


def test_strategy_objects_are_named_by_their_class():
    fsdp = OmegaConf.create({"strategy": {"_target_": "lightning.pytorch.strategies.FSDPStrategy"}})
    assert _strategy_name(fsdp) == "FSDPStrategy"
    ddp = OmegaConf.create({"strategy": {"_target_": "DDPStrategy", "start_method": "fork"}})
    assert _strategy_name(ddp) == "DDPStrategy(start_method=fork)"


def test_local_ddp_sweep_is_refused_naming_the_alternatives(tmp_path, cache_dir, caplog):
    """Refused once when the sweep starts (see test_a_sweep_that_cannot_work_is_refused...),
    and by each job: a job of a sweep fails alone (JobFailed, which Hydra's launcher
    catches) instead of exiting the whole sweep."""
    from posegpt.cli.train import train_main

    cfg = compose_config(tmp_path, cache_dir, "train", ["trainer=ddp", "hydra.mode=MULTIRUN"])
    with pytest.raises(JobFailed) as failed:
        train_main(cfg)  # refused before any data is built or process started
    GlobalHydra.instance().clear()
    err = str(failed.value)
    assert err.startswith("error: trainer.devices=2 with trainer.strategy=ddp")
    assert err in caplog.text  # logged as the job fails
    for alternative in ("launcher=slurm", "without -m", "trainer.devices=1", "ddp_spawn"):
        assert alternative in err, alternative
    assert not (tmp_path / "run").exists()
    hydra_cfg = OmegaConf.create(
        {"mode": RunMode.MULTIRUN, "launcher": {"_target_": SLURM_LAUNCHER}}
    )
    check_launch(cfg, hydra_cfg)  # SLURM starts the ranks: allowed
    check_launch(cfg, OmegaConf.create({"mode": RunMode.RUN, "launcher": {}}))  # one run: allowed
