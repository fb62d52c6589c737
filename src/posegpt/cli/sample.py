"""The body of ``python sample.py``: write motions as ``samples.npz`` plus renderings."""

from __future__ import annotations

import logging
from pathlib import Path

import lightning as L
import numpy as np
import torch
from omegaconf import DictConfig

from posegpt.body.rotations import rot6d_to_axis_angle
from posegpt.data.batch import collate_motion
from posegpt.data.datamodule import MotionDataModule
from posegpt.errors import CheckpointError, ConfigError, report_user_errors
from posegpt.export.npz import write_samples
from posegpt.utils.checkpoints import build_datamodule, load_stage
from posegpt.utils.config import to_primitive
from posegpt.viz.skeleton import render_animation

log = logging.getLogger(__name__)


def resolve_action(action: str | int | None, class_names: list[str]) -> int | None:
    """A class id from a name or an id; None stays None. Unknown values name the choices."""
    if action is None:
        return None
    if isinstance(action, int) or (isinstance(action, str) and action.isdigit()):
        idx = int(action)
        if not 0 <= idx < len(class_names):
            raise ConfigError(f"action={action}: ids are 0..{len(class_names) - 1}")
        return idx
    if action not in class_names:
        raise ConfigError(f"action={action!r}: unknown; actions: {', '.join(class_names)}")
    return class_names.index(action)


def reference_motions(
    datamodule: MotionDataModule, split: str, num: int, action: int | None, seed: int
):
    """``num`` clips of ``split`` (of one action if given), drawn with ``seed``, as a batch."""
    dataset = datamodule.dataset(split)
    labels = dataset.labels()
    pool = [
        i
        for i, label in enumerate(labels)
        if action is None or (np.asarray(label)[action] > 0 if np.ndim(label) else label == action)
    ]
    if not pool:
        raise ConfigError(
            f"no clips of action {datamodule.class_names[action]!r} in the {split} split"
        )
    rng = np.random.default_rng(seed)
    chosen = rng.choice(pool, size=num, replace=num > len(pool))
    return collate_motion([dataset[int(i)] for i in chosen])


@report_user_errors
def sample(cfg: DictConfig) -> Path:
    """Write ``cfg.num_samples`` motions to ``cfg.out``; returns the samples.npz path."""
    L.seed_everything(cfg.seed)
    if cfg.num_samples < 1:
        raise ConfigError(f"num_samples must be at least 1, got {cfg.num_samples}")
    if cfg.render not in ("gif", "mp4", "none"):
        raise ConfigError(f"render must be gif, mp4 or none; got {cfg.render!r}")
    if cfg.get("ckpt"):
        module, _ = load_stage(cfg.ckpt)
        raise CheckpointError(
            f"ckpt={cfg.ckpt}: a {type(module).__name__} checkpoint cannot generate motion"
        )
    datamodule = build_datamodule(to_primitive(cfg.data))
    if not datamodule.has_rotations:
        raise ConfigError(
            f"{type(datamodule).__name__}: this data has joint positions only, and samples.npz "
            f"holds SMPL poses: {datamodule.joints_only_hint()}"
        )
    datamodule.prepare_data()
    action = resolve_action(cfg.action, datamodule.class_names)
    batch = reference_motions(datamodule, cfg.split, cfg.num_samples, action, cfg.seed)
    with torch.no_grad():
        joints = batch.joints()
    out = Path(cfg.out)
    path = write_samples(
        out / "samples.npz",
        joints=joints.numpy(),
        poses=rot6d_to_axis_angle(batch.rot6d)
        .reshape(batch.batch_size, batch.num_frames, 72)
        .numpy(),
        trans=batch.trans.numpy(),
        action=batch.action.numpy(),
        length=batch.length.numpy(),
        fps=batch.fps,
        class_names=datamodule.class_names,
    )
    if cfg.render != "none":
        for i in range(batch.batch_size):
            label = batch.action[i]
            name = datamodule.class_names[int(label.argmax() if label.ndim else label)]
            n = int(batch.length[i])
            render_animation(
                joints[i, :n].numpy(),
                out / f"sample_{i:03d}_{name}.{cfg.render}",
                batch.fps,
                title=name,
            )
    log.info("wrote %d motions to %s", batch.batch_size, path)
    return path
