"""Foot contact measures (posegpt.metrics.foot_skating): the skating ratio against a
transcription of the reference's definition, and each measure on what it must see: a
frozen pose gliding over the floor, a real clip lifted off it or sunk into it, the same
clip at 15, 30 and 60 fps, added jitter."""

import math

import numpy as np
import pytest
import torch
from scipy.ndimage import uniform_filter1d

from posegpt.body import smpl_skeleton
from posegpt.metrics.foot_skating import (
    FOOT_JOINTS,
    TOE_JOINTS,
    FootContact,
    at_reference_rate,
    foot_contact,
    joint_indices,
    skating_ratios,
)
from tests.motion_quality_helpers import real_walk, real_walks

SKELETON = smpl_skeleton()


def _reference_skating_ratio(joints: np.ndarray) -> np.ndarray:
    """Guided Motion Diffusion's calculate_skating_ratio, written out from its definition
    (20 fps, toes 10 and 11, y up, every frame valid): per motion, the ratio (B,)."""
    feet = joints[:, :, [10, 11]].transpose(0, 2, 3, 1)  # (B, 2, 3, T)
    speed = np.linalg.norm(feet[:, :, [0, 2], 1:] - feet[:, :, [0, 2], :-1], axis=2) * 20.0
    average = uniform_filter1d(speed, axis=-1, size=5, mode="constant", origin=0)
    height = feet[:, :, 1]
    contact = (height[:, :, :-1] < 0.05) & (height[:, :, 1:] < 0.05)
    skating = contact & (speed > 0.5) & (average > 0.5)
    skating = skating[:, 0] | skating[:, 1]
    return skating.sum(1) / skating.shape[1]


def _random_motions(seed: int, b: int = 6, t: int = 40) -> torch.Tensor:
    """Toes wandering near the floor at speeds around the threshold."""
    g = torch.Generator().manual_seed(seed)
    joints = torch.zeros(b, t, 24, 3, dtype=torch.float64)
    steps = 0.04 * torch.randn(b, t, 24, 3, generator=g, dtype=torch.float64)
    joints[..., [0, 2]] = steps[..., [0, 2]].cumsum(1)
    joints[..., 1] = 0.1 * torch.rand(b, t, 24, generator=g, dtype=torch.float64)
    return joints


def _glide(t: int = 40, fps: float = 20.0, speed: float = 1.0) -> torch.Tensor:
    """A frozen standing pose sliding along +x at ``speed`` m/s, toes on the floor."""
    pose = torch.zeros(24, 3)
    pose[:, 1] = 0.9
    pose[joint_indices(FOOT_JOINTS), 1] = torch.tensor([0.08, 0.08, 0.01, 0.01])
    joints = pose.expand(1, t, 24, 3).clone()
    joints[..., 0] += speed * torch.arange(t)[None, :, None] / fps
    return joints


def _all(joints: torch.Tensor) -> torch.Tensor:
    return torch.ones(joints.shape[:2], dtype=torch.bool)


def test_toes_and_feet_are_the_smpl_joints_by_name():
    assert joint_indices(TOE_JOINTS) == [10, 11]
    assert joint_indices(FOOT_JOINTS) == [7, 8, 10, 11]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_skating_ratio_equals_the_reference_definition_at_20_fps(seed):
    joints = _random_motions(seed)
    expected = _reference_skating_ratio(joints.numpy())
    assert 0 < expected.mean() < 1  # the case tests something
    ours = skating_ratios(joints, _all(joints), fps=20.0)
    np.testing.assert_allclose(ours.numpy(), expected, rtol=0, atol=1e-12)


def test_padded_frames_are_the_motions_own_length_and_nan_never_enters():
    joints = _random_motions(3, b=2, t=30)
    mask = _all(joints)
    mask[1, 20:] = False
    padded = joints.clone()
    padded[1, 20:] = math.nan
    ratios = skating_ratios(padded, mask, fps=20.0)
    short = torch.from_numpy(_reference_skating_ratio(joints[1:, :20].numpy()))
    assert float(ratios[1]) == pytest.approx(float(short[0]), abs=1e-12)
    out = foot_contact(padded, mask, fps=20.0)
    assert all(math.isfinite(v) for v in out.values())


def test_motions_are_read_at_20_fps_each_to_its_own_length():
    joints = _random_motions(6, b=2, t=41)
    mask = _all(joints)
    mask[1, 21:] = False  # 21 frames at 40 fps: 0.5 s, 11 frames at 20 fps
    same, same_mask = at_reference_rate(joints, mask, 20.0)
    assert torch.equal(same_mask, mask) and torch.equal(same[mask], joints[mask])
    half, half_mask = at_reference_rate(joints, mask, 40.0)
    assert half_mask.sum(1).tolist() == [21, 11]
    torch.testing.assert_close(half[0], joints[0, ::2], rtol=0, atol=1e-12)
    torch.testing.assert_close(half[1, :11], joints[1, :21:2], rtol=0, atol=1e-12)


def test_a_frozen_pose_gliding_at_1_m_s_skates_in_every_pair():
    for fps in (20.0, 30.0, 60.0):
        out = foot_contact(_glide(fps=fps), _all(_glide(fps=fps)), fps)
        assert out["skating_ratio"] == pytest.approx(1.0)
        assert out["contact_fraction"] == 0.0  # too fast to be planted: it skates
        assert out["floating_fraction"] == 0.0 and out["penetration_fraction"] == 0.0
    slow = _glide(speed=0.3)  # under the skating speed: slips, does not "skate"
    out = foot_contact(slow, _all(slow), 20.0)
    assert out["skating_ratio"] == 0.0 and out["foot_sliding_cm_s"] == pytest.approx(30.0)
    assert out["contact_fraction"] == 1.0


def test_one_low_frame_does_not_break_the_glide():
    """The per-motion lowest-point rule gave NaN here: one frame 10 cm low moved the
    'floor' under every other frame."""
    joints = _glide(speed=0.3)
    joints[:, 7, :, 1] -= 0.10
    out = foot_contact(joints, _all(joints), 20.0)
    assert out["foot_sliding_cm_s"] == pytest.approx(30.0, rel=1e-5)
    assert out["penetration_fraction"] == pytest.approx(1 / 40)
    fast = _glide()
    fast[:, 7, :, 1] -= 0.10
    assert foot_contact(fast, _all(fast), 20.0)["skating_ratio"] == pytest.approx(1.0)


def test_a_real_walk_lifted_off_the_floor_floats_and_one_sunk_into_it_penetrates():
    joints = real_walk(fps=20.0)
    mask = _all(joints)
    base = foot_contact(joints, mask, 20.0)
    assert 0 < base["skating_ratio"] < 0.2 and base["floating_fraction"] < 0.1
    assert base["penetration_fraction"] == 0.0
    lifted = joints + torch.tensor([0.0, 0.5, 0.0])
    out = foot_contact(lifted, mask, 20.0)
    assert out["floating_fraction"] == 1.0 and out["skating_ratio"] == 0.0
    assert math.isnan(out["foot_sliding_cm_s"]) and out["contact_fraction"] == 0.0
    sunk = joints - torch.tensor([0.0, 0.1, 0.0])
    out = foot_contact(sunk, mask, 20.0)
    assert out["penetration_fraction"] > 0.9 and out["floating_fraction"] == 0.0


def test_the_same_walks_at_15_30_and_60_fps_score_within_10_percent():
    figures = {}
    for fps in (15.0, 30.0, 60.0):
        joints, mask = real_walks(fps)
        figures[fps] = foot_contact(joints, mask, fps)
    for key in ("skating_ratio", "foot_sliding_cm_s", "contact_fraction", "floating_fraction"):
        values = [figures[fps][key] for fps in figures]
        assert max(values) <= 1.1 * min(values) + 1e-9, (key, values)


def test_added_jitter_of_1_cm_raises_the_skating():
    joints = real_walk(fps=20.0)
    g = torch.Generator().manual_seed(0)
    noisy = joints + 0.01 * torch.randn(joints.shape, generator=g)
    base = foot_contact(joints, _all(joints), 20.0)
    out = foot_contact(noisy, _all(noisy), 20.0)
    assert out["skating_ratio"] > 1.3 * base["skating_ratio"]
    assert out["foot_sliding_cm_s"] > 2 * base["foot_sliding_cm_s"]


def test_summed_states_of_two_metrics_are_the_metric_over_all_data():
    """What DDP's sum reduction does: each rank's states added."""
    a, b = _random_motions(4), _random_motions(5, b=3, t=25)
    whole, first, second = FootContact(), FootContact(), FootContact()
    whole.update(a, _all(a), 20.0)
    whole.update(b, _all(b), 30.0)
    first.update(a, _all(a), 20.0)
    second.update(b, _all(b), 30.0)
    first.merge_state(second)
    expected = whole.compute()
    for key, value in first.compute().items():
        assert float(value) == pytest.approx(float(expected[key]), rel=1e-12), key
    ratios = torch.cat([skating_ratios(a, _all(a), 20.0), skating_ratios(b, _all(b), 30.0)])
    assert float(expected["skating_ratio"]) == pytest.approx(float(ratios.mean()), rel=1e-12)


def test_no_valid_pair_is_nan_not_zero_and_bad_input_is_refused():
    joints = _glide(t=3)
    out = foot_contact(joints, torch.tensor([[True, False, False]]), 20.0)
    assert math.isnan(out["skating_ratio"]) and math.isnan(out["foot_sliding_cm_s"])
    single = foot_contact(joints[:, :1], torch.ones(1, 1, dtype=torch.bool), 30.0)
    assert math.isnan(single["skating_ratio"]) and single["floating_fraction"] == 0.0
    empty = foot_contact(joints[:0], torch.ones(0, 3, dtype=torch.bool), 20.0)
    assert all(math.isnan(v) for v in empty.values())
    with pytest.raises(ValueError, match=r"\(B, T, 24, 3\)"):
        foot_contact(joints[:, :, :22], _all(joints), 20.0)
    with pytest.raises(ValueError, match="fps must be positive"):
        foot_contact(joints, _all(joints), 0.0)
