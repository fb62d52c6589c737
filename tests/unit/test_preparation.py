"""The preparation bookkeeping: error-or-count policy, drops, manifest, progress."""

import logging

import pytest

from posegpt.data import preparation
from posegpt.data.preparation import Preparation, SourceProblem, file_state
from posegpt.errors import BadInputError


def test_bad_input_raises_or_is_counted_and_drops_are_always_counted(tmp_path):
    problem = SourceProblem("wrong shape", "poses shape (3, 5)")
    with pytest.raises(BadInputError, match=r"^a.npz: poses shape \(3, 5\) \(set data.on_bad=skip"):
        Preparation("x", "error").bad("train", "a.npz", problem)
    prep = Preparation("x", "skip")
    prep.bad("val", "a.npz", problem)
    prep.drop("val", "b", "no BABEL-60 label")
    Preparation("x", "error").drop("train", "c", "no BABEL-60 label")  # never raises
    assert prep.reports["val"].counts == {"wrong shape": 1, "no BABEL-60 label": 1}
    assert prep.record(tmp_path) and not prep.record(tmp_path / "absent")
    assert prep.manifest == {str(tmp_path): file_state(tmp_path), str(tmp_path / "absent"): None}


def test_progress_is_logged_on_long_runs(monkeypatch, caplog):
    monkeypatch.setattr(preparation, "PROGRESS_EVERY_S", 0.0)
    with caplog.at_level(logging.INFO, logger="posegpt.data.preparation"):
        assert list(Preparation("babel", "error").progress(range(4), 4, "AMASS files")) == [
            0,
            1,
            2,
            3,
        ]
    assert "babel: 1/4 AMASS files (25%)" in caplog.text and "s left" in caplog.text
