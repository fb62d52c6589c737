"""Diversity and multimodality: seeded pair draws, their estimands, absent classes."""

import numpy as np
import pytest
import torch
from scipy.spatial.distance import cdist

from posegpt.metrics.diversity import Diversity, Multimodality, expand_multi_label


def _set(seed: int, n: int = 120, dim: int = 6, num_classes: int = 4):
    rng = np.random.default_rng(seed)
    labels = rng.integers(0, num_classes, size=n)
    features = rng.normal(size=(n, dim)) + labels[:, None] * 0.7  # classes apart
    return torch.from_numpy(features), torch.from_numpy(labels)


def test_diversity_is_the_mean_distance_of_the_seeded_pairs():
    features, _ = _set(0)
    metric = Diversity(num_pairs=200, seed=7)
    for chunk in features.split(50):
        metric.update(chunk)
    g = torch.Generator().manual_seed(7)  # the documented draws: S_d firsts, then S_d seconds
    first, second = (
        torch.randint(0, 120, (200,), generator=g),
        torch.randint(0, 120, (200,), generator=g),
    )
    x = features.numpy()
    reference = np.linalg.norm(x[first.numpy()] - x[second.numpy()], axis=1).mean()
    assert float(metric.compute()) == pytest.approx(reference, rel=1e-12)
    assert float(metric.compute()) == float(metric.compute())  # draws restart from the seed
    other = Diversity(num_pairs=200, seed=8)
    other.update(features)
    assert float(other.compute()) != float(metric.compute())


def test_diversity_estimand_is_the_mean_over_all_pairs_with_replacement():
    features, _ = _set(1)
    x = features.numpy()
    estimand = cdist(x, x).mean()  # uniform pairs with replacement, i == j included
    metric = Diversity(num_pairs=200_000, seed=0)
    metric.update(features)
    assert float(metric.compute()) == pytest.approx(estimand, rel=0.01)


def test_multimodality_estimand_and_absent_classes_left_out():
    features, labels = _set(2, num_classes=6)
    labels[labels == 4] = 0  # class 4 absent
    keep = torch.ones_like(labels, dtype=torch.bool)
    singles = (labels == 5).nonzero()[1:, 0]
    keep[singles] = False  # class 5 has one sample: its only pair is itself
    features, labels = features[keep], labels[keep]
    x, y = features.numpy(), labels.numpy()
    present = [c for c in range(6) if (y == c).sum() >= 2]
    assert present == [0, 1, 2, 3]
    per_class = [cdist(x[y == c], x[y == c]).mean() for c in present]
    metric = Multimodality(num_classes=6, pairs_per_class=100_000, seed=0)
    metric.update(features, labels)
    value = float(metric.compute())
    assert metric.classes_scored == 4
    assert value == pytest.approx(np.mean(per_class), rel=0.01)
    # what dividing by every class would give: well below the estimand
    assert value * 4 / 6 < 0.8 * np.mean(per_class)


def test_multimodality_is_the_mean_of_the_seeded_within_class_pairs():
    features, labels = _set(3)
    metric = Multimodality(num_classes=4, pairs_per_class=20, seed=5)
    metric.update(features, labels)
    g = torch.Generator().manual_seed(5)
    distances = []
    for c in range(4):
        members = (labels == c).nonzero(as_tuple=True)[0]
        first = members[torch.randint(0, len(members), (20,), generator=g)]
        second = members[torch.randint(0, len(members), (20,), generator=g)]
        distances.append((features[first] - features[second]).norm(dim=-1))
    assert float(metric.compute()) == pytest.approx(float(torch.cat(distances).mean()), rel=1e-12)


def test_index_makes_the_value_independent_of_update_order():
    features, labels = _set(4)
    index = torch.arange(120)
    whole = Multimodality(num_classes=4, seed=1)
    whole.update(features, labels, index)
    shuffled = Multimodality(num_classes=4, seed=1)
    perm = torch.randperm(120, generator=torch.Generator().manual_seed(0))
    for part in perm.split(37):
        shuffled.update(features[part], labels[part], index[part])
    assert float(shuffled.compute()) == float(whole.compute())
    div_a, div_b = Diversity(seed=2), Diversity(seed=2)
    div_a.update(features, index=index)
    div_b.update(features[perm], index=index[perm])
    assert float(div_a.compute()) == float(div_b.compute())


def test_multi_hot_labels_duplicate_samples_once_per_label():
    features = torch.arange(6.0).view(3, 2)
    labels = torch.tensor([[1.0, 0, 1], [0, 1, 0], [1, 1, 0]])
    feats, classes, index = expand_multi_label(features, labels, torch.tensor([10, 11, 12]))
    assert classes.tolist() == [0, 2, 1, 0, 1]
    assert index.tolist() == [10, 10, 11, 12, 12]
    assert torch.equal(feats[1], features[0])


def test_bad_input_and_too_few_samples():
    diversity = Diversity()
    diversity.update(torch.zeros(1, 3))
    assert torch.isnan(diversity.compute())  # undefined, not 0
    multimodality = Multimodality(num_classes=3)
    multimodality.update(torch.zeros(2, 3), torch.tensor([0, 1]))
    assert torch.isnan(multimodality.compute()) and multimodality.classes_scored == 0
    with pytest.raises(ValueError, match=r"labels must be in 0\.\.2"):
        Multimodality(num_classes=3).update(torch.zeros(2, 3), torch.tensor([0, 3]))
    with pytest.raises(ValueError, match="multi-hot"):
        Multimodality(num_classes=3).update(torch.zeros(2, 3), torch.zeros(2, 3))


def test_multi_hot_diversity_is_over_motions_multimodality_over_labels():
    """A motion with three labels counts once for diversity (expanded, it would weigh three
    times and its copies pair at distance zero), once per label for multimodality."""
    from posegpt.evaluation.protocol import ProtocolSettings, score_set

    # m0 at the origin with labels {0, 1, 2}; m1 at distance 5 (label 0); m2 at 10 (label 1)
    features = torch.tensor([[0.0, 0.0], [3.0, 4.0], [6.0, 8.0]])
    action = torch.tensor([[1.0, 1.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    pairs = 200_000
    settings = ProtocolSettings(diversity_pairs=pairs, multimodality_pairs=pairs)
    scores = score_set(features, torch.randn(3, 3), action, features, settings, seed=0)
    # hand count over the 9 ordered pairs of motions: 2 * (5 + 10 + 5) / 9 (expanded: 100 / 25)
    assert scores["diversity"] == pytest.approx(40 / 9, abs=0.03)
    # class 0: {m0, m1} -> 2 * 5 / 4; class 1: {m0, m2} -> 2 * 10 / 4; class 2: m0 alone
    assert scores["multimodality"] == pytest.approx((2.5 + 5.0) / 2, abs=0.03)
    assert scores["multimodality_classes"] == 2
