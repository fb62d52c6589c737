"""Accuracy (torchmetrics' micro accuracy, top-1-in-labels) and mean average precision."""

import numpy as np
import pytest
import torch

from posegpt.metrics.classification import MeanAveragePrecision, TopOneInLabels, label_accuracy


def numpy_average_precision(scores: np.ndarray, positive: np.ndarray) -> float:
    """Mean of the precision at the rank of each positive (scores without ties)."""
    order = np.argsort(-scores)
    hits = positive[order].astype(float)
    precision = np.cumsum(hits) / np.arange(1, len(hits) + 1)
    return float((precision * hits).sum() / hits.sum())


def test_accuracy_is_the_fraction_predicted_as_their_label():
    rng = np.random.default_rng(0)
    logits = rng.normal(size=(300, 12))
    labels = rng.integers(0, 12, size=300)
    logits[np.arange(150), labels[:150]] += 5  # half made right
    metric = label_accuracy(12, multi_label=False)
    for part in np.array_split(np.arange(300), 4):
        metric.update(torch.from_numpy(logits[part]), torch.from_numpy(labels[part]))
    assert float(metric.compute()) == pytest.approx((logits.argmax(1) == labels).mean(), abs=1e-7)
    assert isinstance(label_accuracy(12, multi_label=True), TopOneInLabels)


def test_top_one_in_labels_counts_any_true_label():
    metric = TopOneInLabels()
    logits = torch.tensor([[3.0, 1, 0], [0, 1, 3], [1, 3, 0]])
    target = torch.tensor([[1, 0, 1], [1, 1, 0], [0, 1, 1]])
    metric.update(logits, target)
    assert float(metric.compute()) == pytest.approx(2 / 3)


def test_mean_average_precision_leaves_absent_classes_out():
    rng = np.random.default_rng(1)
    scores = rng.normal(size=(80, 5))
    target = (rng.random(size=(80, 5)) < 0.3).astype(np.int64)
    target[:, 3] = 0  # nobody has class 3
    scores[target > 0] += 1.0
    metric = MeanAveragePrecision(num_labels=5)
    metric.update(torch.from_numpy(scores).float(), torch.from_numpy(target))
    present = [c for c in range(5) if target[:, c].any()]
    reference = np.mean([numpy_average_precision(scores[:, c], target[:, c]) for c in present])
    assert float(metric.compute()) == pytest.approx(reference, rel=1e-5)
    assert metric.classes_scored == 4


def test_classifier_scoring_counts_multi_label_hits_with_the_shared_metric():
    from posegpt.data.batch import MotionBatch
    from posegpt.stages.base import run_test_step
    from posegpt.stages.classifier import ClassifierStage

    torch.manual_seed(0)
    net = {"_target_": "posegpt.models.classifier.ActionClassifier", "hidden_init": "zeros"}
    stage = ClassifierStage(net, num_classes=3, multi_label=True).eval()
    b, t = 6, 8
    rot6d = torch.zeros(b, t, 24, 6)
    rot6d[..., 0] = rot6d[..., 3] = 1
    action = torch.tensor([[1.0, 0, 1], [0, 1, 0], [1, 1, 0], [0, 0, 1], [1, 0, 0], [0, 1, 1]])
    batch = MotionBatch(
        rot6d,
        torch.randn(b, t, 3),
        torch.ones(b, t, dtype=torch.bool),
        action,
        torch.full((b,), t),
        torch.arange(b),
        20.0,
    )
    loader = torch.utils.data.DataLoader([batch], batch_size=None)
    results = run_test_step(stage, loader, ["a", "b", "c"], torch.device("cpu"))
    with torch.no_grad():
        top = stage(batch).argmax(-1)
    assert results["accuracy"] == pytest.approx(float(action[torch.arange(b), top].mean()))
    assert 0 <= results["map"] <= 1 and results["num_clips"] == 6
    assert np.array(results["confusion"]).sum() == 6
