"""Per-frame labels <-> segments, and the segment table samples.npz carries."""

import numpy as np
import pytest

from posegpt.data.segments import Segment, frame_segments, segment_table, segments_to_frames
from posegpt.export.npz import read_samples, write_samples


def test_frame_segments_are_the_runs_of_equal_labels_within_the_length():
    row = np.array([3, 3, 3, 1, 1, 4, 4, 4, 4, 4])
    assert frame_segments(row) == [Segment(0, 3, 3), Segment(3, 5, 1), Segment(5, 10, 4)]
    assert frame_segments(row, length=4) == [Segment(0, 3, 3), Segment(3, 4, 1)]
    assert frame_segments(row[:0]) == []
    assert segments_to_frames(frame_segments(row), 10).tolist() == row.tolist()


def test_multi_hot_rows_split_where_any_class_changes():
    row = np.array([[1, 0, 0], [1, 0, 0], [1, 1, 0], [0, 0, 1]], dtype=np.uint8)
    got = frame_segments(row)
    assert [(s.start, s.end) for s in got] == [(0, 2), (2, 3), (3, 4)]
    assert [s.label.tolist() for s in got] == [[1, 0, 0], [1, 1, 0], [0, 0, 1]]


def test_segments_to_frames_refuses_gaps_overlaps_and_a_short_cover():
    with pytest.raises(ValueError, match=r"\[3, 5\) does not follow frame 2"):
        segments_to_frames([Segment(0, 2, 0), Segment(3, 5, 1)], 5)
    with pytest.raises(ValueError, match="end at frame 2, not 5"):
        segments_to_frames([Segment(0, 2, 0)], 5)
    with pytest.raises(ValueError, match="expected"):
        frame_segments(np.zeros((2, 3, 4)))


def test_segment_table_flattens_the_segments_of_every_row():
    frame_action = np.array([[0, 0, 2, 2, 2], [1, 1, 1, 1, 5]])
    table = segment_table(frame_action, np.array([5, 3]))
    assert table["segment_sample"].tolist() == [0, 0, 1]
    assert table["segment_start"].tolist() == [0, 2, 0]
    assert table["segment_end"].tolist() == [2, 5, 3]
    assert table["segment_action"].tolist() == [0, 2, 1]
    empty = segment_table(np.zeros((0, 4, 3), np.uint8), np.zeros(0, int))
    assert empty["segment_action"].shape == (0, 3)


def samples(n=2, t=6):
    rng = np.random.default_rng(0)
    return {
        "joints": rng.standard_normal((n, t, 24, 3)).astype(np.float32),
        "poses": rng.standard_normal((n, t, 72)).astype(np.float32),
        "trans": rng.standard_normal((n, t, 3)).astype(np.float32),
        "action": np.array([0, 1]),
        "length": np.array([6, 4]),
        "fps": 20.0,
        "class_names": ["a", "b", "c"],
    }


def test_samples_with_frame_action_write_and_read_back_their_segments(tmp_path):
    frame_action = np.array([[0, 0, 0, 2, 2, 2], [1, 1, 0, 0, 0, 0]])
    path = write_samples(tmp_path / "s.npz", **samples(), frame_action=frame_action)
    back = read_samples(path)
    assert np.array_equal(back["frame_action"], frame_action)
    assert back["segment_sample"].tolist() == [0, 0, 1, 1]
    assert back["segment_start"].tolist() == [0, 3, 0, 2]
    assert back["segment_end"].tolist() == [3, 6, 2, 4]  # the second sample has 4 frames
    assert back["segment_action"].tolist() == [0, 2, 1, 0]
    with pytest.raises(ValueError, match=r"frame_action has shape \(2, 5\)"):
        write_samples(tmp_path / "bad.npz", **samples(), frame_action=frame_action[:, :5])


def test_samples_without_frame_action_read_as_before(tmp_path):
    back = read_samples(write_samples(tmp_path / "s.npz", **samples()))
    assert set(back) == {"joints", "poses", "trans", "action", "length", "fps", "class_names"}
