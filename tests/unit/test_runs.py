"""posegpt.utils.runs: which checkpoint the notebooks open."""

import json
import os

import pytest
import torch

from posegpt.errors import CheckpointError, ConfigError
from posegpt.utils.runs import find_checkpoint, newest_checkpoint, run_checkpoint


def make_run(folder, stage, mtime, best=None, best_mtime=None):
    """A run folder as train.py leaves it: config.yaml, checkpoints/, maybe summary.json.

    ``last.ckpt`` and ``summary.json`` are written at ``mtime``, the best checkpoint
    earlier, at ``best_mtime`` (default ``mtime - 50``), as a best that came before the end.
    """
    (folder / "checkpoints").mkdir(parents=True)
    (folder / "config.yaml").write_text(f"stage:\n  name: {stage}\nseed: 0\n")
    last = folder / "checkpoints" / "last.ckpt"
    last.write_bytes(b"")
    os.utime(last, (mtime, mtime))
    if best is not None:
        path = folder / "checkpoints" / best
        path.write_bytes(b"")
        best_mtime = mtime - 50 if best_mtime is None else best_mtime
        os.utime(path, (best_mtime, best_mtime))
        summary = folder / "summary.json"
        summary.write_text(json.dumps({"best_checkpoint": str(path)}))
        os.utime(summary, (mtime, mtime))
    return folder


def stage_checkpoint(path, stage):
    """A file holding what find_checkpoint reads of a checkpoint: its stored run config."""
    torch.save({"posegpt_config": {"stage": {"name": stage}, "seed": 0}}, path)
    return path


def test_run_checkpoint_prefers_the_summarys_best(tmp_path):
    run = make_run(tmp_path / "a", "vq", 100, best="best-epoch003.ckpt")
    assert run_checkpoint(run) == run / "checkpoints" / "best-epoch003.ckpt"
    (run / "summary.json").write_text("{not json")
    assert run_checkpoint(run) == run / "checkpoints" / "last.ckpt"
    (run / "checkpoints" / "last.ckpt").unlink()
    assert run_checkpoint(run) == run / "checkpoints" / "best-epoch003.ckpt"
    assert run_checkpoint(tmp_path / "nothing") is None


def test_newest_checkpoint_of_a_stage_at_any_depth(tmp_path):
    make_run(tmp_path / "train" / "vq" / "old", "vq", 100)
    newest = make_run(tmp_path / "train" / "quickstart" / "t1" / "vq", "vq", 300)
    make_run(tmp_path / "train" / "prior" / "p", "prior", 400)
    # Hydra's unresolved copy is not a run folder
    hydra = tmp_path / "train" / "vq" / "old" / ".hydra"
    hydra.mkdir()
    (hydra / "config.yaml").write_text("stage:\n  name: vq\n")
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "config.yaml").write_text(": [unbalanced")
    assert newest_checkpoint(tmp_path, "vq") == newest / "checkpoints" / "last.ckpt"
    assert newest_checkpoint(tmp_path, "classifier") is None


def test_newest_checkpoint_orders_runs_by_their_last_activity_not_their_best(tmp_path):
    # the older run's best came late, the newer run's early: the newer run still wins
    make_run(tmp_path / "older", "prior", 200, best="best-epoch009.ckpt", best_mtime=190)
    newer = make_run(tmp_path / "newer", "prior", 300, best="best-epoch000.ckpt", best_mtime=110)
    assert newest_checkpoint(tmp_path, "prior") == newer / "checkpoints" / "best-epoch000.ckpt"
    # a run still training (no summary.json yet) counts by its newest checkpoint
    running = make_run(tmp_path / "running", "prior", 400)
    assert newest_checkpoint(tmp_path, "prior") == running / "checkpoints" / "last.ckpt"


def test_find_checkpoint_env_then_newest_run(tmp_path, monkeypatch, capsys):
    run = make_run(tmp_path / "logs" / "r", "prior", 100)
    monkeypatch.delenv("POSEGPT_PRIOR_CKPT", raising=False)
    assert find_checkpoint("prior", "POSEGPT_PRIOR_CKPT", tmp_path / "logs") == (
        run / "checkpoints" / "last.ckpt"
    )
    assert (
        "POSEGPT_PRIOR_CKPT is unset: using the newest stage=prior run" in capsys.readouterr().out
    )
    chosen = stage_checkpoint(tmp_path / "mine.ckpt", "prior")
    monkeypatch.setenv("POSEGPT_PRIOR_CKPT", str(chosen))
    assert find_checkpoint("prior", "POSEGPT_PRIOR_CKPT", tmp_path / "logs") == chosen
    monkeypatch.setenv("POSEGPT_PRIOR_CKPT", str(tmp_path / "missing.ckpt"))
    with pytest.raises(CheckpointError, match="POSEGPT_PRIOR_CKPT=.*missing.ckpt: no such file"):
        find_checkpoint("prior", "POSEGPT_PRIOR_CKPT", tmp_path / "logs")
    monkeypatch.delenv("POSEGPT_PRIOR_CKPT")
    with pytest.raises(ConfigError, match="POSEGPT_VQ_CKPT is unset and .* holds no stage=vq run"):
        find_checkpoint("vq", "POSEGPT_VQ_CKPT", tmp_path / "logs")


def test_find_checkpoint_refuses_a_named_checkpoint_of_another_stage(tmp_path, monkeypatch):
    vq = stage_checkpoint(tmp_path / "vq.ckpt", "vq")
    monkeypatch.setenv("POSEGPT_PRIOR_CKPT", str(vq))
    with pytest.raises(
        CheckpointError,
        match=r"POSEGPT_PRIOR_CKPT=.*vq\.ckpt: a stage=vq checkpoint; this needs a stage=prior one",
    ):
        find_checkpoint("prior", "POSEGPT_PRIOR_CKPT", tmp_path / "logs")
    torch.save({"state_dict": {}}, tmp_path / "foreign.ckpt")
    monkeypatch.setenv("POSEGPT_PRIOR_CKPT", str(tmp_path / "foreign.ckpt"))
    with pytest.raises(CheckpointError, match=r"POSEGPT_PRIOR_CKPT=.*foreign\.ckpt: not a posegpt"):
        find_checkpoint("prior", "POSEGPT_PRIOR_CKPT", tmp_path / "logs")
    (tmp_path / "empty.ckpt").write_bytes(b"")
    monkeypatch.setenv("POSEGPT_PRIOR_CKPT", str(tmp_path / "empty.ckpt"))
    with pytest.raises(CheckpointError, match=r"POSEGPT_PRIOR_CKPT=.*empty\.ckpt: cannot be read"):
        find_checkpoint("prior", "POSEGPT_PRIOR_CKPT", tmp_path / "logs")
