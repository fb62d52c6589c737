"""collect_runs and python -m posegpt.summarize on multirun folders laid out as Hydra and
train.py / eval.py write them: completed, failed and unfinished jobs, eval results."""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from posegpt.errors import BadInputError
from posegpt.summarize import collect_runs, latest_multirun, main, swept_keys
from posegpt.sweeps.runs import default_metric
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
    assert "val/nan_metric" not in runs[1]["metrics"]  # undefined values are left out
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
    assert "4 jobs (2 completed, 1 failed, 1 without a summary.json)" in md
    assert "Best: job 1 (model.vq.quantizer.num_codebooks=2), val/mpjpe_mm = 90.5" in md
    assert "Common overrides: `stage=vq data=synthetic trainer.max_steps=5`" in md
    rows = [line for line in md.splitlines() if line.startswith("| ")]
    assert (
        rows[0]
        == "| job | model.vq.quantizer.num_codebooks | val/mpjpe_mm | val/perplexity | status |"
    )
    assert rows[1] == "| 0 | 1 | 120 | 30 | completed |"
    assert rows[3] == "| 2 | 4 |  |  | failed: ConfigError: bad value |"
    assert rows[4].startswith("| 3 | 8 |  |  | no summary: no summary.json")
    with open(files.csv, newline="") as f:
        table = list(csv.DictReader(f))
    assert [r["status"] for r in table] == ["completed", "completed", "failed", "no summary"]
    assert [r["model.vq.quantizer.num_codebooks"] for r in table] == ["1", "2", "4", "8"]
    assert table[1]["val/mpjpe_mm"] == "90.5" and table[0]["train/loss"] == "1"
    assert table[2]["error"].startswith("ConfigError") and table[0]["dir"].endswith("/0")
    assert files.plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not (multirun / "summary.md").exists()  # --out was given


def test_metric_choice_and_bad_input(multirun, tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    files = main([str(multirun), "--metric", "val/perplexity"])
    assert files.markdown.parent == multirun
    assert "Metric: `val/perplexity`." in files.markdown.read_text()  # direction unknown
    for argv, message in (
        ([str(multirun), "--metric", "val/nope"], "--metric val/nope: no job logged it"),
        ([str(tmp_path / "missing")], "missing: no such folder"),
        ([str(tmp_path / "empty")], "no job folders"),
    ):
        with pytest.raises(SystemExit) as stop:
            main(argv)
        assert stop.value.code == 2 and message in capsys.readouterr().err


def test_eval_jobs_read_their_metrics_json(tmp_path):
    root = tmp_path / "multirun"
    for i, k in enumerate((5, 10)):
        results = {
            "metrics": {
                "ade": {"mean": 0.1 * k, "ci95": 0.01},
                "apd": {"mean": None, "ci95": None},
            },
            "num_inputs": 3,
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
    assert runs[1]["metrics"] == {"eval/ade": 1.0, "eval/ade_ci95": 0.01}
    assert default_metric(runs) == ("eval/ade", "min")
    assert "| 1 | 10 | 1 | 0.01 | completed |" in main([str(root)]).markdown.read_text()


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
        [sys.executable, "-m", "posegpt.summarize", str(multirun), "--metric", "val/mpjpe_mm"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (multirun / "summary.csv").is_file() and (multirun / "summary.png").is_file()


def test_plot_of_a_categorical_grid(tmp_path):
    from posegpt.viz.sweep import plot_sweep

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
