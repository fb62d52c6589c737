import numpy as np
import pytest
import torch

from posegpt.body import (
    axis_angle_to_rot6d,
    forward_kinematics,
    heading_angle,
    joints_heading,
    rot6d_to_matrix,
    smpl_skeleton,
)
from posegpt.data.batch import MotionBatch, collate_motion
from posegpt.data.clips import Clip, load_clips, save_clips
from posegpt.data.datamodule import MotionDataModule, MotionDataset
from posegpt.data.sampler import SeededSampler
from posegpt.errors import BadInputError, ConfigError

NAMES = ["a", "b", "c"]


def make_clip(name, frames, label=0, fps=20.0, seed=0):
    rng = np.random.default_rng(seed)
    poses = (0.2 * rng.standard_normal((frames, 72))).astype(np.float32)
    trans = np.cumsum(0.01 * rng.standard_normal((frames, 3)), 0).astype(np.float32)
    return Clip(name, poses, trans, label, fps)


class ListDataModule(MotionDataModule):
    """A datamodule over clips held in memory, to test the base class."""

    def __init__(self, splits, **kwargs):
        kwargs.setdefault("num_classes", 3)
        kwargs.setdefault("class_names", NAMES)
        kwargs.setdefault("fps", 20.0)
        kwargs.setdefault("seq_len", 32)
        super().__init__(**kwargs)
        self.splits = splits

    def load_split(self, split):
        return self.splits.get(split, [])


def test_collate_pads_by_repeating_the_last_frame_with_a_mask():
    ds = MotionDataset([make_clip("x", 10), make_clip("y", 25, label=2, seed=1)], seq_len=64)
    batch = collate_motion([ds[0], ds[1]])
    assert isinstance(batch, MotionBatch)
    assert batch.rot6d.shape == (2, 25, 24, 6) and batch.trans.shape == (2, 25, 3)
    assert batch.length.tolist() == [10, 25] and batch.action.tolist() == [0, 2]
    assert (
        batch.mask.sum(1).tolist() == [10, 25]
        and batch.mask[0, :10].all()
        and not batch.mask[0, 10:].any()
    )
    assert torch.equal(batch.rot6d[0, 10:], batch.rot6d[0, 9:10].expand(15, 24, 6))
    assert batch.index.tolist() == [0, 1] and batch.fps == 20.0
    assert batch.joints().shape == (2, 25, 24, 3)


def test_collate_multi_hot_labels_and_bad_batches():
    items = [
        {
            "rot6d": torch.zeros(4, 24, 6),
            "trans": torch.zeros(4, 3),
            "action": np.array([1.0, 0, 1]),
            "index": 0,
            "fps": 30,
        },
        {
            "rot6d": torch.zeros(3, 24, 6),
            "trans": torch.zeros(3, 3),
            "action": np.array([0.0, 1, 0]),
            "index": 1,
            "fps": 30,
        },
    ]
    batch = collate_motion(items)
    assert batch.action.dtype == torch.float32 and batch.action.shape == (2, 3)
    items[1]["fps"] = 20
    with pytest.raises(ValueError, match="frame rates"):
        collate_motion(items)
    with pytest.raises(ValueError, match="empty"):
        collate_motion([])


def test_eval_items_are_centre_crops_and_train_items_random_but_seeded():
    clip = make_clip("long", 100)
    ds = MotionDataset([clip], seq_len=40, canonical=False)
    centre = ds[0]
    full = MotionDataset([clip], seq_len=200, canonical=False)[0]
    assert centre["rot6d"].shape[0] == 40
    assert torch.allclose(centre["rot6d"], full["rot6d"][30:70])
    a, b, c = ds[(0, 123)], ds[(0, 123)], ds[(0, 999)]
    assert torch.equal(a["rot6d"], b["rot6d"])
    assert not torch.equal(a["rot6d"], c["rot6d"])


def test_canonical_crops_start_facing_plus_z_above_the_origin():
    ds = MotionDataset([make_clip("x", 30, seed=4)], seq_len=30, canonical=True, random_yaw=False)
    item = ds[0]
    rot = rot6d_to_matrix(item["rot6d"])
    assert abs(float(heading_angle(rot[0, 0]))) < 1e-5
    joints = forward_kinematics(item["rot6d"], item["trans"])
    assert joints[0, 0, [0, 2]].abs().max() < 1e-5


def test_augmentation_yaw_and_mirror_keep_the_motion_rigid():
    clip = make_clip("x", 30, seed=5)
    plain = MotionDataset([clip], seq_len=30, canonical=True)[(0, 1)]
    aug = MotionDataset([clip], seq_len=30, canonical=True, random_yaw=True)[(0, 1)]
    jp, ja = (forward_kinematics(d["rot6d"], d["trans"]) for d in (plain, aug))
    assert not torch.allclose(jp, ja, atol=1e-3)
    assert torch.allclose(jp[..., 1], ja[..., 1], atol=1e-5)  # a yaw keeps heights
    mirrored = MotionDataset([clip], seq_len=30, canonical=False, mirror_prob=1.0)[(0, 1)]
    original = MotionDataset([clip], seq_len=30, canonical=False)[(0, 1)]
    jm, jo = (forward_kinematics(d["rot6d"], d["trans"]) for d in (mirrored, original))
    reflected = jo[:, smpl_skeleton().mirror_permutation()] * torch.tensor([-1.0, 1.0, 1.0])
    assert (jm - reflected).norm(
        dim=-1
    ).max() < 0.03  # the SMPL rest skeleton is symmetric to ~1 cm
    assert (jm - jo).norm(dim=-1).max() > 0.1


def test_sampler_order_depends_on_seed_and_epoch_only():
    s = SeededSampler(10, seed=3, shuffle=True, augment=True)
    first = list(s)
    assert sorted(i for i, _ in first) == list(range(10))
    assert list(s) == first
    s.set_epoch(1)
    assert list(s) != first
    s.set_epoch(0)
    assert list(s) == first
    ordered = list(SeededSampler(5, seed=3, shuffle=False, augment=False))
    assert ordered == [(i, None) for i in range(5)]


def test_eval_sampler_shards_without_duplicates():
    shards = []
    for rank in range(3):
        s = SeededSampler(10, seed=0, shuffle=False, augment=False, rank=rank, world_size=3)
        shards.append([i for i, _ in s])
        assert len(s) == len(shards[-1])
    assert sorted(i for shard in shards for i in shard) == list(range(10))


def test_sampler_shards_like_a_distributed_sampler():
    shards = []
    for rank in range(3):
        s = SeededSampler(10, seed=0, shuffle=True, augment=True, rank=rank, world_size=3)
        shards.append([i for i, _ in s])
    assert all(len(shard) == 4 for shard in shards)
    assert set().union(*shards) == set(range(10))


def test_datamodule_batches_resamples_and_reports_sizes():
    splits = {
        "train": [make_clip(f"t{i}", 40 + i, label=i % 3, seed=i) for i in range(12)],
        "val": [make_clip("v0", 80, label=1, fps=40.0)],
    }
    dm = ListDataModule(splits, batch_size=4, seq_len=32)
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert batch.rot6d.shape[0] == 4 and batch.num_frames <= 32
    assert len(dm.train_dataloader()) == 3
    val = dm.dataset("val")
    assert val.clips[0].num_frames == 40 and val.clips[0].fps == 20.0  # 80 frames at 40 fps
    with pytest.raises(ConfigError, match="unknown split"):
        dm.dataset("dev")
    with pytest.raises(BadInputError, match="test split has no clips"):
        dm.test_dataloader()


@pytest.mark.parametrize(
    ("clip", "message", "reason"),
    [
        (
            Clip(
                "nan", np.full((30, 72), np.nan, np.float32), np.zeros((30, 3), np.float32), 0, 20.0
            ),
            "NaN",
            "NaN/inf",
        ),
        (
            Clip("shape", np.zeros((30, 69), np.float32), np.zeros((30, 3), np.float32), 0, 20.0),
            "poses shape",
            "wrong shape",
        ),
        (
            Clip("empty", np.zeros((0, 72), np.float32), np.zeros((0, 3), np.float32), 0, 20.0),
            "zero-length",
            "zero-length",
        ),
        (make_clip("short", 5), "too short", "too short"),
        (make_clip("label", 30, label=7), "unknown label 7", "unknown label"),
    ],
)
def test_bad_clips_error_with_their_name_or_are_counted(clip, message, reason):
    good = make_clip("good", 30)
    dm = ListDataModule({"train": [good, clip]}, min_frames=16)
    with pytest.raises(BadInputError, match=rf"clip '{clip.name}': {message}"):
        dm.dataset("train")
    skipping = ListDataModule({"train": [good, clip]}, min_frames=16, on_bad="skip")
    assert len(skipping.dataset("train")) == 1
    assert skipping.skipped["train"].counts == {reason: 1}
    assert clip.name in skipping.skipped["train"].summary()


def test_bad_config_values_name_the_key():
    with pytest.raises(ConfigError, match="data.class_names"):
        ListDataModule({}, class_names=["a"])
    with pytest.raises(ConfigError, match="data.seq_len"):
        ListDataModule({}, seq_len=0)
    with pytest.raises(ConfigError, match="data.augment"):
        ListDataModule({}, augment={"flip": True})
    with pytest.raises(ConfigError, match="data.on_bad"):
        ListDataModule({"train": [make_clip("x", 30)]}, on_bad="ignore").dataset("train")


def test_clip_cache_round_trip_and_corrupt_file(tmp_path):
    clips = [make_clip("a", 10, label=1), make_clip("b", 7, label=2, fps=30.0)]
    path = save_clips(tmp_path / "c.npz", clips, ["train", "val"], {"k": 1})
    back = load_clips(path)
    assert [c.name for c in back] == ["a", "b"] and back[1].fps == 30.0 and back[1].label == 2
    assert np.array_equal(back[0].poses, clips[0].poses)
    assert [c.name for c in load_clips(path, "val")] == ["b"]
    assert not list(tmp_path.glob("*.tmp"))
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(BadInputError, match="c.npz"):
        load_clips(path)


def joints_clip(name, frames, label=0, seed=0):
    clip = make_clip(name, frames, label, seed=seed)
    aa = torch.from_numpy(clip.poses).view(-1, 24, 3)
    joints = forward_kinematics(axis_angle_to_rot6d(aa), torch.from_numpy(clip.trans))
    return Clip(name, None, None, label, clip.fps, joints.numpy())


def test_joints_only_clips_crop_canonicalise_augment_collate_and_cache(tmp_path):
    clips = [joints_clip("a", 30, 1, seed=1), joints_clip("b", 20, 2, seed=2)]
    ds = MotionDataset(clips, seq_len=24, canonical=True, random_yaw=True, mirror_prob=0.5)
    item = MotionDataset(clips, seq_len=24, canonical=True)[0]
    assert item["joints"].shape == (24, 24, 3) and "rot6d" not in item
    assert abs(float(joints_heading(item["joints"][0]))) < 1e-5
    assert item["joints"][0, 0, [0, 2]].abs().max() < 1e-6
    plain = MotionDataset(clips, seq_len=24, canonical=True)[(0, 5)]["joints"]  # same crop
    yawed = MotionDataset(clips, seq_len=24, canonical=True, random_yaw=True)[(0, 5)]["joints"]
    assert torch.allclose(yawed[..., 1], plain[..., 1], atol=1e-5)  # a yaw keeps heights
    assert not torch.allclose(yawed, plain, atol=1e-3)
    batch = collate_motion([ds[(0, 5)], ds[(1, 6)]])
    assert batch.rot6d is None and batch.trans is None and batch.batch_size == 2
    assert batch.joints().shape == (2, 24, 24, 3) and batch.length.tolist() == [24, 20]
    path = save_clips(tmp_path / "j.npz", clips, ["train", "val"], {})
    back = load_clips(path, "train")
    assert back[0].joints_only and np.array_equal(back[0].joints, clips[0].joints)
    with pytest.raises(ValueError, match="mix"):
        save_clips(tmp_path / "m.npz", [clips[0], make_clip("p", 10)], ["train", "train"], {})


def test_joints_only_clips_are_resampled_and_validated():
    clip = joints_clip("x", 41)
    clip.fps = 40.0
    dm = ListDataModule({"train": [clip]})
    resampled = dm.dataset("train").clips[0]
    assert resampled.num_frames == 21 and resampled.fps == 20.0
    bad = Clip("bad", None, None, 0, 20.0, np.zeros((10, 24, 2), np.float32))
    with pytest.raises(BadInputError, match=r"clip 'bad': joints shape \(10, 24, 2\)"):
        ListDataModule({"train": [bad]}).dataset("train")
