import numpy as np
import pytest
import torch

from posegpt.body import axis_angle_to_rot6d, forward_kinematics, smpl_skeleton
from posegpt.data.segments import frame_segments
from posegpt.data.synthetic import SyntheticDataModule, generate_clips
from posegpt.data.synthetic_motions import ACTIONS, make_motion
from posegpt.errors import ConfigError


def joints_of(poses, trans):
    rot6d = axis_angle_to_rot6d(torch.from_numpy(poses).view(-1, 24, 3))
    return forward_kinematics(rot6d, torch.from_numpy(trans)).numpy()


@pytest.fixture(scope="module")
def clips():
    return generate_clips(
        48, seed=3, fps=20.0, min_frames=40, max_frames=120, split_fractions=(0.5, 0.25, 0.25)
    )


def test_at_least_twelve_distinct_actions():
    assert len(ACTIONS) >= 12 and len(set(ACTIONS)) == len(ACTIONS)


def test_generation_is_deterministic_from_the_seed():
    a = make_motion("throw", 50, 20.0, np.random.default_rng(7))
    b = make_motion("throw", 50, 20.0, np.random.default_rng(7))
    c = make_motion("throw", 50, 20.0, np.random.default_rng(8))
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.allclose(a[0], c[0])
    one, _ = generate_clips(24, 1, 20.0, 40, 60, (0.8, 0.1, 0.1))
    two, _ = generate_clips(24, 1, 20.0, 40, 60, (0.8, 0.1, 0.1))
    assert all(
        np.array_equal(x.poses, y.poses) and x.label == y.label
        for x, y in zip(one, two, strict=True)
    )


def test_clips_are_balanced_within_bounds_and_split_per_class(clips):
    clip_list, splits = clips
    labels = np.array([c.label for c in clip_list])
    assert np.bincount(labels).tolist() == [4] * 12
    assert all(40 <= c.num_frames <= 120 and c.fps == 20.0 for c in clip_list)
    assert all(
        c.poses.shape == (c.num_frames, 72) and c.poses.dtype == np.float32 for c in clip_list
    )
    for split in ("train", "val", "test"):
        assert {int(lab) for lab, s in zip(labels, splits, strict=True) if s == split} == set(
            range(12)
        )


def test_feet_on_the_floor_never_below_it(clips):
    for clip in clips[0]:
        joints = joints_of(clip.poses, clip.trans)
        lowest = joints[..., 1].min(-1)
        assert lowest.min() > -1e-4, clip.name
        if not clip.name.startswith(("run", "jump")):  # these have flight phases
            assert np.median(lowest) < 0.01, clip.name  # on the floor most of the time
        head, pelvis = smpl_skeleton().index("head"), 0
        assert (joints[:, head, 1] > joints[:, pelvis, 1]).all(), clip.name


def test_actions_move_as_their_names_say():
    rng = np.random.default_rng(0)
    sk = smpl_skeleton()

    def motion(action):
        return joints_of(*make_motion(action, 80, 20.0, rng))

    walk, run, jump = motion("walk"), motion("run"), motion("jump")
    travel = lambda j: np.linalg.norm(j[-1, 0, [0, 2]] - j[0, 0, [0, 2]])  # noqa: E731
    assert 2.5 < travel(walk) < travel(run)
    assert travel(jump) < 0.5
    assert jump[..., 1].min(-1).max() > 0.15  # airborne
    squat = motion("squat")
    assert squat[:, 0, 1].max() - squat[:, 0, 1].min() > 0.3  # pelvis goes down and up
    stretch = motion("stretch_up")
    wrists = [sk.index("left_wrist"), sk.index("right_wrist")]
    assert (stretch[:, wrists, 1] > stretch[:, [sk.index("head")], 1]).all(-1).any()
    wave = motion("wave")
    assert (wave[:, wrists, 1].max(-1) > wave[:, sk.index("head"), 1]).any()
    turn = motion("turn")
    from posegpt.body import axis_angle_to_matrix, heading_angle

    poses, _ = make_motion("turn", 80, 20.0, np.random.default_rng(5))
    root = axis_angle_to_matrix(torch.from_numpy(poses[:, :3]).double())
    yaw = np.unwrap(heading_angle(root).numpy())
    assert abs(yaw[-1] - yaw[0]) > np.deg2rad(80)
    assert travel(turn) < 0.6


def test_datamodule_builds_caches_and_serves_every_split(tmp_path):
    dm = SyntheticDataModule(
        cache_dir=str(tmp_path),
        num_clips=36,
        clip_frames=(40, 50),
        fps=20.0,
        seq_len=64,
        batch_size=8,
    )
    dm.prepare_data()
    assert dm.cache_path.exists()
    stamp = dm.cache_path.stat().st_mtime_ns
    dm.prepare_data()
    assert dm.cache_path.stat().st_mtime_ns == stamp  # cached, not rebuilt
    sizes = {split: len(dm.dataset(split)) for split in ("train", "val", "test")}
    assert sum(sizes.values()) == 36 and min(sizes.values()) > 0
    other = SyntheticDataModule(
        cache_dir=str(tmp_path),
        num_clips=36,
        gen_seed=1,
        clip_frames=(40, 50),
        fps=20.0,
        seq_len=64,
    )
    assert other.cache_path != dm.cache_path  # settings change the cache


def test_synthetic_config_errors_name_the_key(tmp_path):
    with pytest.raises(ConfigError, match="data.num_classes"):
        SyntheticDataModule(
            cache_dir=str(tmp_path), num_classes=5, class_names=ACTIONS[:5], fps=20, seq_len=64
        )
    dm = SyntheticDataModule(cache_dir=str(tmp_path), num_clips=5, fps=20, seq_len=64)
    with pytest.raises(ConfigError, match="data.num_clips"):
        dm.prepare_data()


def test_render_strip_and_animation(tmp_path):
    from posegpt.viz.skeleton import render_animation, render_strip

    joints = joints_of(*make_motion("wave", 12, 20.0, np.random.default_rng(0)))
    strip = render_strip(joints, tmp_path / "strip.png", num_frames=3, size=120)
    gif = render_animation(joints, tmp_path / "wave.gif", fps=20.0, size=120)
    import imageio.v3 as iio

    assert iio.imread(strip).shape == (120, 360, 3)
    assert iio.imread(gif).shape[0] == 12
    with pytest.raises(ValueError, match="NaN"):
        render_strip(np.full((3, 24, 3), np.nan), tmp_path / "bad.png")


def max_steps(clip):
    """Per frame: the largest joint displacement since the previous frame (metres)."""
    return np.linalg.norm(np.diff(joints_of(clip.poses, clip.trans), axis=0), axis=-1).max(-1)


@pytest.fixture(scope="module")
def transition_clips():
    return generate_clips(
        36,
        seed=3,
        fps=20.0,
        min_frames=40,
        max_frames=120,
        split_fractions=(0.5, 0.25, 0.25),
        transition_frames=6,
    )


def test_transition_clips_chain_distinct_actions_with_per_frame_labels(transition_clips):
    clip_list, splits = transition_clips
    assert np.bincount([c.label for c in clip_list]).tolist() == [3] * 12
    counts = set()
    for clip in clip_list:
        segments = frame_segments(clip.frame_labels)
        counts.add(len(segments))
        assert segments[0].label == clip.label  # the clip label is the first action's
        assert clip.name.split("_0")[0] == "+".join(ACTIONS[s.label] for s in segments)
        assert all(s.end - s.start >= 12 for s in segments)  # twice the blend at least
        assert 40 <= clip.num_frames <= 120 and clip.poses.dtype == np.float32
    assert counts == {2, 3}
    assert set(splits) == {"train", "val", "test"}


def test_transitions_do_not_jump_more_than_the_motions_themselves(transition_clips):
    single, _ = generate_clips(36, 3, 20.0, 40, 120, (0.5, 0.25, 0.25))
    own = np.concatenate([max_steps(c) for c in single])
    own_root = np.concatenate([np.linalg.norm(np.diff(c.trans, axis=0), axis=-1) for c in single])
    blend, blend_root = [], []
    for clip in transition_clips[0]:
        bounds = [s.start for s in frame_segments(clip.frame_labels)[1:]]
        # the steps into, through and out of each blend (frames b-3 .. b+2)
        window = np.concatenate([np.arange(b - 4, b + 3) for b in bounds])
        blend.append(max_steps(clip)[window])
        blend_root.append(np.linalg.norm(np.diff(clip.trans, axis=0), axis=-1)[window])
        joints = joints_of(clip.poses, clip.trans)
        assert joints[..., 1].min() > -1e-4, clip.name  # the blend stays on the floor
    blend, blend_root = np.concatenate(blend), np.concatenate(blend_root)
    # no joint and no root moves further in a blend step than in the single-action
    # motions' own steps, with a margin
    assert blend.max() < 1.25 * own.max()
    assert blend_root.max() < 1.25 * own_root.max()


def test_transitions_false_is_the_single_action_generator(tmp_path):
    old, old_splits = generate_clips(36, 4, 20.0, 40, 50, (0.8, 0.1, 0.1))
    new, new_splits = generate_clips(36, 4, 20.0, 40, 50, (0.8, 0.1, 0.1), transition_frames=None)
    settings = dict(cache_dir=str(tmp_path), num_clips=36, gen_seed=4, clip_frames=(40, 50))
    settings.update(fps=20.0, seq_len=64)
    dm = SyntheticDataModule(**settings, transitions=False, transition_frames=9)
    assert dm.cache_path == SyntheticDataModule(**settings).cache_path
    assert "transitions" not in dm.settings  # so caches made before keep their names
    cached = [c for split in ("train", "val", "test") for c in dm.load_split(split)]
    by_name = {c.name: c for c in cached}
    assert new_splits == old_splits and len(by_name) == len(old) == 36
    for a, b in zip(old, new, strict=True):
        c = by_name[a.name]
        assert a.name == b.name and a.label == b.label == c.label
        assert np.array_equal(a.poses, b.poses) and np.array_equal(a.trans, b.trans)
        assert np.array_equal(a.poses, c.poses) and np.array_equal(a.trans, c.trans)
        assert b.frame_labels is None and c.frame_labels is None
    # the first clip is make_motion's, drawn from the documented seed tree
    clip_seq = np.random.SeedSequence(4).spawn(len(ACTIONS))[0].spawn(3)[0]
    rng = np.random.default_rng(clip_seq)
    frames = int(rng.integers(40, 51))
    assert np.array_equal(make_motion("walk", frames, 20.0, rng)[0], old[0].poses)


def test_the_transitions_option_builds_its_own_cache_with_frame_labels(tmp_path):
    settings = dict(cache_dir=str(tmp_path), num_clips=12, clip_frames=(40, 50), fps=20.0)
    dm = SyntheticDataModule(**settings, seq_len=32, transitions=True, batch_size=4)
    assert dm.cache_path != SyntheticDataModule(**settings, seq_len=32).cache_path
    clips = dm.load_split("train")
    assert clips and all(c.frame_labels is not None for c in clips)
    batch = next(iter(dm.train_dataloader()))
    assert batch.frame_action.shape == batch.mask.shape
    with pytest.raises(ConfigError, match="data.transition_frames=11"):
        SyntheticDataModule(
            **settings, seq_len=32, transitions=True, transition_frames=11
        ).load_split("train")
    with pytest.raises(ConfigError, match="data.transitions"):
        SyntheticDataModule(**settings, seq_len=32, transitions="yes")
