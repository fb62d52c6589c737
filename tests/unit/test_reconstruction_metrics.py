"""Reconstruction errors (posegpt.metrics.reconstruction) against a plain numpy loop, and
their per-class table (posegpt.reports.reconstruction)."""

import math

import numpy as np
import pytest
import torch

from posegpt.metrics.reconstruction import (
    ERRORS,
    ReconstructionError,
    joint_errors,
)
from posegpt.reports.reconstruction import per_class_table


def _numpy_errors(pred: np.ndarray, true: np.ndarray) -> dict[str, float]:
    """The three errors of one frame (24, 3), written out joint by joint."""
    full = np.mean([np.linalg.norm(pred[j] - true[j]) for j in range(24)])
    aligned = np.mean(
        [np.linalg.norm((pred[j] - pred[0]) - (true[j] - true[0])) for j in range(24)]
    )
    return {"mpjpe": full, "mpjpe_aligned": aligned, "root": np.linalg.norm(pred[0] - true[0])}


def _batch(seed: int, b: int = 5, t: int = 7):
    g = torch.Generator().manual_seed(seed)
    true = torch.randn(b, t, 24, 3, generator=g, dtype=torch.float64)
    pred = true + 0.05 * torch.randn(b, t, 24, 3, generator=g, dtype=torch.float64)
    pred[..., 0, :] += 0.2  # a root offset: the aligned error must not see it
    lengths = torch.randint(1, t + 1, (b,), generator=g)
    valid = torch.arange(t)[None] < lengths[:, None]
    return pred, true, valid


def test_joint_errors_match_numpy_and_alignment_removes_the_root():
    pred, true, _ = _batch(0)
    errors = joint_errors(pred, true)
    for i in range(pred.shape[0]):
        for f in range(pred.shape[1]):
            ref = _numpy_errors(pred[i, f].numpy(), true[i, f].numpy())
            for key in ERRORS:
                assert errors[key][i, f].item() == pytest.approx(ref[key], rel=1e-9)
    moved = joint_errors(true + torch.tensor([0.3, -0.1, 2.0], dtype=true.dtype), true)
    assert moved["mpjpe_aligned"].abs().max().item() < 1e-12
    assert torch.allclose(moved["root"], torch.full_like(moved["root"], math.sqrt(4.1)))


def test_reconstruction_error_is_frame_weighted_per_class_over_updates():
    metric = ReconstructionError(num_classes=4)
    sums = {k: np.zeros(4) for k in ERRORS}
    frames, clips = np.zeros(4), np.zeros(4, dtype=int)
    for seed, labels in ((1, [0, 2, 2, 0, 1]), (2, [1, 1, 0, 2, 2])):
        pred, true, valid = _batch(seed)
        metric.update(pred.float(), true.float(), valid, torch.tensor(labels))
        for i, c in enumerate(labels):
            clips[c] += 1
            for f in range(pred.shape[1]):
                if valid[i, f]:
                    frames[c] += 1
                    ref = _numpy_errors(pred[i, f].numpy(), true[i, f].numpy())
                    for key in ERRORS:
                        sums[key][c] += ref[key]
    out = metric.compute()
    assert out["clips"].tolist() == clips.tolist() and out["frames"].tolist() == frames.tolist()
    for key in ERRORS:
        overall = 1000 * sums[key].sum() / frames.sum()
        assert out[f"{key}_mm"].item() == pytest.approx(overall, rel=1e-5)
        per_class = out[f"{key}_mm_per_class"].numpy()
        assert np.allclose(per_class[:3], 1000 * sums[key][:3] / frames[:3], rtol=1e-5)
        assert math.isnan(per_class[3])  # class 3 has no clips


def test_a_nan_in_a_padded_frame_never_reaches_the_errors():
    pred, true, valid = _batch(4)
    valid[0, -1] = False  # a padded frame holding NaN (0 * NaN would be NaN)
    pred[0, -1] = float("nan")
    clean, dirty = ReconstructionError(num_classes=2), ReconstructionError(num_classes=2)
    labels = torch.tensor([0, 1, 0, 1, 0])
    clean.update(torch.nan_to_num(pred), true, valid, labels)
    dirty.update(pred, true, valid, labels)
    for key, value in dirty.compute().items():
        assert torch.equal(value, clean.compute()[key]), key


def test_reconstruction_error_rejects_labels_outside_its_classes():
    pred, true, valid = _batch(3)
    with pytest.raises(ValueError, match=r"labels must lie in \[0, 3\), got 0\.\.3"):
        ReconstructionError(num_classes=3).update(pred, true, valid, torch.tensor([0, 1, 3, 2, 0]))


def test_per_class_table_lists_classes_with_clips_then_all():
    row = {"clips": 2, "mpjpe_mm": 50.0, "mpjpe_aligned_mm": 20.0, "root_mm": 40.0}
    empty = {"clips": 0, "mpjpe_mm": math.nan, "mpjpe_aligned_mm": math.nan, "root_mm": math.nan}
    results = {
        "per_class": {"walk": row, "run": empty},
        "num_clips": 2,
        "mpjpe_mm": 50.0,
        "mpjpe_aligned_mm": 20.0,
        "root_mm": 40.0,
    }
    lines = per_class_table(results, ["walk", "run"]).splitlines()
    assert lines[2] == "| walk | 2 | 50.0 | 20.0 | 40.0 |"
    assert lines[3] == "| all | 2 | 50.0 | 20.0 | 40.0 |" and len(lines) == 4
