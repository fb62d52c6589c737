"""FrechetDistance against scipy.linalg.sqrtm on random features."""

import numpy as np
import pytest
import scipy.linalg
import torch

from posegpt.metrics.fid import FrechetDistance, frechet_distance, trace_sqrt_product


def scipy_fid(real: np.ndarray, gen: np.ndarray) -> float:
    """The textbook formula: means, unbiased covariances, scipy's matrix square root."""
    mu_r, mu_g = real.mean(0), gen.mean(0)
    cov_r, cov_g = np.cov(real, rowvar=False), np.cov(gen, rowvar=False)
    covmean = scipy.linalg.sqrtm(cov_r @ cov_g).real
    return float(((mu_r - mu_g) ** 2).sum() + np.trace(cov_r + cov_g - 2 * covmean))


def features(rng: np.random.Generator, n: int, dim: int, shift: float) -> np.ndarray:
    mix = rng.normal(size=(dim, dim)) / np.sqrt(dim)
    return np.tanh(rng.normal(size=(n, dim)) @ mix + shift)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fid_matches_scipy_to_1e6_relative(seed):
    rng = np.random.default_rng(seed)
    real = features(rng, 600, 30, 0.0)
    gen = features(rng, 500, 30, 0.3 * seed)
    metric = FrechetDistance(num_features=30)
    for chunk in np.array_split(real, 7):  # batched updates sum to the whole
        metric.update(torch.from_numpy(chunk).float(), real=True)
    metric.update(torch.from_numpy(gen).float(), real=False)
    ours = float(metric.compute())
    reference = scipy_fid(
        real.astype(np.float32).astype(np.float64), gen.astype(np.float32).astype(np.float64)
    )
    assert ours == pytest.approx(reference, rel=1e-6)
    assert metric.compute().dtype == torch.float64


def test_trace_sqrt_is_stable_for_singular_covariances():
    rng = np.random.default_rng(3)
    low = rng.normal(size=(10, 30))  # rank 9 covariance in 30 dimensions
    cov = torch.from_numpy(np.cov(low, rowvar=False))
    value = trace_sqrt_product(cov, cov)
    assert torch.isfinite(value)
    assert float(value) == pytest.approx(float(torch.trace(cov)), rel=1e-6)  # Tr((C C)^1/2) = Tr C
    # round-off of the 21 zero eigenvalues enters as its square root: ~1e-8 of the trace,
    # on either side of 0 (clamped)
    zero = frechet_distance(cov.new_zeros(30), cov, cov.new_zeros(30), cov)
    assert 0 <= float(zero) < 1e-6 * float(torch.trace(cov))


def test_identical_sets_give_zero_and_real_features_can_be_kept():
    rng = np.random.default_rng(4)
    x = torch.from_numpy(features(rng, 200, 8, 0.1))
    y = torch.from_numpy(features(rng, 200, 8, 0.5))
    metric = FrechetDistance(num_features=8, reset_real_features=False)
    metric.update(x, real=True)
    metric.update(x, real=False)
    assert float(metric.compute()) == pytest.approx(0.0, abs=1e-10)
    metric.reset()  # keeps the real statistics, drops the generated ones
    metric.update(y, real=False)
    assert float(metric.compute()) == pytest.approx(scipy_fid(x.numpy(), y.numpy()), rel=1e-6)


def test_bad_input_is_refused():
    metric = FrechetDistance(num_features=4)
    with pytest.raises(ValueError, match=r"\(B, 4\)"):
        metric.update(torch.zeros(3, 5), real=True)
    metric.update(torch.randn(5, 4), real=True)
    metric.update(torch.randn(1, 4), real=False)
    with pytest.raises(ValueError, match="at least 2 generated samples, got 1"):
        metric.compute()
