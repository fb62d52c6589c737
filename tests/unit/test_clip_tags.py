"""Clip tags (metadata beside the label) in the clip cache: stored as JSON strings, no
pickle; a cache without tags loads with none; tag counts for the preparation summary."""

from __future__ import annotations

import numpy as np
import pytest

from posegpt.data.clips import Clip, load_clips, save_clips, tag_counts
from posegpt.errors import BadInputError


def clip(name: str, tags: dict[str, str] | None = None, frames: int = 5) -> Clip:
    poses = np.zeros((frames, 72), np.float32)
    return Clip(name, poses, np.zeros((frames, 3), np.float32), 0, 20.0, tags=tags or {})


def test_tags_round_trip_through_the_cache_by_split(tmp_path):
    clips = [
        clip("a", {"style": "elderly"}),
        clip("b"),
        clip("c", {"style": "normal", "take": "2"}),
    ]
    path = save_clips(tmp_path / "c.npz", clips, ["train", "val", "train"], {})
    with np.load(path, allow_pickle=False) as data:
        assert data["tags"].dtype.kind == "U"
    assert [c.tags for c in load_clips(path)] == [c.tags for c in clips]
    assert [c.tags for c in load_clips(path, "train")] == [clips[0].tags, clips[2].tags]
    assert load_clips(path, "val")[0].tags == {}
    assert tag_counts(clips) == {"style": {"elderly": 1, "normal": 1}, "take": {"2": 1}}


def test_a_cache_without_tags_has_no_tags_column_and_loads_with_none(tmp_path):
    path = save_clips(tmp_path / "c.npz", [clip("a"), clip("b")], ["train", "test"], {})
    with np.load(path, allow_pickle=False) as data:
        assert "tags" not in data.files
    assert [c.tags for c in load_clips(path)] == [{}, {}]
    assert tag_counts(load_clips(path)) == {}


def test_malformed_tags_make_the_cache_unreadable(tmp_path):
    path = tmp_path / "c.npz"
    save_clips(path, [clip("a", {"style": "x"})], ["train"], {})
    with np.load(path, allow_pickle=False) as data:
        arrays = {key: data[key] for key in data.files}
    arrays["tags"] = np.array(['{"style": 3}'])
    np.savez(path, **arrays)
    with pytest.raises(BadInputError, match="unreadable clip cache .*not an object of strings"):
        load_clips(path)
