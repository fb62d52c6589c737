"""Frechet distance between the evaluator features of real and generated motions (FID).

FID = ||mu_r - mu_g||^2 + Tr(S_r + S_g - 2 (S_r S_g)^(1/2)) with unbiased (N - 1)
covariances. The metric keeps float64 sums and sums of outer products, so it is
correct under DDP (states are summed over ranks) and needs no feature lists.
"""

from __future__ import annotations

from typing import Any

import torch
from torchmetrics import Metric


def trace_sqrt_product(cov_a: torch.Tensor, cov_b: torch.Tensor) -> torch.Tensor:
    """Tr((A B)^(1/2)) for symmetric positive semi-definite A, B, computed stably.

    A B is similar to A^(1/2) B A^(1/2), which is symmetric PSD: its eigenvalues (clamped
    at 0 against round-off) are those of A B, and their square roots sum to the trace.
    Two symmetric eigendecompositions replace a general matrix square root, so there is
    no complex part to discard even when the covariances are singular (fewer samples than
    features).
    """
    eigval, eigvec = torch.linalg.eigh(cov_a)
    sqrt_a = (eigvec * eigval.clamp(min=0).sqrt()) @ eigvec.T
    middle = sqrt_a @ cov_b @ sqrt_a
    middle = (middle + middle.T) / 2
    return torch.linalg.eigvalsh(middle).clamp(min=0).sqrt().sum()


def frechet_distance(
    mu_a: torch.Tensor, cov_a: torch.Tensor, mu_b: torch.Tensor, cov_b: torch.Tensor
) -> torch.Tensor:
    """Frechet distance between the Gaussians (mu_a, cov_a) and (mu_b, cov_b), in float64.

    Clamped at 0: a distance, which round-off can push a hair below 0 for (near) equal
    singular covariances."""
    mu_a, cov_a, mu_b, cov_b = (x.double() for x in (mu_a, cov_a, mu_b, cov_b))
    diff = mu_a - mu_b
    value = (
        diff @ diff + torch.trace(cov_a) + torch.trace(cov_b) - 2 * trace_sqrt_product(cov_a, cov_b)
    )
    return value.clamp(min=0)


class FrechetDistance(Metric):
    """FID on precomputed evaluator features (B, num_features).

    ``update(features, real=True)`` adds real features, ``real=False`` generated ones.
    ``reset_real_features=False`` keeps the real statistics across :meth:`reset`, so a
    training loop computes them once and scores each new generated set against them.
    Both sets need at least two samples (summed over ranks).
    """

    full_state_update = False
    higher_is_better = False
    is_differentiable = False

    def __init__(self, num_features: int, reset_real_features: bool = True, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.num_features = num_features
        self.reset_real_features = reset_real_features
        for side in ("real", "gen"):
            self.add_state(
                f"{side}_sum", torch.zeros(num_features, dtype=torch.float64), dist_reduce_fx="sum"
            )
            self.add_state(
                f"{side}_outer",
                torch.zeros(num_features, num_features, dtype=torch.float64),
                dist_reduce_fx="sum",
            )
            self.add_state(f"{side}_count", torch.tensor(0, dtype=torch.long), dist_reduce_fx="sum")

    def update(self, features: torch.Tensor, real: bool) -> None:
        if features.ndim != 2 or features.shape[1] != self.num_features:
            raise ValueError(
                f"FrechetDistance: features must be (B, {self.num_features}), got {tuple(features.shape)}"
            )
        x = features.detach().double()
        side = "real" if real else "gen"
        setattr(self, f"{side}_sum", getattr(self, f"{side}_sum") + x.sum(0))
        setattr(self, f"{side}_outer", getattr(self, f"{side}_outer") + x.T @ x)
        setattr(self, f"{side}_count", getattr(self, f"{side}_count") + x.shape[0])

    def _moments(self, side: str) -> tuple[torch.Tensor, torch.Tensor]:
        n = int(getattr(self, f"{side}_count"))
        if n < 2:
            name = "real" if side == "real" else "generated"
            raise ValueError(f"FrechetDistance: needs at least 2 {name} samples, got {n}")
        mu = getattr(self, f"{side}_sum") / n
        cov = (getattr(self, f"{side}_outer") - n * torch.outer(mu, mu)) / (n - 1)
        return mu, (cov + cov.T) / 2

    def compute(self) -> torch.Tensor:
        return frechet_distance(*self._moments("real"), *self._moments("gen"))

    def reset(self, real: bool | None = None) -> None:
        """Drop the generated statistics, and the real ones when ``real`` is true (None:
        as ``reset_real_features`` says)."""
        if self.reset_real_features if real is None else real:
            super().reset()
            return
        kept = {k: getattr(self, k).clone() for k in ("real_sum", "real_outer", "real_count")}
        super().reset()
        for key, value in kept.items():
            setattr(self, key, value)
