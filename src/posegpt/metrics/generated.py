"""FID and accuracy of generated motions during training, with a frozen evaluator.

For a stage that generates a small set every few validation epochs (the prior)::

    # __init__ (evaluator: a MotionEvaluator, or its config dict with _target_)
    self.generated_score = GeneratedMotionScore(evaluator, multi_label=multi_label)
    # validation_step
    if not self.generated_score.real_complete:       # every batch's real clips, once
        self.generated_score.update(batch.joints(), batch.length, real=True)
    self.generated_score.update(joints, batch.length, batch.action)    # generated
    # on_validation_epoch_end
    self.log_dict({f"val/{k}": v for k, v in self.generated_score.compute().items()})
    self.generated_score.reset()                      # val/fid, val/accuracy_generated

The real set is every scored batch's clips, added during the first scoring epoch and
kept across resets (they do not change); :attr:`~GeneratedMotionScore.real_complete` turns
true at the reset that ends that epoch, not after its first batch.

The evaluator stays frozen in eval mode and out of the stage's checkpoints (it is held
outside the module tree and follows the inputs' device); the metric states are sums, so
the values are correct under DDP (each rank adds its share of real and generated motions).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from hydra.utils import instantiate
from torch import nn

from posegpt.metrics.classification import label_accuracy
from posegpt.metrics.fid import FrechetDistance
from posegpt.models.evaluator import MotionEvaluator


class GeneratedMotionScore(nn.Module):
    """FID of generated against real evaluator features, and the accuracy of the
    evaluator's predictions against the labels the motions were generated for.

    Args:
        evaluator: the evaluator, or a config dict that instantiates one (so a stage can
            keep it in its hyperparameters).
        multi_label: labels are multi-hot (accuracy is then top-1-in-labels).
        keep_real: keep the real features across :meth:`reset` (they do not change
            between epochs); ``reset(real=True)`` drops them too.
        pad_short: read the evaluator at the end of the padded motions (as the protocol
            does) rather than at each motion's own length.
    """

    def __init__(
        self,
        evaluator: MotionEvaluator | Mapping[str, Any],
        multi_label: bool = False,
        keep_real: bool = True,
        pad_short: bool = True,
    ) -> None:
        super().__init__()
        if isinstance(evaluator, Mapping):
            evaluator = instantiate(dict(evaluator))
        if not isinstance(evaluator, MotionEvaluator):
            raise TypeError(f"evaluator must be a MotionEvaluator, got {type(evaluator).__name__}")
        # Held outside the module tree: Lightning neither counts it as a module left in eval
        # mode nor converts its precision, and no state dict sees it; it follows the inputs'
        # device instead.
        self.__dict__["_evaluator"] = evaluator
        self.pad_short = pad_short
        self.fid = FrechetDistance(evaluator.feature_dim, reset_real_features=not keep_real)
        self.accuracy = label_accuracy(evaluator.num_classes, multi_label)
        self._real_complete = False

    @property
    def evaluator(self) -> MotionEvaluator:
        return self._evaluator

    @property
    def real_complete(self) -> bool:
        """Whether this process's real set is complete: real motions were added and a
        :meth:`reset` that keeps them has passed since (the end of the epoch that added
        them). Until then, every batch adds its real clips."""
        return self._real_complete

    def update(
        self,
        joints: torch.Tensor,
        length: torch.Tensor,
        action: torch.Tensor | None = None,
        real: bool = False,
    ) -> None:
        """Add motions (B, T, 24, 3) with lengths (B,): real ones, or generated ones with
        the labels (B,) or (B, C) they were generated for."""
        if not real and action is None:
            raise ValueError("GeneratedMotionScore: generated motions need their labels")
        if self.pad_short:
            length = torch.full_like(length, joints.shape[1])
        out = self._evaluator.to(joints.device)(joints, length)
        self.fid.update(out.features, real=real)
        if not real:
            self.accuracy.update(out.logits, action.to(out.logits.device))

    def compute(self) -> dict[str, torch.Tensor]:
        """``{"fid", "accuracy_generated"}``, reduced over ranks."""
        return {"fid": self.fid.compute().float(), "accuracy_generated": self.accuracy.compute()}

    def reset(self, real: bool = False) -> None:
        """Drop the generated motions (and the real ones with ``real=True`` or ``keep_real=False``)."""
        drop_real = real or self.fid.reset_real_features
        self._real_complete = not drop_real and int(self.fid.real_count) > 0
        self.fid.reset(real=True if real else None)
        self.accuracy.reset()
