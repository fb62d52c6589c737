"""Two motions joined (data.transitions.join) and the datamodule's transition crops
(data.augment.transition_prob): aligned, no step larger than either motion's, labels that
switch at the blend's middle, and the bad settings refused by name."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from posegpt.body.kinematics import forward_kinematics_matrix
from posegpt.body.rotations import axis_angle_to_matrix, rot6d_to_matrix, yaw_matrix
from posegpt.body.transforms import heading_angle, rotate_global
from posegpt.data.clips import Clip
from posegpt.data.datamodule import MotionDataset
from posegpt.data.synthetic_motions import ACTIONS, make_motion
from posegpt.data.transitions import join, switch_frame
from posegpt.errors import ConfigError
from tests.unit.test_datamodule import ListDataModule


def motion(action: str, frames: int, seed: int, turn: float = 0.0, at=(0.0, 0.0)):
    """A synthetic action as rotations and translation (float64), turned and moved."""
    aa, trans = make_motion(action, frames, 20.0, np.random.default_rng(seed))
    rot = axis_angle_to_matrix(torch.from_numpy(aa).double().view(frames, 24, 3))
    rot, trans = rotate_global(
        rot, torch.from_numpy(trans).double(), yaw_matrix(torch.tensor(turn, dtype=torch.float64))
    )
    return rot, trans + torch.tensor([at[0], 0.0, at[1]], dtype=torch.float64)


def steps(rot, trans):
    """The largest joint step of each frame pair (m)."""
    joints = forward_kinematics_matrix(rot, trans)
    return (joints[1:] - joints[:-1]).norm(dim=-1).amax(-1)


@pytest.mark.parametrize(("first", "second"), [("walk", "jump"), ("run", "wave"), ("jump", "walk")])
def test_join_keeps_both_motions_and_steps_no_further_than_either(first, second):
    blend = 8
    rot_a, trans_a = motion(first, 40, 0)
    # the second motion far away and facing back: the join must turn and move it
    rot_b, trans_b = motion(second, 36, 1, turn=2.5, at=(5.0, -3.0))
    rot, trans = join(rot_a, trans_a, rot_b, trans_b, blend)
    assert rot.shape == (40 + 36 - blend, 24, 3, 3) and trans.shape == (68, 3)
    lo = 40 - blend
    assert torch.equal(rot[:lo], rot_a[:lo]) and torch.equal(trans[:lo], trans_a[:lo])
    # after the blend: b's own body poses, its path turned and moved as one piece
    assert torch.allclose(rot[lo + blend :, 1:], rot_b[blend:, 1:], atol=1e-12)
    own_steps = torch.diff(trans_b[blend:], dim=0)[:, [0, 2]].norm(dim=-1)
    assert torch.allclose(torch.diff(trans[lo + blend :], dim=0)[:, [0, 2]].norm(dim=-1), own_steps)
    # at the switch the second motion faces the way the first does
    switch = switch_frame(40, blend)
    assert abs(heading_angle(rot[switch, 0]) - heading_angle(rot_a[switch, 0])) < 0.2
    # no joint moves further in a step of the join than in either motion's own steps
    largest = max(steps(rot_a, trans_a).max(), steps(rot_b, trans_b).max())
    assert steps(rot, trans).max() <= 1.05 * largest
    # the blended frames stay on the floor as both motions are
    floor = forward_kinematics_matrix(rot, trans)[..., 1].amin(-1)
    assert floor.min() > -1e-6


def test_join_refuses_a_blend_longer_than_a_motion():
    rot, trans = motion("walk", 10, 0)
    with pytest.raises(ValueError, match="blend_frames=12"):
        join(rot, trans, rot, trans, 12)
    with pytest.raises(ValueError, match="blend_frames=0"):
        join(rot, trans, rot, trans, 0)


def clip_of(action: str, frames: int, seed: int, label: int) -> Clip:
    aa, trans = make_motion(action, frames, 20.0, np.random.default_rng(seed))
    return Clip(f"{action}_{seed}", aa, trans, label, 20.0)


@pytest.fixture(scope="module")
def clips():
    return [clip_of(ACTIONS[k % 3], 50 + 7 * k, k, k % 3) for k in range(9)]


def largest_step(clip: Clip) -> float:
    rot = axis_angle_to_matrix(torch.from_numpy(clip.poses).double().view(-1, 24, 3))
    return float(steps(rot, torch.from_numpy(clip.trans).double()).max())


def test_transition_crops_switch_label_once_at_the_blend(clips):
    ds = MotionDataset(clips, seq_len=48, transition_prob=1.0, transition_frames=6)
    # a 6-frame cross-fade of two fast motions (these synthetic runs step 0.7 m) adds
    # the change of weight times their poses' difference to a step
    limit = 1.5 * max(largest_step(clip) for clip in clips)
    switches = set()
    for seed in range(40):
        item = ds[(seed % 9, seed)]
        frames = item["frame_action"].numpy()
        assert item["rot6d"].shape == (48, 24, 6) and frames.shape == (48,)
        assert item["action"] == clips[seed % 9].label == frames[0]
        change = np.flatnonzero(np.diff(frames))
        assert len(change) == 1 and frames[-1] != frames[0]
        # each action holds for at least 1.5 blends (twice the blend, less half of it)
        switch = int(change[0]) + 1
        assert 9 <= switch <= 48 - 9
        switches.add(switch)
        # no joint jumps across the join
        rotmat = rot6d_to_matrix(item["rot6d"]).double()
        assert steps(rotmat, item["trans"].double()).max() < limit
    assert len(switches) > 5  # the cut is drawn anew for every sample
    again = ds[(3, 7)]
    assert torch.equal(again["rot6d"], ds[(3, 7)]["rot6d"])  # one seed, one sample


def test_transition_crops_of_short_clips_are_as_long_as_the_clips_allow():
    a, b = clip_of("walk", 30, 0, 0), clip_of("jump", 26, 1, 1)
    ds = MotionDataset([a, b], seq_len=48, transition_prob=1.0, transition_frames=6)
    for seed in range(8):
        # 30 + 26 frames less the 6 blended: 50, so every sample has the 48 asked for
        assert ds[(0, seed)]["rot6d"].shape[0] == 48
    tiny = clip_of("jump", 14, 1, 1)
    ds = MotionDataset([a, tiny], seq_len=48, transition_prob=1.0, transition_frames=6)
    for seed in range(4):
        item = ds[(0, seed)]  # all of both: 30 + 14 - 6 frames, the switch 3 frames into the blend
        assert item["rot6d"].shape[0] == 38
        assert item["frame_action"].tolist() == [0] * 27 + [1] * 11


def test_transitions_touch_neither_evaluation_crops_nor_short_clips(clips):
    plain = MotionDataset(clips, seq_len=48)
    joined = MotionDataset(clips, seq_len=48, transition_prob=1.0, transition_frames=6)
    assert torch.equal(joined[2]["rot6d"], plain[2]["rot6d"])  # seed None: centre crop
    # a clip shorter than twice the blend is never joined, nor joined to
    short = replace(clips[0], name="short", poses=clips[0].poses[:10], trans=clips[0].trans[:10])
    ds = MotionDataset(
        [short, clips[1], clips[4]], seq_len=48, transition_prob=1.0, transition_frames=6
    )
    assert ds[(0, 3)]["rot6d"].shape[0] == 10
    # samples that are not transitions are the plain dataset's, draw for draw
    plain = MotionDataset([short, clips[1], clips[4]], seq_len=48)
    for key in ((0, 3), (1, 5), (2, 8)):
        assert torch.equal(ds[key]["rot6d"], plain[key]["rot6d"])
    off = MotionDataset(clips, seq_len=48, transition_prob=0.0, transition_frames=6)
    assert torch.equal(off[(4, 11)]["trans"], MotionDataset(clips, seq_len=48)[(4, 11)]["trans"])
    # clips 1 and 4 are both of action 1, the only other action's clip is the short one
    for seed in range(10):
        assert set(ds[(1, seed)]["frame_action"].tolist()) == {1}


def test_mirrored_transition_crops_take_the_twin_labels(clips):
    ds = MotionDataset(
        clips,
        seq_len=48,
        mirror_prob=1.0,
        mirror_labels=[1, 0, 2],
        transition_prob=1.0,
        transition_frames=6,
    )
    for seed in range(12):
        item = ds[(seed % 9, seed)]
        assert item["action"] == [1, 0, 2][clips[seed % 9].label]
        assert item["frame_action"][0] == item["action"]
        # the second clip's label is mirrored too: the pair of labels is a pair of twins
        # of two different clips' labels, never the unmirrored second label
        labels = item["frame_action"].unique().tolist()
        assert len(labels) == 2 and item["frame_action"][-1] != item["action"]
    # a mirrored transition between the two sided classes: 0 -> 1 becomes 1 -> 0
    pair = MotionDataset(
        [clips[0], clips[1]],
        seq_len=48,
        mirror_prob=1.0,
        mirror_labels=[1, 0, 2],
        transition_prob=1.0,
        transition_frames=6,
    )
    frames = pair[(0, 2)]["frame_action"]
    assert frames[0] == 1 and frames[-1] == 0


@pytest.mark.parametrize(
    ("augment", "extra", "message"),
    [
        ({"transition_prob": 1.5}, {}, r"data.augment.transition_prob must be in \[0, 1\]"),
        ({"transition_prob": "often"}, {}, "data.augment.transition_prob must be in"),
        ({"transition_prob": 0.5, "transition_frames": 0}, {}, "transition_frames must be an int"),
        (
            {"transition_prob": 0.5, "transition_frames": 2.5},
            {},
            "transition_frames must be an int",
        ),
        ({"transition_prob": 0.5, "transition_frames": 11}, {}, "at most 10 frames"),
        ({"transition_prob": 0.5}, {"multi_label": True}, "needs one label per clip"),
        ({"transition_odds": 0.5}, {}, "unknown keys.*transition_prob"),
    ],
)
def test_bad_transition_settings_are_refused_by_name(augment, extra, message):
    with pytest.raises(ConfigError, match=message):
        ListDataModule({}, seq_len=32, augment=augment, **extra)


def test_transitions_apply_to_the_training_split_only(clips):
    dm = ListDataModule(
        {"train": clips, "val": clips},
        seq_len=48,
        augment={"transition_prob": 1.0, "transition_frames": 6},
    )
    assert dm.dataset("train").transition_prob == 1.0
    assert dm.dataset("val").transition_prob == 0.0
