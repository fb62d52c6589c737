"""What every stage shares: the optimizer as config data, and testing on named classes.

:class:`Stage` builds its optimizer and schedule once, from ``stage.module.optim`` (see
:class:`~posegpt.utils.optim.OptimSettings`), with the fused-Adam gradient clipping of
:class:`~posegpt.utils.optim.FusedClipping`. A stage's test step (``trainer.test``) keeps
its full results in :attr:`Stage.test_results` besides logging their scalars: eval.py
reports those of a checkpoint; :class:`EvalSplit` gives it batches of any split with
their class names.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import lightning as L
import torch

from posegpt.errors import ConfigError
from posegpt.utils.optim import FusedClipping, OptimSettings, adam_with_schedule, parameter_groups


class Stage(FusedClipping, L.LightningModule):
    """A LightningModule whose optimizer and schedule are config data.

    Args:
        optim: ``stage.module.optim`` (lr, betas, weight_decay, warmup_steps, schedule);
            None: the defaults of :class:`~posegpt.utils.optim.OptimSettings`, as for a
            checkpoint saved before the node existed (it loads for evaluation and
            sampling; its old top-level optimizer keys are not arguments any more).
    """

    def __init__(self, optim: Mapping[str, Any] | None = None) -> None:
        super().__init__()
        self.optim_settings = OptimSettings.from_config(optim)
        # the full results of the last trainer.test (set by a stage's test epoch end)
        self.test_results: dict[str, Any] | None = None

    def trained_module(self) -> torch.nn.Module:
        """The module whose parameters the optimizer trains: the whole stage."""
        return self

    def configure_optimizers(self) -> dict:
        s = self.optim_settings
        return adam_with_schedule(
            parameter_groups(self.trained_module(), s.weight_decay),
            self._trainer,
            lr=s.lr,
            betas=s.betas,
            weight_decay=s.weight_decay,
            warmup_steps=s.warmup_steps,
            schedule=s.schedule,
        )

    def check_data(self, datamodule: Any, trained: dict[str, Any], what: str) -> None:
        """Refuse data this stage (trained on the data config ``trained``; ``what`` names
        the checkpoint) cannot be tested on; any data by default."""

    def report(
        self, results: dict[str, Any], class_names: Sequence[str], split: str
    ) -> tuple[str, dict[str, float]]:
        """metrics.md and the logged scalars of :attr:`test_results` on ``split``."""
        raise NotImplementedError(f"{type(self).__name__} has no test report")

    def data_class_names(self) -> list[str]:
        """The class names of the trainer's datamodule (a per-class score names them): the
        names of its target's labels (``data.target=style``: the styles)."""
        datamodule = self.trainer.datamodule
        names = getattr(datamodule, "label_names", getattr(datamodule, "class_names", None))
        if names is None:
            raise ConfigError(
                f"{type(self).__name__}: scoring needs a datamodule with class_names (a "
                "MotionDataModule, or a EvalSplit) to report the score per class"
            )
        return list(names)


class EvalSplit(L.LightningDataModule):
    """Batches to test a stage on (``trainer.test(stage, datamodule=EvalSplit(...))``), with
    the class names their labels index: eval.py scores any split of a dataset this way."""

    def __init__(self, batches: Iterable, class_names: Sequence[str]) -> None:
        super().__init__()
        self.batches = batches
        self.class_names = list(class_names)

    def test_dataloader(self) -> Iterable:
        return self.batches


def run_test_step(
    module: Stage, batches: Iterable, class_names: Sequence[str], device: torch.device
) -> dict[str, Any]:
    """The stage's own test step (``trainer.test``, as ``train.py test=true`` runs it) over
    ``batches`` of clips of ``class_names``, on ``device``: its full results
    (:attr:`Stage.test_results`)."""
    trainer = L.Trainer(
        accelerator="gpu" if device.type == "cuda" else "cpu",
        devices=1,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
    )
    trainer.test(module, datamodule=EvalSplit(batches, class_names), verbose=False)
    return dict(module.test_results)
