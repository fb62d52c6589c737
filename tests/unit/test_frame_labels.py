"""Per-frame labels through clips, their validation and cache, the crops and the batches."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from posegpt.data.batch import MotionBatch, collate_motion
from posegpt.data.clips import load_clips, save_clips
from posegpt.data.datamodule import MotionDataset
from posegpt.errors import BadInputError
from tests.unit.test_datamodule import ListDataModule, make_clip


def labelled(name="ab", frames=30, fps=20.0, seed=0):
    """A clip of class 0 for 10 frames, then class 2."""
    clip = make_clip(name, frames, label=0, fps=fps, seed=seed)
    return replace(clip, frame_labels=np.array([0] * 10 + [2] * (frames - 10)))


def multi_hot(frames=30):
    labels = np.zeros((frames, 3), np.uint8)
    labels[:12, 0] = 1
    labels[8:, 1] = 1
    return replace(make_clip("m", frames, label=np.array([1, 1, 0], np.uint8)), frame_labels=labels)


@pytest.mark.parametrize(
    ("frame_labels", "message", "reason"),
    [
        (np.zeros(29, np.int64), r"frame labels shape \(29,\) for 30 frames", "wrong shape"),
        (np.full(30, 7), "frame labels unknown", "unknown label"),
        (np.full(30, 1.0), "frame labels unknown", "unknown label"),
    ],
)
def test_bad_frame_labels_error_naming_the_clip_or_are_counted(frame_labels, message, reason):
    bad = replace(make_clip("bad", 30), frame_labels=frame_labels)
    dm = ListDataModule({"train": [make_clip("good", 30), bad]})
    with pytest.raises(BadInputError, match=rf"clip 'bad': {message}"):
        dm.dataset("train")
    skipping = ListDataModule({"train": [make_clip("good", 30), bad]}, on_bad="skip")
    assert len(skipping.dataset("train")) == 1
    assert skipping.skipped["train"].counts == {reason: 1}


def test_bad_multi_hot_frame_labels_are_refused():
    nan = multi_hot()
    nan.frame_labels = nan.frame_labels.astype(np.float32)
    nan.frame_labels[3, 0] = np.nan
    empty = multi_hot()
    empty.frame_labels[5] = 0  # a frame without a class
    for clip, message in ((nan, "frame labels NaN"), (empty, "frame labels multi-hot")):
        dm = ListDataModule({"train": [clip]}, multi_label=True)
        with pytest.raises(BadInputError, match=rf"clip 'm': {message}"):
            dm.dataset("train")


def test_the_cache_keeps_frame_labels_and_reads_older_caches_without_them(tmp_path):
    clips = [make_clip("plain", 12, label=1), labelled(), make_clip("other", 9, label=2)]
    path = save_clips(tmp_path / "c.npz", clips, ["train", "val", "val"], {})
    back = load_clips(path)
    assert back[0].frame_labels is None and back[2].frame_labels is None
    assert back[1].frame_labels.tolist() == clips[1].frame_labels.tolist()
    val = load_clips(path, "val")
    assert [c.name for c in val] == ["ab", "other"]
    assert val[0].frame_labels.tolist() == clips[1].frame_labels.tolist()
    old = save_clips(tmp_path / "old.npz", [clips[0], clips[2]], ["train", "val"], {})
    with np.load(old) as data:
        assert "frame_labels" not in data.files  # the format of caches without them
    assert all(c.frame_labels is None for c in load_clips(old))
    hot = load_clips(save_clips(tmp_path / "m.npz", [multi_hot()], ["train"], {}))[0]
    assert np.array_equal(hot.frame_labels, multi_hot().frame_labels)


def test_crops_carry_their_frames_labels_and_batches_pad_them():
    ds = MotionDataset([labelled(), make_clip("plain", 14, label=1)], seq_len=20)
    item = ds[0]  # the centre crop: frames 5..24
    assert item["frame_action"].tolist() == [0] * 5 + [2] * 15
    batch = collate_motion([ds[0], ds[1]])
    assert batch.frame_action.shape == (2, 20) and batch.frame_action.dtype == torch.long
    assert batch.frame_action[1].tolist() == [1] * 20  # its label, repeated over the padding
    clip = labelled()
    raw = MotionDataset([clip], seq_len=20, canonical=False)
    for seed in range(4):  # a random training crop: the labels of its own frames
        crop = raw[(0, seed)]
        trans = [torch.from_numpy(clip.trans[s : s + 20]) for s in range(11)]
        starts = [s for s in range(11) if torch.equal(crop["trans"], trans[s])]
        assert len(starts) == 1
        assert (
            crop["frame_action"].tolist() == clip.frame_labels[starts[0] : starts[0] + 20].tolist()
        )
    multi = collate_motion([MotionDataset([multi_hot()], seq_len=30)[0]])
    assert multi.frame_action.shape == (1, 30, 3) and multi.frame_action.dtype == torch.float32
    assert multi.frame_action[0, 10].tolist() == [1.0, 1.0, 0.0]


def test_every_batch_has_frame_action_even_when_built_directly():
    batch = MotionBatch(
        rot6d=None,
        trans=None,
        mask=torch.ones(2, 5, dtype=torch.bool),
        action=torch.tensor([3, 1]),
        length=torch.tensor([5, 5]),
        index=torch.arange(2),
        fps=20.0,
        positions=torch.zeros(2, 5, 24, 3),
    )
    assert batch.frame_action.tolist() == [[3] * 5, [1] * 5]
    assert batch.to("cpu").frame_action.shape == (2, 5)
    items = [{"joints": torch.zeros(4, 24, 3), "action": 2, "index": 0, "fps": 20.0}]
    assert collate_motion(items).frame_action.tolist() == [[2] * 4]
    items[0]["frame_action"] = torch.zeros(3, dtype=torch.long)
    with pytest.raises(ValueError, match="frame_action has 3 frames for 4"):
        collate_motion(items)


def test_mirrored_crops_map_their_frame_labels_like_their_label():
    twin = [2, 1, 0]  # class 0 and class 2 are each other's mirror image
    ds = MotionDataset([labelled(frames=20)], seq_len=20, mirror_prob=1.0, mirror_labels=twin)
    item = ds[(0, 1)]
    assert item["action"] == 2 and item["frame_action"].tolist() == [2] * 10 + [0] * 10
    hot = MotionDataset([multi_hot()], seq_len=30, mirror_prob=1.0, mirror_labels=[1, 0, 2])
    mirrored = hot[(0, 1)]["frame_action"]
    assert torch.equal(mirrored, torch.as_tensor(multi_hot().frame_labels[:, [1, 0, 2]]))


def test_resampling_keeps_the_frame_labels_aligned():
    clip = labelled(frames=40, fps=40.0)  # class 0 for 0.25 s, then class 2
    dm = ListDataModule({"train": [clip]}, seq_len=64)
    out = dm.dataset("train").clips[0]
    assert out.num_frames == 20 and len(out.frame_labels) == 20
    assert out.frame_labels.tolist() == [0] * 5 + [2] * 15  # the nearest source frame's
