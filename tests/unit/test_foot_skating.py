"""Foot skating (posegpt.metrics.foot_skating) against a plain numpy loop, and on feet
planted, sliding, lifted and floating."""

import math

import numpy as np
import pytest
import torch

from posegpt.body import smpl_skeleton
from posegpt.metrics.foot_skating import FOOT_JOINTS, FootSkating, foot_indices, foot_skating


def _numpy_skating(
    joints: np.ndarray, mask: np.ndarray, fps: float, height: float = 0.05
) -> tuple[float, float]:
    """(cm/s, contact fraction), written out motion by motion, joint by joint, pair by pair."""
    speeds, samples = [], 0
    for b in range(joints.shape[0]):
        frames = [t for t in range(joints.shape[1]) if mask[b, t]]
        for j in foot_indices():
            if not frames:
                continue
            floor = min(joints[b, t, j, 1] for t in frames)
            for t in range(joints.shape[1] - 1):
                if not (mask[b, t] and mask[b, t + 1]):
                    continue
                samples += 1
                if joints[b, t, j, 1] - floor < height and joints[b, t + 1, j, 1] - floor < height:
                    dx, dz = joints[b, t + 1, j, [0, 2]] - joints[b, t, j, [0, 2]]
                    speeds.append(math.hypot(dx, dz) * fps)
    skating = 100 * float(np.mean(speeds)) if speeds else math.nan
    return skating, (len(speeds) / samples if samples else math.nan)


def _batch(seed: int, b: int = 4, t: int = 9) -> tuple[torch.Tensor, torch.Tensor]:
    """Random joints with heights around the contact threshold and random holes in the mask,
    NaN in every invalid frame."""
    g = torch.Generator().manual_seed(seed)
    joints = 0.05 * torch.randn(b, t, 24, 3, generator=g, dtype=torch.float64)
    joints[..., 1] = 0.12 * torch.rand(b, t, 24, generator=g, dtype=torch.float64)
    mask = torch.rand(b, t, generator=g) < 0.8
    mask[0] = True
    joints[~mask] = math.nan
    return joints, mask


def _walk(t: int = 10) -> torch.Tensor:
    """One motion (1, t, 24, 3): the body moves 1 m/frame along x, every foot joint on y = 0."""
    joints = torch.zeros(1, t, 24, 3)
    joints[..., 0] = torch.arange(t, dtype=torch.float32)[None, :, None]
    joints[..., 1] = 0.9
    joints[:, :, foot_indices(), 1] = 0.0
    return joints


def test_foot_joints_are_the_ankles_and_toes_by_name():
    names = [smpl_skeleton().joint_names[j] for j in foot_indices()]
    assert names == list(FOOT_JOINTS) and foot_indices() == [7, 8, 10, 11]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_matches_numpy_and_padded_nan_never_reaches_the_result(seed):
    joints, mask = _batch(seed)
    skating, fraction = _numpy_skating(joints.numpy(), mask.numpy(), fps=20.0)
    out = foot_skating(joints, mask, fps=20.0)
    assert 0 < fraction < 1 and math.isfinite(out["foot_skating_cm_s"])
    assert out["foot_skating_cm_s"] == pytest.approx(skating, rel=1e-9)
    assert out["contact_fraction"] == pytest.approx(fraction, rel=1e-9)


def test_a_planted_foot_does_not_skate_and_a_sliding_one_at_its_speed():
    planted = _walk()
    planted[:, :, foot_indices(), 0] = 0.0  # feet stay put while the body moves
    mask = torch.ones(1, 10, dtype=torch.bool)
    out = foot_skating(planted, mask, fps=30.0)
    assert out == {"foot_skating_cm_s": 0.0, "contact_fraction": 1.0}

    sliding = planted.clone()
    t = torch.arange(10, dtype=torch.float32)[None, :, None]
    sliding[:, :, foot_indices(), 0] = 0.01 * t  # 0.01 and 0.02 m a frame: 0.5 m/s at 20 fps
    sliding[:, :, foot_indices(), 2] = 0.02 * t + 5.0
    out = foot_skating(sliding, mask, fps=20.0)
    assert out["foot_skating_cm_s"] == pytest.approx(100 * 20 * math.hypot(0.01, 0.02), rel=1e-5)
    assert out["contact_fraction"] == 1.0
    # the vertical motion within the contact band is not skating
    sliding[:, :, foot_indices(), 1] = 0.03 * (t % 2)
    assert foot_skating(sliding, mask, fps=20.0)["foot_skating_cm_s"] == pytest.approx(
        100 * 20 * math.hypot(0.01, 0.02), rel=1e-5
    )


def test_a_lifted_foot_is_not_counted_and_a_floating_motion_is_judged():
    joints = _walk()  # feet moving with the body at 1 m a frame
    left = [smpl_skeleton().index(n) for n in ("left_ankle", "left_foot")]
    right = [smpl_skeleton().index(n) for n in ("right_ankle", "right_foot")]
    joints[:, :, right, 0] = 0.0  # the right foot planted
    joints[:, 1:, left, 1] = 0.3  # the left one in the air after frame 0: no contact pair
    mask = torch.ones(1, 10, dtype=torch.bool)
    out = foot_skating(joints, mask, fps=30.0)
    assert out == {"foot_skating_cm_s": 0.0, "contact_fraction": 0.5}
    floating = joints.clone()
    floating[..., 1] += 1.5  # the same motion 1.5 m above the floor
    assert foot_skating(floating, mask, fps=30.0) == out


def test_no_contact_is_nan_not_zero():
    joints = _walk(4)
    joints[:, :, foot_indices(), 1] = 0.1 * torch.arange(4.0)[None, :, None]  # rising steadily
    out = foot_skating(joints, torch.ones(1, 4, dtype=torch.bool), fps=20.0)
    assert math.isnan(out["foot_skating_cm_s"]) and out["contact_fraction"] == 0.0
    one_frame = foot_skating(joints, torch.tensor([[True, False, False, False]]), fps=20.0)
    assert math.isnan(one_frame["foot_skating_cm_s"]) and math.isnan(one_frame["contact_fraction"])


def test_summed_states_of_two_metrics_are_the_metric_over_all_data():
    """What DDP's sum reduction does: each rank's states added (torchmetrics' merge_state
    reduces with each state's dist_reduce_fx)."""
    (a, mask_a), (b, mask_b) = _batch(3), _batch(4, b=3, t=6)
    whole, first, second = FootSkating(), FootSkating(), FootSkating()
    whole.update(a, mask_a, fps=20.0)
    whole.update(b, mask_b, fps=30.0)
    first.update(a, mask_a, fps=20.0)
    second.update(b, mask_b, fps=30.0)
    first.merge_state(second)
    expected = whole.compute()
    for key, value in first.compute().items():
        assert float(value) == pytest.approx(float(expected[key]), rel=1e-12), key
    alone = foot_skating(a, mask_a, fps=20.0)["foot_skating_cm_s"]
    assert float(expected["foot_skating_cm_s"]) != pytest.approx(alone)


def test_bad_input_is_refused():
    joints, mask = _batch(0)
    with pytest.raises(ValueError, match=r"\(B, T, 24, 3\)"):
        foot_skating(joints[:, :, :22], mask, fps=20.0)
    with pytest.raises(ValueError, match="fps must be positive"):
        foot_skating(joints, mask, fps=0.0)
    with pytest.raises(ValueError, match="contact_height must be positive"):
        FootSkating(contact_height=-1.0)
