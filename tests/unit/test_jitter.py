"""Jitter (posegpt.metrics.jitter): against a plain numpy loop, on a smooth motion at
several frame rates (the physical value), and on a real walk with 1 cm of added jitter."""

import math

import numpy as np
import pytest
import torch

from posegpt.metrics.jitter import Jitter, jitter
from tests.motion_quality_helpers import real_walk


def _numpy_jitter(joints: np.ndarray, mask: np.ndarray, fps: float) -> tuple[float, float]:
    acc, jerk = [], []
    for b in range(joints.shape[0]):
        for t in range(joints.shape[1]):
            for j in range(joints.shape[2]):
                if t + 2 < joints.shape[1] and mask[b, t : t + 3].all():
                    p = joints[b, t : t + 3, j]
                    acc.append(np.linalg.norm(p[2] - 2 * p[1] + p[0]) * fps**2)
                if t + 3 < joints.shape[1] and mask[b, t : t + 4].all():
                    p = joints[b, t : t + 4, j]
                    jerk.append(np.linalg.norm(p[3] - 3 * p[2] + 3 * p[1] - p[0]) * fps**3)
    return float(np.mean(acc)), float(np.mean(jerk))


def _circle(fps: float, seconds: float = 2.0, radius: float = 0.5, hz: float = 1.0) -> torch.Tensor:
    """Every joint on a horizontal circle at ``hz`` turns a second: acceleration
    r w^2, jerk r w^3."""
    t = torch.arange(int(seconds * fps) + 1, dtype=torch.float64) / fps
    w = 2 * math.pi * hz
    path = torch.stack(
        [radius * torch.cos(w * t), torch.ones_like(t), radius * torch.sin(w * t)], -1
    )
    return path[None, :, None].expand(1, -1, 24, 3).clone()


def test_matches_a_numpy_loop_and_ignores_invalid_frames():
    g = torch.Generator().manual_seed(0)
    joints = torch.randn(3, 12, 24, 3, generator=g, dtype=torch.float64)
    mask = torch.ones(3, 12, dtype=torch.bool)
    mask[1, 8:] = False
    mask[2, 5] = False  # a hole: no triplet across it
    joints[~mask] = math.nan
    acc, jerk = _numpy_jitter(joints.numpy(), mask.numpy(), 20.0)
    out = jitter(joints, mask, 20.0)
    assert out["acceleration_m_s2"] == pytest.approx(acc, rel=1e-12)
    assert out["jerk_m_s3"] == pytest.approx(jerk, rel=1e-12)


def test_a_smooth_motion_scores_its_physical_value_at_any_frame_rate():
    w = 2 * math.pi
    for fps in (15.0, 30.0, 60.0):
        out = jitter(_circle(fps), torch.ones(1, _circle(fps).shape[1], dtype=torch.bool), fps)
        assert out["acceleration_m_s2"] == pytest.approx(0.5 * w**2, rel=0.1)
        assert out["jerk_m_s3"] == pytest.approx(0.5 * w**3, rel=0.1)


def test_1_cm_of_added_jitter_on_a_real_walk_multiplies_its_acceleration():
    walk = real_walk(fps=20.0)
    mask = torch.ones(walk.shape[:2], dtype=torch.bool)
    base = jitter(walk, mask, 20.0)
    assert 2.0 < base["acceleration_m_s2"] < 10.0  # a real walk: a few m/s^2
    noisy = walk + 0.01 * torch.randn(walk.shape, generator=torch.Generator().manual_seed(0))
    out = jitter(noisy, mask, 20.0)
    assert out["acceleration_m_s2"] > 2 * base["acceleration_m_s2"]
    assert out["jerk_m_s3"] > 3 * base["jerk_m_s3"]


def test_summed_states_are_the_metric_over_all_data_and_short_motions_are_nan():
    a, b = _circle(20.0), _circle(30.0, seconds=1.0)
    whole, first, second = Jitter(), Jitter(), Jitter()
    for metric, parts in (
        (whole, [(a, 20.0), (b, 30.0)]),
        (first, [(a, 20.0)]),
        (second, [(b, 30.0)]),
    ):
        for joints, fps in parts:
            metric.update(joints, torch.ones(joints.shape[:2], dtype=torch.bool), fps)
    first.merge_state(second)
    for key, value in first.compute().items():
        assert float(value) == pytest.approx(float(whole.compute()[key]), rel=1e-12)
    two = jitter(a[:, :2], torch.ones(1, 2, dtype=torch.bool), 20.0)
    assert math.isnan(two["acceleration_m_s2"]) and math.isnan(two["jerk_m_s3"])
