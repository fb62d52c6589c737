"""Sweeps as a user runs them: the issue's -m command (two VQ jobs, each with its own run
dir and checkpoint) and its summary, the sweep-analysis notebook on that folder, an
ablation experiment whose failing jobs do not stop the sweep, an Optuna search of two
trials in its own SQLite study, and the value a sweeper gets."""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from posegpt.cli.summarize import main
from posegpt.sweeps.runs import collect_runs
from posegpt.utils.checkpoint_io import checkpoint_config
from tests.conftest import ROOT, TINY_DATA
from tests.helpers import execute_notebook

NOTEBOOK = ROOT / "notebooks" / "sweep_analysis.ipynb"
# kept small for time: the done-means command plus data, crop and validation sizes
FAST = [
    *TINY_DATA,
    "trainer=cpu",
    "data.seq_len=32",
    "trainer.limit_val_batches=1",
    "trainer.num_sanity_val_steps=0",
]


def run_train(args: list[str], log_dir: Path, cache_dir: Path) -> subprocess.CompletedProcess:
    env = {
        **os.environ,
        "WANDB_MODE": "disabled",
        "POSEGPT_LOG_DIR": str(log_dir),
        "POSEGPT_CACHE_DIR": str(cache_dir),
    }
    return subprocess.run(
        [sys.executable, "train.py", *args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.fixture(scope="session")
def vq_multirun(tmp_path_factory: pytest.TempPathFactory, cache_dir: Path) -> Path:
    """The folder of ``python train.py -m stage=vq data=synthetic model=tiny
    model.vq.quantizer.num_codebooks=1,2 trainer.max_steps=5`` (on the tiny data)."""
    logs = tmp_path_factory.mktemp("sweep_logs")
    args = ["-m", "stage=vq", "data=synthetic", "model=tiny"]
    args += ["model.vq.quantizer.num_codebooks=1,2", "trainer.max_steps=5", *FAST]
    args += ["callbacks.reconstruction_videos.every_n_epochs=0"]
    proc = run_train(args, logs, cache_dir)
    assert proc.returncode == 0, proc.stderr[-3000:]
    (multirun,) = (logs / "train" / "vq").glob("multirun-*")
    return multirun


def test_vq_sweep_runs_both_jobs_and_the_summary_lists_them(vq_multirun, capsys):
    jobs = sorted(p for p in vq_multirun.iterdir() if p.is_dir())
    assert [p.name for p in jobs] == ["0", "1"]
    for job, k in zip(jobs, (1, 2), strict=True):
        ckpt = job / "checkpoints" / "last.ckpt"
        assert ckpt.is_file()
        assert checkpoint_config(ckpt)["model"]["vq"]["quantizer"]["num_codebooks"] == k
        summary = json.loads((job / "summary.json").read_text())
        assert summary["status"] == "completed" and summary["run_dir"] == str(job)
        # max_steps=5 ends inside the first epoch: the run validates its final weights
        assert {"val/mpjpe_mm", "train/loss"} <= summary["metrics"].keys()

    files = main([str(vq_multirun)])
    runs = collect_runs(vq_multirun)
    assert [r["status"] for r in runs] == ["completed", "completed"]
    with open(files.csv, newline="") as f:
        table = list(csv.DictReader(f))
    assert [row["model.vq.quantizer.num_codebooks"] for row in table] == ["1", "2"]
    for row, run in zip(table, runs, strict=True):
        assert float(row["val/mpjpe_mm"]) == pytest.approx(run["metrics"]["val/mpjpe_mm"], rel=1e-5)
        assert row["checkpoint"] == str(run["dir"] / "checkpoints" / "last.ckpt")
    md = files.markdown.read_text()
    assert "2 jobs (2 completed, 0 failed, 0 without results)" in md
    assert "Metric: `val/mpjpe_mm` (lower is better). Best: job" in md
    assert "| job | model.vq.quantizer.num_codebooks | val/mpjpe_mm |" in md
    assert files.plot.stat().st_size > 5000


@pytest.mark.slow  # 8 s; make test-all runs it (the default suite keeps to 10 minutes)
def test_sweep_analysis_notebook_runs_on_the_sweep(vq_multirun):
    pytest.importorskip("nbclient", reason='the notebook test needs pip install -e ".[dev]"')
    pytest.importorskip("ipykernel", reason='the notebook test needs pip install -e ".[dev]"')
    notebook = execute_notebook(NOTEBOOK, {"POSEGPT_MULTIRUN_DIR": str(vq_multirun)})
    code = [c for c in notebook.cells if c.cell_type == "code"]
    outputs = [o for c in code for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    text = "".join(o.get("text", "") for o in outputs)
    assert f"{vq_multirun}: 2 jobs; swept: model.vq.quantizer.num_codebooks" in text
    assert "metric: val/mpjpe_mm (lower is better)" in text and "best: job" in text
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    assert len(images) == 2  # the sweep plot and the training curves


def test_optuna_search_of_two_trials_in_sqlite(tmp_path, cache_dir):
    optuna = pytest.importorskip("optuna", reason='the Optuna test needs pip install -e ".[sweep]"')
    pytest.importorskip("hydra_plugins.hydra_optuna_sweeper", reason='pip install -e ".[sweep]"')
    args = [
        "-m",
        "hparams_search=optuna",
        "stage=classifier",
        "data=synthetic",
        "model=tiny",
        *FAST,
        "logger=none",
        "trainer.max_steps=3",
        "hydra.sweeper.n_trials=2",
        "stage.module.optim.lr=tag(log, interval(1e-4, 1e-3))",  # replaces the config's range
        "data.batch_size=16",  # one value: out of the search
    ]
    proc = run_train(args, tmp_path / "logs", cache_dir)
    assert proc.returncode == 0, proc.stderr[-3000:]
    (multirun,) = (tmp_path / "logs" / "train" / "classifier").glob("multirun-*")
    # the search's own study, in its sweep folder (a second search would not mix into it)
    storage = f"sqlite:///{multirun / 'optuna.db'}"
    study = optuna.load_study(study_name="classifier", storage=storage)
    assert study.direction == optuna.study.StudyDirection.MAXIMIZE  # val/accuracy, stage.mode
    trials = study.get_trials(deepcopy=False)
    assert [t.state for t in trials] == [optuna.trial.TrialState.COMPLETE] * 2
    assert all(0.0 <= t.value <= 1.0 for t in trials)
    assert all(
        set(t.params) == {"stage.module.optim.lr"}
        and 1e-4 <= t.params["stage.module.optim.lr"] <= 1e-3
        for t in trials
    )
    assert (multirun / "optimization_results.yaml").is_file()
    runs = collect_runs(multirun)  # every trial is a job with the value Optuna got
    # max_steps=3 ends before any checkpoint was selected: the value is the last one
    assert not any("best/val/accuracy" in r["metrics"] for r in runs)
    assert sorted(r["metrics"]["val/accuracy"] for r in runs) == pytest.approx(
        sorted(t.value for t in trials)
    )


def test_a_failed_job_says_so_in_its_summary(tmp_path, cache_dir, capsys):
    from hydra.core.global_hydra import GlobalHydra

    from posegpt.cli.train import train_main
    from tests.conftest import compose_config

    cfg = compose_config(tmp_path, cache_dir, "train", ["data.batch_size=0"], run="sweep/0")
    with pytest.raises(SystemExit):
        train_main(cfg)
    GlobalHydra.instance().clear()
    assert "error: data.batch_size must be positive" in capsys.readouterr().err
    (tmp_path / "sweep" / "0" / ".hydra").mkdir()
    (tmp_path / "sweep" / "0" / ".hydra" / "overrides.yaml").write_text("- data.batch_size=0\n")
    (run,) = collect_runs(tmp_path / "sweep")
    assert run["status"] == "failed" and run["overrides"] == {"data.batch_size": 0}
    assert run["error"] == "ConfigError: data.batch_size must be positive, got 0"


@pytest.mark.slow
def test_an_ablation_sweep_goes_on_past_a_failed_job(tmp_path, cache_dir):
    """``-m experiment=ablation_codebooks data.batch_size=0,16``: the jobs with a bad batch
    size fail alone (status failed, the error logged), the others train with K = 1, 2, 4
    codebooks, and the summary lists all six; the sweep then exits 1 naming the error."""
    args = ["-m", "experiment=ablation_codebooks", "model=tiny", *FAST, "logger=none"]
    args += ["trainer.max_steps=3", "data.batch_size=0,16"]
    args += ["callbacks.reconstruction_videos.every_n_epochs=0"]
    proc = run_train(args, tmp_path / "logs", cache_dir)
    assert proc.returncode == 1, proc.stderr[-3000:]
    assert "error: data.batch_size must be positive, got 0" in proc.stderr
    (multirun,) = (tmp_path / "logs" / "train" / "ablation_codebooks").glob("multirun-*")
    runs = collect_runs(multirun)
    assert [r["status"] for r in runs] == ["failed", "completed"] * 3
    assert [r["overrides"]["model.vq.quantizer.num_codebooks"] for r in runs] == [1, 1, 2, 2, 4, 4]
    assert runs[0]["error"] == "ConfigError: data.batch_size must be positive, got 0"
    for run, k in zip(runs[1::2], (1, 2, 4), strict=True):
        saved = torch.load(run["checkpoint"], map_location="cpu", weights_only=True)
        assert saved["hyper_parameters"]["net"]["quantizer"]["num_codebooks"] == k
        assert saved["state_dict"]["net.quantizer.codebook"].shape[0] == k  # the built VQ's K
        assert "val/mpjpe_mm" in run["metrics"]
    md = main([str(multirun)]).markdown.read_text()
    assert "6 jobs (3 completed, 3 failed, 0 without results)" in md


def test_the_sweeper_gets_the_best_value_and_an_unlogged_metric_fails_the_job(
    tmp_path, cache_dir, capsys
):
    """train_main returns optimized_metric's best value (the best checkpoint's, as
    summary.json records it), not the last one: with mode=max on val/loss, which falls as
    the classifier trains, the two differ. A metric never logged fails the job."""
    from hydra.core.global_hydra import GlobalHydra

    from posegpt.cli.train import train_main
    from tests.conftest import compose_config

    steps = [*FAST, "logger=none", "trainer.max_epochs=3", "trainer.limit_train_batches=2"]
    cfg = compose_config(
        tmp_path, cache_dir, "train", [*steps, "stage.monitor=val/loss", "stage.mode=max"]
    )
    value = train_main(cfg)
    GlobalHydra.instance().clear()
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert value == pytest.approx(summary["best"]["best/val/loss"])
    assert value > summary["metrics"]["val/loss"]  # the last validation's, lower

    cfg = compose_config(
        tmp_path, cache_dir, "train", [*steps, "optimized_metric=val/perplexity"], run="bad"
    )
    with pytest.raises(SystemExit):
        train_main(cfg)
    GlobalHydra.instance().clear()
    assert "error: optimized_metric 'val/perplexity' was not logged" in capsys.readouterr().err
    summary = json.loads((tmp_path / "bad" / "summary.json").read_text())
    assert summary["status"] == "failed" and "val/accuracy" in summary["metrics"]
    assert summary["error"].startswith("ConfigError: optimized_metric 'val/perplexity'")
