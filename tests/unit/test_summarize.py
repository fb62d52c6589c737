"""collect_runs and python -m posegpt.cli.summarize on multirun folders laid out as Hydra and
train.py / eval.py write them: completed, failed and unfinished jobs, eval results."""

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from posegpt.cli.summarize import main
from posegpt.errors import BadInputError
from posegpt.sweeps.runs import collect_runs, default_metric, latest_multirun, swept_keys
from tests.conftest import ROOT


def write_job(
    job: Path,
    overrides: list[str],
    summary: dict | None = None,
    monitor: str = "val/mpjpe_mm",
    mode: str = "min",
    name: str = "summary.json",
) -> Path:
    (job / ".hydra").mkdir(parents=True)
    (job / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(overrides))
    config = {"stage": {"name": "vq", "monitor": monitor, "mode": mode}, "seed": 42}
    (job / ".hydra" / "config.yaml").write_text(yaml.safe_dump(config))
    if summary is not None:
        (job / name).write_text(json.dumps(summary))
    return job


def completed(mpjpe: float, **extra: float) -> dict:
    metrics = {"val/mpjpe_mm": mpjpe, "train/loss": 1.0, "val/perplexity": 30.0, **extra}
    return {"status": "completed", "best_checkpoint": "", "metrics": metrics}


@pytest.fixture
def multirun(tmp_path: Path) -> Path:
    """Four jobs of a K sweep: two completed, one failed, one without summary.json."""
    root = tmp_path / "multirun-2024-01-01_00-00-00-abcd1234"
    common = ["stage=vq", "data=synthetic", "trainer.max_steps=5"]
    for k, summary in (
        (1, completed(120.0)),
        (2, completed(90.5, **{"val/nan_metric": float("nan")})),
        (4, {"run_dir": "x", "status": "failed", "error": "ConfigError: bad value\nmore"}),
        (8, None),
    ):
        write_job(
            root / str([1, 2, 4, 8].index(k)),
            [*common, f"model.vq.quantizer.num_codebooks={k}"],
            summary,
        )
    (root / "multirun.yaml").write_text("hydra: {}\n")
    return root


def test_collect_runs_lists_every_job_with_its_status(multirun):
    runs = collect_runs(multirun)
    assert [r["job"] for r in runs] == ["0", "1", "2", "3"]
    assert [r["status"] for r in runs] == ["completed", "completed", "failed", "no summary"]
    assert [r["overrides"]["model.vq.quantizer.num_codebooks"] for r in runs] == [1, 2, 4, 8]
    assert runs[0]["overrides"]["trainer.max_steps"] == 5 and runs[0]["overrides"]["stage"] == "vq"
    assert runs[1]["metrics"]["val/mpjpe_mm"] == 90.5
    assert math.isnan(runs[1]["metrics"]["val/nan_metric"])  # a diverged value is kept
    assert runs[2]["error"].startswith("ConfigError: bad value") and runs[2]["metrics"] == {}
    assert "no summary.json" in runs[3]["error"]
    assert all(
        isinstance(r["dir"], Path) and set(r) >= {"dir", "overrides", "metrics", "status"}
        for r in runs
    )
    assert swept_keys(runs) == ["model.vq.quantizer.num_codebooks"]
    assert default_metric(runs) == ("val/mpjpe_mm", "min")


def test_jobs_sort_numerically_and_typed_overrides(tmp_path):
    root = tmp_path / "sweep"
    for i in (10, 2, 1):
        write_job(
            root / str(i),
            [f"seed={i}", "stage.module.lr=1e-3", "data.clip_frames=[40,60]", "+x@y=z"],
            completed(1.0),
        )
    runs = collect_runs(root)
    assert [r["job"] for r in runs] == ["1", "2", "10"]
    assert runs[0]["overrides"] == {
        "seed": 1,
        "stage.module.lr": 1e-3,
        "data.clip_frames": [40, 60],
        "x@y": "z",
    }
    assert swept_keys(runs) == ["seed"]


def test_summarize_writes_markdown_csv_and_plot(multirun, tmp_path, capsys):
    out = tmp_path / "out"
    files = main([str(multirun), "--out", str(out)])
    assert files.markdown == out / "summary.md" and "summary.md" in capsys.readouterr().out
    md = files.markdown.read_text()
    assert (
        "4 jobs (2 completed, 1 of them diverged (NaN or inf in val/nan_metric), 1 failed, "
        "1 without results)" in md
    )
    assert "Best: job 1 (model.vq.quantizer.num_codebooks=2), val/mpjpe_mm = 90.5" in md
    assert "Common overrides: `stage=vq data=synthetic trainer.max_steps=5`" in md
    rows = [line for line in md.splitlines() if line.startswith("| ")]
    assert rows[0] == (
        "| job | model.vq.quantizer.num_codebooks | val/mpjpe_mm | val/nan_metric | "
        "val/perplexity | status |"
    )
    assert rows[1] == "| 0 | 1 | 120 |  | 30 | completed |"
    assert rows[2] == "| 1 | 2 | 90.5 | nan | 30 | completed |"  # NaN shown, not dropped
    assert rows[3] == "| 2 | 4 |  |  |  | failed: ConfigError: bad value |"
    assert rows[4].startswith("| 3 | 8 |  |  |  | no summary: no summary.json")
    with open(files.csv, newline="") as f:
        table = list(csv.DictReader(f))
    assert [r["status"] for r in table] == ["completed", "completed", "failed", "no summary"]
    assert [r["model.vq.quantizer.num_codebooks"] for r in table] == ["1", "2", "4", "8"]
    assert table[1]["val/mpjpe_mm"] == "90.5" and table[0]["train/loss"] == "1"
    assert table[1]["val/nan_metric"] == "nan"
    assert table[2]["error"].startswith("ConfigError") and table[0]["dir"].endswith("/0")
    assert files.plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not (multirun / "summary.md").exists()  # --out was given


def test_metric_choice_and_bad_input(multirun, tmp_path, user_error):
    (tmp_path / "empty").mkdir()
    files = main([str(multirun), "--metric", "val/perplexity"])
    assert files.markdown.parent == multirun
    assert "Metric: `val/perplexity`." in files.markdown.read_text()  # direction unknown
    md = main([str(multirun), "--metric", "train/loss", "--mode", "min"]).markdown.read_text()
    assert "Metric: `train/loss` (lower is better). Best: job 0" in md
    for argv, message in (
        ([str(multirun), "--metric", "val/nope"], "--metric val/nope: no job logged it"),
        ([str(tmp_path / "missing")], "missing: no such folder"),
        ([str(tmp_path / "empty")], "no job folders"),
        ([str(multirun / "0")], "0: this is one job; give its parent multirun folder"),
    ):
        assert message in user_error(main, argv)


def test_jobs_are_ranked_by_their_best_checkpoint_value(tmp_path):
    """The last validation of job 0 is the better one, its best checkpoint the worse one:
    the sweep's Best job (and the plot) follow best/<monitor>, as the checkpoint column
    and Optuna's objective do."""
    root = tmp_path / "multirun"
    for i, (last, best) in enumerate(((50.0, 45.0), (60.0, 30.0))):
        summary = completed(last)
        summary["best"] = {"best/val/mpjpe_mm": best, "best/epoch": 3, "best/step": 40}
        summary["best_checkpoint"] = f"/ckpt/{i}/best.ckpt"
        write_job(root / str(i), [f"seed={i}"], summary)
    runs = collect_runs(root)
    assert runs[1]["metrics"]["best/val/mpjpe_mm"] == 30.0 and runs[1]["metrics"]["best/epoch"] == 3
    files = main([str(root)])
    md = files.markdown.read_text()
    assert "Metric: `best/val/mpjpe_mm` (lower is better). Ranked by the best checkpoint's" in md
    assert "Best: job 1 (seed=1), best/val/mpjpe_mm = 30." in md
    assert "| job | seed | best/val/mpjpe_mm | val/mpjpe_mm |" in md
    with open(files.csv, newline="") as f:
        table = list(csv.DictReader(f))
    assert table[1]["checkpoint"] == "/ckpt/1/best.ckpt" and table[1]["best/val/mpjpe_mm"] == "30"


def test_diverged_jobs_are_counted_and_never_best(tmp_path):
    root = tmp_path / "multirun"
    for i, value in enumerate((float("nan"), 80.0, float("inf"))):
        write_job(root / str(i), [f"seed={i}"], completed(value))
    md = main([str(root)]).markdown.read_text()
    assert "3 jobs (3 completed, 2 of them diverged (NaN or inf in val/mpjpe_mm)" in md
    assert "Best: job 1 (seed=1)" in md
    assert "| 0 | 0 | nan |" in md and "| 2 | 2 | inf |" in md


def test_planned_jobs_that_never_started_are_listed(tmp_path):
    """A sweep stopped after its first job: multirun.yaml (as Hydra's basic sweeper writes
    it: its params and the command line) plans three."""
    root = tmp_path / "multirun"
    write_job(root / "0", ["stage=vq", "model.vq.downsample=2"], completed(70.0))
    multirun = {
        "hydra": {
            "sweeper": {
                "_target_": "hydra._internal.core_plugins.basic_sweeper.BasicSweeper",
                "params": {"model.vq.downsample": "2,4,8"},
            },
            "overrides": {"task": ["stage=vq"]},
        }
    }
    (root / "multirun.yaml").write_text(yaml.safe_dump(multirun))
    runs = collect_runs(root)
    assert [(r["job"], r["status"]) for r in runs] == [
        ("0", "completed"),
        ("1", "not started"),
        ("2", "not started"),
    ]
    assert [r["overrides"]["model.vq.downsample"] for r in runs] == [2, 4, 8]
    md = main([str(root)]).markdown.read_text()
    assert "3 jobs (1 completed, 0 failed, 0 without results, 2 planned but not started)" in md
    multirun["hydra"]["sweeper"] = {
        "_target_": "hydra_plugins.hydra_optuna_sweeper.optuna_sweeper.OptunaSweeper",
        "n_trials": 4,
    }
    (root / "multirun.yaml").write_text(yaml.safe_dump(multirun))
    runs = collect_runs(root)
    assert [r["status"] for r in runs] == ["completed"] + ["not started"] * 3
    assert runs[3]["overrides"] == {}  # Optuna draws a trial's values when it starts


def test_eval_jobs_read_their_metrics_json(tmp_path):
    root = tmp_path / "multirun"
    for i, k in enumerate((5, 10)):
        results = {
            "metrics": {
                "ade": {"mean": 0.1 * k, "ci95": 0.01},
                "apd": {"mean": None, "ci95": None},
            },
            "num_inputs": 3,
            "skipped": 1,
        }
        write_job(
            root / str(i),
            [f"eval.observed_frames={k}", "ckpt=p.ckpt"],
            results,
            monitor=None,
            name="metrics.json",
        )
    runs = collect_runs(root)
    assert [r["status"] for r in runs] == ["completed", "completed"]
    assert runs[1]["metrics"] == {
        "eval/ade": 1.0,
        "eval/ade_ci95": 0.01,
        "eval/num_inputs": 3,
        "eval/skipped": 1,
    }
    assert default_metric(runs) == ("eval/ade", "min")
    assert "| 1 | 10 | 1 | 0.01 | 3 | 1 | completed |" in main([str(root)]).markdown.read_text()
    failed = write_job(root / "2", ["eval.observed_frames=20", "ckpt=p.ckpt"], monitor=None)
    (failed / ".hydra" / "config.yaml").write_text(yaml.safe_dump({"task_name": "eval"}))
    assert collect_runs(root)[2]["error"].startswith("no metrics.json: failed before")


def test_unreadable_files_are_named(tmp_path):
    job = write_job(tmp_path / "m" / "0", ["seed=1"], None)
    (job / "summary.json").write_text("{not json")
    assert "summary.json is unreadable" in collect_runs(tmp_path / "m")[0]["error"]
    (job / ".hydra" / "overrides.yaml").write_text("{a: [")
    with pytest.raises(BadInputError, match="overrides.yaml: unreadable"):
        collect_runs(tmp_path / "m")


def test_latest_multirun(tmp_path, monkeypatch):
    with pytest.raises(BadInputError, match="no multirun folder under"):
        latest_multirun(tmp_path)
    old = tmp_path / "train" / "vq" / "multirun-1"
    new = tmp_path / "train" / "prior" / "multirun-2"
    old.mkdir(parents=True)
    new.mkdir(parents=True)
    os.utime(old, (1, 1))
    monkeypatch.setenv("POSEGPT_LOG_DIR", str(tmp_path))
    assert latest_multirun() == new


def test_python_dash_m_entry_point(multirun):
    proc = subprocess.run(
        [sys.executable, "-m", "posegpt.cli.summarize", str(multirun), "--metric", "val/mpjpe_mm"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (multirun / "summary.csv").is_file() and (multirun / "summary.png").is_file()


def test_plot_of_a_categorical_grid(tmp_path):
    from posegpt.sweeps.plot import plot_sweep

    runs = [
        {
            "job": f"{i}",
            "status": "completed",
            "overrides": {"model.prior.conditioning": c, "seed": s},
            "metrics": {"val/loss": 1.0 + i},
        }
        for i, (c, s) in enumerate((c, s) for s in (1, 2) for c in ("token", "sum", "concat"))
    ]
    runs.append({"job": "6", "status": "failed", "overrides": {"seed": 3}, "metrics": {}})
    fig = plot_sweep(runs, "val/loss", ["model.prior.conditioning", "seed"], "min")
    first, second = fig.axes
    assert [t.get_text() for t in first.get_xticklabels()] == ["token", "sum", "concat"]
    assert first.get_ylabel() == "val/loss (lower is better)"
    assert [t.get_text() for t in first.get_legend().get_texts()] == ["seed=1", "seed=2"]
    assert len(first.lines) == 2 and len(second.lines) == 3  # a mean line per series
    empty = plot_sweep(runs, "val/fid", [], None).axes[0]
    assert "no completed job logged" in empty.texts[0].get_text()
    fig.savefig(tmp_path / "grid.png")
