"""The body of ``python sample.py``: write motions as ``samples.npz`` plus renderings.

With ``ckpt`` a prior checkpoint, it generates (from scratch, or continuing the first
``observed_frames`` frames of ``observed``); without, it draws reference clips of a split.
"""

from __future__ import annotations

from pathlib import Path

import lightning as L
import torch
from omegaconf import DictConfig

from posegpt.body.rotations import (
    axis_angle_to_rot6d,
    rot6d_to_axis_angle,
    rot6d_to_matrix,
)
from posegpt.body.transforms import resample
from posegpt.data.datamodule import build_datamodule
from posegpt.errors import CheckpointError, ConfigError, report_user_errors
from posegpt.export.npz import read_motion
from posegpt.sampling.actions import resolve_action, resolve_actions
from posegpt.sampling.logits import check_settings
from posegpt.stages.checkpoints import load_stage
from posegpt.stages.prior import PriorStage
from posegpt.utils.config import to_primitive
from posegpt.utils.device import resolve_device
from posegpt.viz.samples import Motions, write_motions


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
    device = resolve_device(cfg.device)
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
            return write_motions(
                generated_motions(module, stored, cfg), cfg.out, cfg.render, cfg.format
            )
    if cfg.get("observed"):
        raise ConfigError(
            "observed=... continues a motion with a prior: give ckpt=<prior checkpoint>"
        )
    datamodule = build_datamodule(to_primitive(cfg.data))
    datamodule.require_rotations("samples.npz (SMPL poses)")
    datamodule.prepare_data()
    action = resolve_action(cfg.action, datamodule.class_names)
    batch = datamodule.draw_clips(cfg.split, cfg.num_samples, action, cfg.seed)
    motions = Motions(
        rot6d_to_matrix(batch.rot6d),
        batch.trans,
        batch.action,
        batch.length,
        batch.fps,
        datamodule.class_names,
    )
    with torch.no_grad():
        return write_motions(motions, cfg.out, cfg.render, cfg.format)
