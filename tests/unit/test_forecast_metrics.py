"""ADE / FDE best of N and APD against loops written from the definitions."""

import itertools

import numpy as np
import pytest
import torch

from posegpt.metrics.forecast import ForecastMetrics


def frame_errors(a, c, frames, distance):
    d = a[frames] - c[frames]  # (F, J, 3)
    if distance == "joint":
        return np.linalg.norm(d, axis=-1).mean(-1)
    return np.linalg.norm(d.reshape(len(frames), -1), axis=-1)


def reference(pred, target, mask, distance):
    """Per input: frames to score, errors per sample, min over samples; APD over pairs."""
    ade, fde, apd = [], [], []
    for b in range(pred.shape[0]):
        frames = np.flatnonzero(mask[b])
        errors = [frame_errors(p, target[b], frames, distance) for p in pred[b]]
        ade.append(min(e.mean() for e in errors))
        fde.append(min(e[-1] for e in errors))
        pairs = [
            frame_errors(pred[b, i], pred[b, j], frames, distance).mean()
            if distance == "joint"
            else np.linalg.norm((pred[b, i, frames] - pred[b, j, frames]).ravel())
            for i, j in itertools.permutations(range(pred.shape[1]), 2)
        ]
        apd.append(np.mean(pairs))
    return np.mean(ade), np.mean(fde), np.mean(apd)


@pytest.mark.parametrize("distance", ["joint", "pose"])
def test_forecast_metrics_match_the_definitions(distance):
    rng = np.random.default_rng(0)
    b, n, t, j = 5, 4, 9, 24
    target = rng.normal(size=(b, t, j, 3))
    pred = target[:, None] + rng.normal(scale=0.3, size=(b, n, t, j, 3))
    lengths = np.array([9, 7, 5, 9, 6])
    mask = np.arange(t)[None] < lengths[:, None]
    mask[:, :3] = False  # 3 observed frames are not scored
    metric = ForecastMetrics(distance=distance)
    for part in (slice(0, 2), slice(2, 5)):
        metric.update(
            torch.from_numpy(pred[part]).float(),
            torch.from_numpy(target[part]).float(),
            torch.from_numpy(mask[part]),
        )
    out = metric.compute()
    ref = reference(
        pred.astype(np.float32).astype(np.float64),
        target.astype(np.float32).astype(np.float64),
        mask,
        distance,
    )
    for key, value in zip(("ade", "fde", "apd"), ref, strict=True):
        assert float(out[key]) == pytest.approx(value, rel=1e-9), key


def test_a_perfect_sample_among_n_gives_zero_error_and_one_sample_no_apd():
    target = torch.randn(2, 6, 24, 3)
    pred = torch.stack([target + 1.0, target, target - 2.0], 1)
    metric = ForecastMetrics()
    metric.update(pred, target, torch.ones(2, 6, dtype=torch.bool))
    out = metric.compute()
    assert float(out["ade"]) == 0 and float(out["fde"]) == 0 and float(out["apd"]) > 0
    single = ForecastMetrics()
    single.update(pred[:, :1], target, torch.ones(2, 6, dtype=torch.bool))
    assert float(single.compute()["ade"]) == pytest.approx(np.sqrt(3.0), rel=1e-6)
    assert torch.isnan(single.compute()["apd"])


@pytest.mark.filterwarnings("ignore:The ``compute`` method")
def test_bad_forecast_input():
    metric = ForecastMetrics()
    with pytest.raises(ValueError, match=r"\(B, N, T, J, 3\)"):
        metric.update(torch.zeros(2, 3, 4, 24, 3), torch.zeros(2, 5, 24, 3), torch.ones(2, 5))
    with pytest.raises(ValueError, match="at least one frame"):
        metric.update(torch.zeros(2, 3, 4, 24, 3), torch.zeros(2, 4, 24, 3), torch.zeros(2, 4))
    with pytest.raises(ValueError, match="distance"):
        ForecastMetrics(distance="l1")
    with pytest.raises(ValueError, match="no forecasts"):
        ForecastMetrics().compute()
