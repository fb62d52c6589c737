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
from posegpt.sampling.actions import (
    frame_actions,
    parse_action_sequence,
    resolve_action,
    resolve_actions,
)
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


def requested_frames(
    module: PriorStage, stored: dict, cfg: DictConfig, start: int, num: int
) -> tuple[torch.Tensor, torch.Tensor | None, int]:
    """The samples' labels (N,) or (N, C), the label of every frame for ``actions=[...]``
    (else None), and the frames in all (``start`` observed ones included)."""
    hp, class_names = module.hparams, module.class_names
    if not cfg.get("actions"):
        frames = cfg.get("length") or module.trained_frames or stored["data"]["seq_len"]
        if frames > cfg.max_length:
            raise ConfigError(f"length={frames} exceeds max_length={cfg.max_length} frames")
        return resolve_actions(cfg.action, class_names, hp.multi_label, num), None, frames
    if cfg.get("action") is not None or cfg.get("length"):
        raise ConfigError("give actions=[...] or action= and length=, not both")
    segments = parse_action_sequence(cfg.actions, class_names, module.fps, cfg.max_length - start)
    per_frame = frame_actions(segments)
    per_frame = torch.cat([per_frame[:1].expand(start), per_frame])  # observed: the first
    if hp.multi_label:
        per_frame = torch.nn.functional.one_hot(per_frame, len(class_names)).float()
    per_frame = per_frame.expand(num, *per_frame.shape).clone()
    return per_frame[:, 0], per_frame, per_frame.shape[1]


def generated_motions(module: PriorStage, stored: dict, cfg: DictConfig) -> Motions:
    """``cfg.num_samples`` motions sampled from a prior checkpoint: of one length within
    its training crops, or past them and for ``actions=[...]`` in sliding windows."""
    check_settings(cfg.temperature, cfg.top_k, cfg.top_p, cfg.guidance, cfg.precision)
    num = cfg.num_samples
    observed = observed_frames(cfg, module.fps)
    start = 0 if observed is None else observed[0].shape[0]
    action, frame_action, frames = requested_frames(module, stored, cfg, start, num)
    if start > frames:
        raise ConfigError(f"length={frames} is shorter than the {start} observed frames")
    device = resolve_device(cfg.device)
    module = module.to(device)
    if observed is not None:
        observed = tuple(x.to(device).expand(num, *x.shape) for x in observed)
    sampling = {k: cfg[k] for k in ("temperature", "top_k", "top_p", "guidance", "precision")}
    generator = torch.Generator(device=device).manual_seed(cfg.seed)
    if frame_action is None and frames <= module.window()[0]:
        lengths = torch.full((num,), frames, device=device)
        motion = module.sample_motions(
            action.to(device), lengths, observed=observed, generator=generator, **sampling
        )
    else:
        labels = frame_action
        if labels is None:  # one action, past the trained length
            labels = action[:, None].expand(num, frames, *action.shape[1:])
        motion = module.sample_sequence(
            labels.to(device),
            frames,
            window=cfg.get("window"),
            context=cfg.get("context"),
            blend=cfg.blend,
            switch_context=cfg.get("switch_context"),
            observed=observed,
            generator=generator,
            **sampling,
        )
    return Motions(
        motion.rotmat.cpu(),
        motion.trans.cpu(),
        action,
        motion.length.cpu(),
        module.fps,
        module.class_names,
        frame_action,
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
