"""Diversity and multimodality of a set of motions, on evaluator features.

- Diversity: ``num_pairs`` (S_d = 200) pairs drawn uniformly with replacement over all
  features; the mean Euclidean distance of the pairs. It is defined over motions: one
  feature per motion, whatever its labels (with multi-hot labels expanded, a motion with
  three labels would weigh three times and its copies pair at distance zero).
- Multimodality: ``pairs_per_class`` (S_l = 20) pairs per class, both members drawn with
  replacement within the class; the mean distance over all drawn pairs. With multi-hot
  labels a motion belongs to every class it has: :func:`expand_multi_label` repeats it
  once per label, for multimodality only.

Both keep the features as "cat" states: under DDP every rank gathers all of them, puts
them in one order (by the ``index`` given with each feature, when given; otherwise rank
order) and draws the pairs from a generator seeded with ``seed``, so every rank computes
the same value, and the value does not depend on how the samples were split over ranks.
"""

from __future__ import annotations

from typing import Any

import torch
from torchmetrics import Metric
from torchmetrics.utilities import dim_zero_cat


def expand_multi_label(
    features: torch.Tensor, labels: torch.Tensor, index: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
    """Multi-hot labels (B, C): each sample repeated once per label it has, as the
    reference code does for BABEL, for :class:`Multimodality` (not for
    :class:`Diversity`, which is over motions). Returns features (M, D), class ids (M,)
    and the repeated index (M,) (None stays None)."""
    rows, classes = labels.gt(0).nonzero(as_tuple=True)
    return features[rows], classes, None if index is None else index[rows]


def _cat(state: list[torch.Tensor] | torch.Tensor) -> torch.Tensor | None:
    """A "cat" state as one tensor (a list before sync, a tensor after); None when empty."""
    if isinstance(state, list) and not state:
        return None
    out = dim_zero_cat(state)
    return out if out.numel() else None


class _FeatureSet(Metric):
    """Features gathered over ranks, in a rank-independent order."""

    full_state_update = False
    is_differentiable = False

    def __init__(self, num_pairs: int, seed: int, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        if num_pairs < 1:
            raise ValueError(f"{type(self).__name__}: num_pairs must be positive, got {num_pairs}")
        self.num_pairs = num_pairs
        self.seed = seed
        self.add_state("features", [], dist_reduce_fx="cat")
        self.add_state("labels", [], dist_reduce_fx="cat")
        self.add_state("index", [], dist_reduce_fx="cat")

    def _add(
        self, features: torch.Tensor, labels: torch.Tensor | None, index: torch.Tensor | None
    ) -> None:
        if features.ndim != 2:
            raise ValueError(
                f"{type(self).__name__}: features must be (B, D), got {tuple(features.shape)}"
            )
        for name, value in (("labels", labels), ("index", index)):
            if value is not None and value.shape != features.shape[:1]:
                raise ValueError(
                    f"{type(self).__name__}: {name} must be ({features.shape[0]},), got {tuple(value.shape)}"
                )
        self.features.append(features.detach().double())
        if labels is not None:
            self.labels.append(labels.detach().long())
        if index is not None:
            self.index.append(index.detach().long())

    def _gathered(self) -> tuple[torch.Tensor, torch.Tensor | None]:
        """All features (N, D) and labels (N,) on the CPU, in index order (or as added)."""
        features = _cat(self.features)
        if features is None:
            return torch.zeros(0, 0, dtype=torch.float64), None
        labels, index = _cat(self.labels), _cat(self.index)
        if index is not None:
            if index.shape[0] != features.shape[0]:
                raise ValueError(
                    f"{type(self).__name__}: give index with every update or with none"
                )
            order = torch.argsort(index, stable=True)
            features = features[order]
            labels = labels[order] if labels is not None else None
        return features.cpu(), labels.cpu() if labels is not None else None

    def _generator(self) -> torch.Generator:
        return torch.Generator().manual_seed(self.seed)


class Diversity(_FeatureSet):
    """Mean distance of ``num_pairs`` random pairs of features (S_d; 200 in the protocol).

    ``update(features, index=None)``: features (B, D); index (B,) the samples' positions
    in the whole set, which fixes the order the pairs are drawn in under DDP. NaN (not
    defined) for fewer than two samples.
    """

    def __init__(self, num_pairs: int = 200, seed: int = 0, **kwargs: Any) -> None:
        super().__init__(num_pairs, seed, **kwargs)

    def update(self, features: torch.Tensor, index: torch.Tensor | None = None) -> None:
        self._add(features, None, index)

    def compute(self) -> torch.Tensor:
        features, _ = self._gathered()
        n = features.shape[0]
        if n < 2:
            return torch.tensor(float("nan"), dtype=torch.float64)
        g = self._generator()
        first = torch.randint(0, n, (self.num_pairs,), generator=g)
        second = torch.randint(0, n, (self.num_pairs,), generator=g)
        return (features[first] - features[second]).norm(dim=-1).mean()


class Multimodality(_FeatureSet):
    """Mean distance of ``pairs_per_class`` random same-class pairs per class (S_l; 20).

    ``update(features, labels, index=None)``: features (B, D), class ids (B,) (for
    multi-hot labels, expand first with :func:`expand_multi_label`). A class with fewer
    than two samples (absent from the set, or a single sample, whose only pair is itself)
    is left out: the mean is over the ``pairs_per_class`` pairs of each class that has
    two or more samples, not over ``pairs_per_class * num_classes`` (dividing by every
    class, as one reference does, biases the value low); NaN when no class has two.
    :attr:`classes_scored` holds how many classes counted in the last :meth:`compute`.
    """

    def __init__(
        self, num_classes: int, pairs_per_class: int = 20, seed: int = 0, **kwargs: Any
    ) -> None:
        super().__init__(pairs_per_class, seed, **kwargs)
        self.num_classes = num_classes
        self.classes_scored = 0

    def update(
        self, features: torch.Tensor, labels: torch.Tensor, index: torch.Tensor | None = None
    ) -> None:
        if labels.ndim != 1:
            raise ValueError(
                "Multimodality: labels must be class ids (B,); expand multi-hot labels with "
                "expand_multi_label"
            )
        if labels.numel() and (labels.min() < 0 or labels.max() >= self.num_classes):
            raise ValueError(f"Multimodality: labels must be in 0..{self.num_classes - 1}")
        self._add(features, labels, index)

    def compute(self) -> torch.Tensor:
        features, labels = self._gathered()
        g = self._generator()
        distances = []
        for c in range(self.num_classes):
            members = (labels == c).nonzero(as_tuple=True)[0] if labels is not None else []
            if len(members) < 2:
                continue
            first = members[torch.randint(0, len(members), (self.num_pairs,), generator=g)]
            second = members[torch.randint(0, len(members), (self.num_pairs,), generator=g)]
            distances.append((features[first] - features[second]).norm(dim=-1))
        self.classes_scored = len(distances)
        if not distances:
            return torch.tensor(float("nan"), dtype=torch.float64)
        return torch.cat(distances).mean()
