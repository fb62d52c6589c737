"""Small motion sets, clips and evaluators for the evaluation tests (no dataset needed)."""

from __future__ import annotations

from pathlib import Path

import lightning as L
import numpy as np
import torch

from posegpt.data.batch import MotionBatch
from posegpt.data.clips import Clip
from posegpt.data.datamodule import MotionDataset
from posegpt.evaluation.motion_set import MotionSet
from posegpt.metrics.generated import GeneratedMotionScore
from posegpt.models.classifier import ActionClassifier
from posegpt.models.evaluator import MotionEvaluator


def tiny_evaluator(num_classes: int = 4, seed: int = 0) -> MotionEvaluator:
    """A randomly initialised GRU evaluator, deterministic (zeros start state)."""
    torch.manual_seed(seed)
    return MotionEvaluator(ActionClassifier(num_classes=num_classes, hidden_init="zeros"))


def count_scored_motions(score: GeneratedMotionScore) -> list[tuple[int, int]]:
    """A list that each later ``score.compute()`` appends its (real, generated) motion
    counts to."""
    counts = []
    compute = score.compute

    def counting_compute() -> dict[str, torch.Tensor]:
        counts.append((int(score.fid.real_count), int(score.fid.gen_count)))
        return compute()

    score.compute = counting_compute
    return counts


def motion_set(num: int = 60, frames: int = 20, num_classes: int = 4, seed: int = 0) -> MotionSet:
    """Joint trajectories whose shape depends on the class, with per-motion noise and lengths."""
    g = torch.Generator().manual_seed(seed)
    action = torch.arange(num) % num_classes
    t = torch.linspace(0, 1, frames)[None, :, None, None]
    template = torch.randn(num_classes, 1, 24, 3, generator=g)
    joints = template[action] * torch.sin(6 * t + action[:, None, None, None]) + 0.1 * torch.randn(
        num, frames, 24, 3, generator=g
    )
    length = torch.randint(frames // 2, frames + 1, (num,), generator=g)
    return MotionSet(joints, action, length, fps=20.0)


def clip_dataset(
    lengths: list[int], seq_len: int, num_classes: int = 3, seed: int = 0
) -> MotionDataset:
    """A MotionDataset of smooth random SMPL clips with the given frame counts."""
    rng = np.random.default_rng(seed)
    clips = []
    for i, n in enumerate(lengths):
        t = np.linspace(0, 1, n)[:, None]
        poses = 0.3 * np.sin(6 * t + rng.uniform(0, 6, size=72)) * rng.uniform(0.2, 1, size=72)
        trans = np.concatenate([t * rng.uniform(-1, 1), 0.9 + 0 * t, t * rng.uniform(-1, 1)], 1)
        clips.append(
            Clip(
                f"clip{i}",
                poses.astype(np.float32),
                trans.astype(np.float32),
                i % num_classes,
                20.0,
            )
        )
    return MotionDataset(clips, seq_len)


class StillForecaster:
    """Holds the last observed pose: N identical continuations. Records its calls."""

    def __init__(self) -> None:
        self.calls = []

    def __call__(
        self, observed: MotionBatch, length: torch.Tensor, num_samples: int, seed: int
    ) -> torch.Tensor:
        self.calls.append((observed.num_frames, length.clone(), num_samples, seed))
        joints = observed.joints()
        held = joints[:, -1:].expand(-1, int(length.max()) - joints.shape[1], -1, -1)
        return torch.cat([joints, held], 1)[:, None].expand(-1, num_samples, -1, -1, -1)


class NoiseStage(L.LightningModule):
    """A stand-in for a generating stage (the prior): class-shaped noise (``temperature``
    its scale) for generation, the last observed pose held for forecasting. Implements the
    protocol's seams."""

    def __init__(self, num_classes: int = 12) -> None:
        super().__init__()
        self.save_hyperparameters()
        self.templates = torch.nn.Parameter(
            torch.randn(num_classes, 1, 24, 3, generator=torch.Generator().manual_seed(0))
        )

    def motion_generator(self, sampling):
        scale = sampling.temperature

        def generate(action: torch.Tensor, length: torch.Tensor, seed: int) -> torch.Tensor:
            g = torch.Generator().manual_seed(seed)
            noise = torch.randn(len(action), int(length.max()), 24, 3, generator=g)
            return self.templates.detach()[action] + scale * noise

        return generate

    def forecaster(self, sampling):
        return StillForecaster()


def write_stage_checkpoint(path: Path, module: L.LightningModule, config: dict) -> Path:
    """A checkpoint as train.py writes it: Lightning's keys plus the stored run config."""
    torch.save(
        {
            "state_dict": module.state_dict(),
            "hyper_parameters": dict(module.hparams),
            "pytorch-lightning_version": L.__version__,
            "posegpt_config": config,
        },
        path,
    )
    return path
