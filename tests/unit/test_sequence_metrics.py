"""eval.task=sequence's scores: per-frame joint acceleration against a numpy reference,
per-segment recognition with margins, and the peaks at switches."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from posegpt.body import rotate_joints, smpl_skeleton, yaw_matrix
from posegpt.metrics.sequence import (
    SequenceScore,
    acceleration_percentile,
    boundaries,
    frame_acceleration,
)
from posegpt.models.evaluator import EvaluatorOutput


def reference_acceleration(joints: np.ndarray, length: int, fps: float) -> np.ndarray:
    out = np.full(joints.shape[0], np.nan)
    for t in range(1, length - 1):
        a = joints[t + 1] - 2 * joints[t] + joints[t - 1]
        out[t] = max(np.linalg.norm(a[j]) for j in range(a.shape[0])) * fps * fps
    return out


def test_frame_acceleration_equals_a_loop_over_frames_and_joints():
    g = torch.Generator().manual_seed(0)
    joints = torch.randn(2, 9, 24, 3, generator=g).cumsum(1) * 0.01
    length = torch.tensor([9, 6])
    acc = frame_acceleration(joints, length, 20.0).numpy()
    for b in range(2):
        np.testing.assert_allclose(
            acc[b], reference_acceleration(joints[b].double().numpy(), int(length[b]), 20.0)
        )
    values = np.concatenate([acc[0][1:8], acc[1][1:5]])
    assert acceleration_percentile(joints, length, 20.0, 50) == pytest.approx(np.median(values))


class ByMeanHeight(torch.nn.Module):
    """A stand-in evaluator: class 0 below 1 m mean joint height, class 1 above."""

    def forward(self, joints: torch.Tensor, length: torch.Tensor) -> EvaluatorOutput:
        heights = torch.stack([joints[i, : int(n), :, 1].mean() for i, n in enumerate(length)])
        logits = torch.stack([1.0 - heights, heights - 1.0], -1)
        return EvaluatorOutput(features=logits, logits=logits)


def test_segments_are_recognised_without_their_transition_frames_and_peaks_found():
    t = 60
    joints = torch.zeros(1, t, 24, 3)
    joints[0, 30:, :, 1] = 2.0  # a jump at frame 30: action 0 low, then action 1 high
    joints[0, 27:33, :, 1] = 5.0  # the transition: misleading if it were kept
    score = SequenceScore(ByMeanHeight(), fps=20.0, margin=5, window=5)
    segments = [[(0, 30, 0), (30, 60, 1)]]
    assert boundaries(segments[0]) == [30]
    score.update(joints, torch.tensor([t]), segments)
    result = score.compute()
    assert result["segment_accuracy"] == 1.0 and result["segments"] == 2
    # the largest second difference near frame 30: |5 - 0| or |2 - 5| steps of 3 m at 20 fps
    assert result["boundaries"] == 1
    assert result["peak_acceleration_max"] == pytest.approx(5.0 * 400)
    wrong = SequenceScore(ByMeanHeight(), fps=20.0)
    wrong.update(joints, torch.tensor([t]), [[(0, 30, 1), (30, 60, 1)]])
    assert wrong.compute()["segment_accuracy"] == 0.5


def test_a_smooth_switch_peaks_low_and_one_segment_has_no_boundary():
    t = torch.arange(40, dtype=torch.float64) / 20.0
    joints = torch.zeros(1, 40, 24, 3, dtype=torch.float64)
    joints[0, :, :, 0] = (0.5 * t**2)[:, None]  # 1 m/s² everywhere
    score = SequenceScore(ByMeanHeight(), fps=20.0)
    score.update(joints.float(), torch.tensor([40]), [[(0, 20, 0), (20, 40, 0)]])
    assert score.compute()["peak_acceleration_max"] == pytest.approx(1.0, rel=1e-3)
    single = SequenceScore(ByMeanHeight(), fps=20.0)
    single.update(joints.float(), torch.tensor([40]), [[(0, 40, 0)]])
    result = single.compute()
    assert result["boundaries"] == 0 and torch.isnan(result["peak_acceleration_mean"])
    with pytest.warns(UserWarning, match="before the ``update``"):
        empty = SequenceScore(ByMeanHeight(), fps=20.0).compute()
    assert torch.isnan(empty["segment_accuracy"])


class WalksForward(torch.nn.Module):
    """A stand-in evaluator that sees headings: class 0 when the root moves along +z (the
    way a training crop faces), class 1 when it moves sideways; it keeps what it saw."""

    def __init__(self) -> None:
        super().__init__()
        self.seen: list[torch.Tensor] = []

    def forward(self, joints: torch.Tensor, length: torch.Tensor) -> EvaluatorOutput:
        self.seen += [joints[i, : int(n)] for i, n in enumerate(length)]
        moved = torch.stack(
            [joints[i, int(n) - 1, 0] - joints[i, 0, 0] for i, n in enumerate(length)]
        )
        logits = torch.stack([moved[:, 2], moved[:, 0].abs()], -1)
        return EvaluatorOutput(features=logits, logits=logits)


def test_a_crop_turned_about_the_vertical_is_recognised_as_the_unturned_one():
    t = 30
    walk = smpl_skeleton().rest_joints().expand(t, 24, 3).clone()
    walk[..., 2] += 0.05 * torch.arange(t, dtype=walk.dtype)[:, None]  # facing +z, walking on
    turned = rotate_joints(walk, yaw_matrix(torch.tensor(torch.pi / 2))) + torch.tensor([2.0, 0, 1])
    evaluator = WalksForward()
    score = SequenceScore(evaluator, fps=20.0)
    score.update(torch.stack([walk, turned]), torch.tensor([t, t]), [[(0, t, 0)], [(0, t, 0)]])
    assert score.compute()["segment_accuracy"] == 1.0
    torch.testing.assert_close(evaluator.seen[1], evaluator.seen[0], atol=1e-5, rtol=0)
    # the same within one long motion: it walks on after turning a quarter to its left
    long = torch.cat([walk, turned - turned[:1, :1] + walk[-1:, :1]])
    score = SequenceScore(evaluator, fps=20.0, margin=2)
    score.update(long[None], torch.tensor([2 * t]), [[(0, t, 0), (t, 2 * t, 0)]])
    assert score.compute()["segment_accuracy"] == 1.0
