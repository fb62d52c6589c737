"""The body of ``python sample.py``: write motions as ``samples.npz`` plus renderings.

With ``ckpt`` a prior checkpoint, it generates (from scratch, or continuing the first
``observed_frames`` frames of ``observed``); without, it draws reference clips of a split.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import lightning as L
import numpy as np
import torch
from omegaconf import DictConfig, ListConfig

from posegpt.body.kinematics import forward_kinematics_matrix
from posegpt.body.rotations import (
    axis_angle_to_rot6d,
    matrix_to_axis_angle,
    rot6d_to_axis_angle,
    rot6d_to_matrix,
)
from posegpt.body.transforms import resample
from posegpt.data.batch import MotionBatch, collate_motion
from posegpt.data.datamodule import MotionDataModule
from posegpt.errors import CheckpointError, ConfigError, report_user_errors
from posegpt.export.bvh import write_bvh
from posegpt.export.npz import read_motion, write_samples
from posegpt.sampling.logits import check_settings
from posegpt.stages.prior import PriorStage
from posegpt.utils.checkpoints import build_datamodule, load_stage
from posegpt.utils.config import to_primitive
from posegpt.utils.filenames import slug
from posegpt.viz.skeleton import render_animation

log = logging.getLogger(__name__)


@dataclass
class Motions:
    """Motions to write: rotmat (N, T, 24, 3, 3), trans (N, T, 3), action (N,) or (N, C),
    length (N,) valid frames (later frames repeat the last), fps, the label names."""

    rotmat: torch.Tensor
    trans: torch.Tensor
    action: torch.Tensor
    length: torch.Tensor
    fps: float
    class_names: list[str]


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


def resolve_actions(
    action: str | int | list | None, class_names: list[str], multi_label: bool, num: int
) -> torch.Tensor:
    """The conditioning of ``num`` samples: (num,) ids, or (num, C) multi-hot for
    multi-label data. None cycles through every action; a list (multi-label data only)
    sets several labels at once."""
    many = isinstance(action, list | tuple | ListConfig)
    if many and not multi_label:
        raise ConfigError(f"action={list(action)}: this data has one label per clip; give one")
    if action is None:
        ids = torch.arange(num) % len(class_names)
        return torch.eye(len(class_names))[ids] if multi_label else ids
    ids = [resolve_action(a, class_names) for a in (action if many else [action])]
    if not multi_label:
        return torch.full((num,), ids[0], dtype=torch.long)
    hot = torch.zeros(len(class_names))
    hot[ids] = 1.0
    return hot.expand(num, -1).clone()


def label_name(label: torch.Tensor, class_names: list[str]) -> str:
    """The name of one clip's label: a class id () or a multi-hot (C,) row, whose names
    are joined with '+'."""
    ids = label.nonzero().flatten().tolist() if label.ndim else [int(label)]
    return "+".join(class_names[j] for j in ids)


def sample_stem(index: int, name: str) -> str:
    """The file name, without suffix, of sample ``index`` with label ``name``:
    ``sample_<index>_<slug of name>`` (:func:`posegpt.utils.filenames.slug`)."""
    return f"sample_{index:03d}_{slug(name)}"


def reference_motions(
    datamodule: MotionDataModule, split: str, num: int, action: int | None, seed: int
) -> MotionBatch:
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


def observed_frames(cfg: DictConfig, fps: float) -> tuple[torch.Tensor, torch.Tensor] | None:
    """The first ``observed_frames`` frames of ``observed`` at ``fps``: rot6d (K, 24, 6), trans (K, 3)."""
    if not cfg.get("observed"):
        if cfg.get("observed_frames"):
            raise ConfigError("observed_frames needs observed=<npz motion>")
        return None
    rot6d, trans, file_fps = read_motion(cfg.observed)
    rot6d, trans = torch.from_numpy(rot6d), torch.from_numpy(trans)
    if file_fps is not None and abs(file_fps - fps) > 1e-6:
        aa, trans = resample(rot6d_to_axis_angle(rot6d), trans, file_fps, fps)
        rot6d = axis_angle_to_rot6d(aa)
    count = cfg.get("observed_frames") or rot6d.shape[0]
    if not 1 <= count <= rot6d.shape[0]:
        raise ConfigError(
            f"observed_frames={count}: {cfg.observed} has {rot6d.shape[0]} frames at {fps:g} fps"
        )
    return rot6d[:count], trans[:count]


def generated_motions(module: PriorStage, stored: dict, cfg: DictConfig) -> Motions:
    """``cfg.num_samples`` motions sampled from a prior checkpoint."""
    check_settings(cfg.temperature, cfg.top_k, cfg.top_p, cfg.guidance, cfg.precision)
    hp = module.hparams
    class_names = list(hp.class_names or [str(i) for i in range(hp.num_classes)])
    num = cfg.num_samples
    action = resolve_actions(cfg.action, class_names, hp.multi_label, num)
    frames = cfg.get("length") or module.trained_frames or stored["data"]["seq_len"]
    observed = observed_frames(cfg, module.fps)
    if observed is not None and observed[0].shape[0] > frames:
        raise ConfigError(
            f"length={frames} is shorter than the {observed[0].shape[0]} observed frames"
        )
    device = torch.device(
        cfg.device if cfg.device != "auto" else "cuda" if torch.cuda.is_available() else "cpu"
    )
    module = module.to(device)
    if observed is not None:
        observed = tuple(x.to(device).expand(num, *x.shape) for x in observed)
    generator = torch.Generator(device=device).manual_seed(cfg.seed)
    motion = module.sample_motions(
        action.to(device),
        torch.full((num,), frames, device=device),
        observed=observed,
        temperature=cfg.temperature,
        top_k=cfg.top_k,
        top_p=cfg.top_p,
        guidance=cfg.guidance,
        generator=generator,
        precision=cfg.precision,
    )
    return Motions(
        motion.rotmat.cpu(),
        motion.trans.cpu(),
        action,
        motion.length.cpu(),
        module.fps,
        class_names,
    )


def write_motions(motions: Motions, cfg: DictConfig) -> Path:
    """samples.npz, plus a rendering (``render``) and a BVH file (``format=bvh``) per motion,
    named :func:`sample_stem` (the label names themselves are in samples.npz and titles)."""
    m = motions
    n, t = m.rotmat.shape[:2]
    joints = forward_kinematics_matrix(m.rotmat, m.trans)
    out = Path(cfg.out)
    path = write_samples(
        out / "samples.npz",
        joints=joints.numpy(),
        poses=matrix_to_axis_angle(m.rotmat).reshape(n, t, 72).numpy(),
        trans=m.trans.numpy(),
        action=m.action.numpy(),
        length=m.length.numpy(),
        fps=m.fps,
        class_names=m.class_names,
    )
    for i in range(n):
        name = label_name(m.action[i], m.class_names)
        frames = int(m.length[i])
        stem = sample_stem(i, name)
        if cfg.render != "none":
            render_animation(
                joints[i, :frames].numpy(), out / f"{stem}.{cfg.render}", m.fps, title=name
            )
        if cfg.format == "bvh":
            write_bvh(out / f"{stem}.bvh", m.rotmat[i, :frames], m.trans[i, :frames], m.fps)
    log.info("wrote %d motions to %s", n, path)
    return path


def check_config(cfg: DictConfig) -> None:
    """The settings' own checks (before any checkpoint or data is read)."""
    if cfg.num_samples < 1:
        raise ConfigError(f"num_samples must be at least 1, got {cfg.num_samples}")
    if cfg.render not in ("gif", "mp4", "none"):
        raise ConfigError(f"render must be gif, mp4 or none; got {cfg.render!r}")
    if cfg.format not in ("npz", "bvh"):
        raise ConfigError(f"format must be npz or bvh; got {cfg.format!r}")


@report_user_errors
def sample(cfg: DictConfig) -> Path:
    """Write ``cfg.num_samples`` motions to ``cfg.out``; returns the samples.npz path."""
    L.seed_everything(cfg.seed)
    check_config(cfg)
    if cfg.get("ckpt"):
        module, stored = load_stage(cfg.ckpt)
        if not isinstance(module, PriorStage):
            raise CheckpointError(
                f"ckpt={cfg.ckpt}: a {type(module).__name__} checkpoint cannot generate motion "
                "(sample.py takes a stage=prior checkpoint)"
            )
        with torch.no_grad():
            return write_motions(generated_motions(module, stored, cfg), cfg)
    if cfg.get("observed"):
        raise ConfigError(
            "observed=... continues a motion with a prior: give ckpt=<prior checkpoint>"
        )
    datamodule = build_datamodule(to_primitive(cfg.data))
    datamodule.require_rotations("samples.npz (SMPL poses)")
    datamodule.prepare_data()
    action = resolve_action(cfg.action, datamodule.class_names)
    batch = reference_motions(datamodule, cfg.split, cfg.num_samples, action, cfg.seed)
    motions = Motions(
        rot6d_to_matrix(batch.rot6d),
        batch.trans,
        batch.action,
        batch.length,
        batch.fps,
        datamodule.class_names,
    )
    with torch.no_grad():
        return write_motions(motions, cfg)
