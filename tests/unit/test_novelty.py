"""Novelty (posegpt.metrics.novelty): nearest distances against brute force, and a copied
training clip (moved and turned, or a stretch of one) found at distance 0."""

import math

import pytest
import torch

from posegpt.body.rotations import yaw_matrix
from posegpt.metrics.novelty import (
    canonical_windows,
    first_windows,
    nearest_distances,
    sliding_windows,
)
from tests.motion_quality_helpers import real_walks


def test_nearest_distances_equal_brute_force_across_chunks(monkeypatch):
    monkeypatch.setattr("posegpt.metrics.novelty.CHUNK", 3)
    g = torch.Generator().manual_seed(0)
    queries, refs = torch.randn(10, 5, generator=g), torch.randn(7, 5, generator=g)
    brute = torch.tensor([min(float((q - r).norm()) for r in refs) for q in queries])
    torch.testing.assert_close(nearest_distances(queries, refs).float(), brute)
    with pytest.raises(ValueError, match="no reference"):
        nearest_distances(queries, refs[:0])


def test_a_copied_training_clip_is_at_distance_zero_wherever_it_stands():
    joints, mask = real_walks(20.0)
    length = mask.sum(1)
    frames = 32
    train = canonical_windows(sliding_windows(joints[1:], length[1:], frames, stride=4), frames)
    turn = yaw_matrix(torch.tensor(1.2))
    copy = joints[1:2] @ turn.T + torch.tensor([3.0, 0.0, -2.0])  # moved and turned
    stretch = joints[2:3, 8:]  # a stretch starting on the stride
    queries = torch.cat([copy[:, :frames], stretch[:, :frames], joints[:1, :frames]])
    distance = nearest_distances(canonical_windows(queries, frames), train)
    assert float(distance[0]) < 1e-5 and float(distance[1]) < 1e-5
    assert float(distance[2]) > 0.05  # another walk: centimetres away per joint


def test_windows_cover_each_motion_and_skip_short_ones():
    joints = torch.arange(10.0)[None, :, None, None].expand(2, 10, 24, 3).clone()
    windows = sliding_windows(joints, torch.tensor([10, 5]), frames=6, stride=3)
    assert [int(w[0, 0, 0]) for w in windows] == [0, 3, 4]  # the last start included
    assert first_windows(joints, torch.tensor([10, 5]), 6).shape == (1, 6, 24, 3)
    scaled = canonical_windows(torch.zeros(1, 6, 24, 3) + torch.tensor([0.0, 1.0, 0.0]), 6)
    assert float(scaled.norm()) == pytest.approx(math.sqrt(6 * 24) / math.sqrt(6 * 24))
