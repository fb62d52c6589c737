"""BABEL with data.frame_labels: records as windows with per-frame multi-hot labels, on
the fixture in the publisher's exact format."""

import json

import numpy as np
import pytest

from posegpt.data.babel import BABEL_CLASSES, BabelDataModule
from posegpt.data.segments import frame_segments
from posegpt.errors import BadInputError
from tests.fixtures.datasets import babel_label, babel_record, write_babel, write_json


def module(fixture, tmp_path, **kwargs):
    return BabelDataModule(
        root=str(fixture.root),
        amass_root=str(fixture.amass_root),
        cache_dir=str(tmp_path / "cache"),
        frame_labels=True,
        fps=30.0,
        seq_len=64,
        min_frames=16,
        **kwargs,
    )


def named(labels):
    return sorted(BABEL_CLASSES[i] for i in np.flatnonzero(labels))


def test_records_become_windows_keeping_their_segments(tmp_path):
    fixture = write_babel(tmp_path)
    dm = module(fixture, tmp_path)
    train = {c.name.split("#")[1]: c for c in dm.dataset("train").clips}
    # 1001: walk 0-3 s (frames 0..90), walk + turn 2.5-3.9 s (75..117), ballet 3-4 s
    walk, both = train["1001[64:118]"], train["1001[0:64]"]
    got = [(s.start, s.end, named(s.label)) for s in frame_segments(walk.frame_labels)]
    assert got == [(0, 11, ["walk"]), (11, 54, ["turn", "walk"])]
    assert named(walk.label) == ["turn", "walk"]  # every class of its frames
    assert [named(s.label) for s in frame_segments(both.frame_labels)] == [["walk"]]
    assert train["1002[0:60]"].frame_labels is None  # a sequence annotation only
    assert {c.frame_labels is None for c in train.values()} == {True, False}
    summary = json.loads(dm.summary_path.read_text())["splits"]["train"]
    assert summary["frame_labeled"] == 4
    # the ballet segment knows no class; its last frames, no other segment's
    assert summary["skipped"] == {"no BABEL-60 label": 1, "frames without a BABEL-60 label": 1}
    assert summary["examples"]["frames without a BABEL-60 label"] == [
        "CMU/CMU/11/11_01_poses.npz#1001[118:120]"
    ]
    batch = next(iter(dm.eval_dataloader("train")))
    assert batch.frame_action.shape == (*batch.mask.shape, 60)


def test_gaps_split_a_record_and_bad_segments_are_refused_or_counted(tmp_path):
    fixture = write_babel(tmp_path)
    train = {
        "1001": babel_record(
            1001,
            "CMU/CMU/11/11_01_poses.npz",
            4.0,
            [["walk"]],
            [babel_label(["walk"], 0.0, 1.0, 0), babel_label(["jump"], 1.5, 3.9, 1)],
        ),
        "1003": babel_record(
            1003,
            "CMU/CMU/11/11_01_poses.npz",
            4.0,
            [["walk"]],
            [
                babel_label(["walk"], 0.0, 2.0, 0),
                {**babel_label([], 2.0, 3.0, 1), "act_cat": "run"},
            ],
        ),
    }
    write_json(fixture.root / "train.json", train)
    with pytest.raises(BadInputError, match="record 1003: act_cat 'run' is not a list"):
        module(fixture, tmp_path).dataset("train")
    dm = module(fixture, tmp_path / "skip", on_bad="skip")
    clips = {c.name.split("#")[1]: c for c in dm.dataset("train").clips}
    # walk 0..30, nothing 31..44, jump 45..117 (a 9-frame remainder), nothing 118..119
    assert sorted(clips) == ["1001[0:31]", "1001[45:109]"]
    assert named(clips["1001[0:31]"].label) == ["walk"]
    assert named(clips["1001[45:109]"].label) == ["jump"]
    assert all(np.asarray(c.frame_labels).any(1).all() for c in clips.values())
    summary = json.loads(dm.summary_path.read_text())["splits"]["train"]
    assert summary["skipped"]["unknown label"] == 1  # 1003's act_cat is not a list
    assert summary["skipped"]["frames without a BABEL-60 label"] == 2  # 31..44 and 118..119
    assert summary["skipped"]["segment or its remainder too short"] == 1
