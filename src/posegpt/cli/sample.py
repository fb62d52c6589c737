"""The body of ``python sample.py``: write motions as ``samples.npz`` plus renderings.

With ``ckpt`` a prior checkpoint, it generates (from scratch, or continuing the first
``observed_frames`` frames of ``observed``); without, it draws reference clips of a split.
With ``format=bvh rig=<rig>`` each motion is also written onto that rig
(:mod:`posegpt.export.rig_choice`: the prior's data, or without ``ckpt`` ``data``, says
which calibration).
"""

from __future__ import annotations

from pathlib import Path

import lightning as L
import torch
from omegaconf import DictConfig

from posegpt.body.rotations import rot6d_to_matrix
from posegpt.data.datamodule import build_datamodule
from posegpt.errors import CheckpointError, ConfigError, report_user_errors
from posegpt.export.npz import read_motion
from posegpt.export.rig_bvh import RigTarget
from posegpt.export.rig_choice import rig_target
from posegpt.sampling.actions import resolve_action
from posegpt.sampling.settings import SamplingSettings
from posegpt.stages.generation import generate_motions, observed_clip
from posegpt.stages.loading import load_stage
from posegpt.stages.prior import PriorStage
from posegpt.utils.checkpoint_io import stored_calibration
from posegpt.utils.config import to_primitive
from posegpt.viz.samples import GLB_LAYOUTS, Motions, write_motions


def observed_frames(cfg: DictConfig, fps: float) -> tuple[torch.Tensor, torch.Tensor] | None:
    """The first ``observed_frames`` frames of ``observed`` at ``fps``: rot6d (K, 24, 6), trans (K, 3)."""
    if not cfg.get("observed"):
        if cfg.get("observed_frames"):
            raise ConfigError("observed_frames needs observed=<npz motion>")
        return None
    rot6d, trans, file_fps = read_motion(cfg.observed)
    return observed_clip(
        torch.from_numpy(rot6d),
        torch.from_numpy(trans),
        file_fps,
        fps,
        cfg.get("observed_frames"),
        cfg.observed,
    )


def check_config(cfg: DictConfig) -> None:
    """The settings' own checks (before any checkpoint or data is read)."""
    SamplingSettings.from_config(cfg.get("sampling"))
    if cfg.num_samples < 1:
        raise ConfigError(f"num_samples must be at least 1, got {cfg.num_samples}")
    if cfg.render not in ("gif", "mp4", "none"):
        raise ConfigError(f"render must be gif, mp4 or none; got {cfg.render!r}")
    if cfg.format not in ("npz", "bvh", "glb"):
        raise ConfigError(f"format must be npz, bvh or glb; got {cfg.format!r}")
    if cfg.get("glb_layout", "per_motion") not in GLB_LAYOUTS:
        raise ConfigError(f"glb_layout must be {' or '.join(GLB_LAYOUTS)}; got {cfg.glb_layout!r}")
    length = cfg.get("length")
    if length is not None and (
        isinstance(length, bool) or not isinstance(length, int) or length < 1
    ):
        raise ConfigError(
            f"length must be a number of frames, at least 1 (or null); got {length!r}"
        )
    if not isinstance(cfg.get("foot_lock", False), bool):
        raise ConfigError(f"foot_lock must be true or false, got {cfg.foot_lock!r}")
    if (cfg.get("style") is not None or cfg.get("styles") is not None) and not cfg.get("ckpt"):
        raise ConfigError("style= and styles= pick a prior's style: give ckpt=<prior ckpt>")
    if cfg.get("foot_lock") and not cfg.get("ckpt"):
        raise ConfigError("foot_lock=true cleans up generated motion: give ckpt=<prior ckpt>")
    if cfg.get("rig") is not None and cfg.format != "bvh":
        raise ConfigError(f"rig={cfg.rig} writes BVH files of the rig: set format=bvh")
    if cfg.get("rig_reference") is not None and cfg.get("rig") is None:
        raise ConfigError("rig_reference=... is the skeleton of a rig: give rig=<rig> too")


def sample_rig(cfg: DictConfig, data: dict | None) -> RigTarget | None:
    """The rig ``rig=`` names, for motions of a prior trained on ``data`` (None: no rig)."""
    if cfg.get("rig") is None:
        return None
    calibration = stored_calibration(cfg.ckpt) if cfg.get("ckpt") else None
    return rig_target(str(cfg.rig), cfg.get("rig_reference"), data, calibration=calibration)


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
            sampling = SamplingSettings.from_config(cfg.get("sampling"))
            observed = observed_frames(cfg, module.fps)
            rig = sample_rig(cfg, stored.get("data"))
            motions = generate_motions(module, stored, cfg, sampling, observed)
            return write_motions(motions, cfg.out, cfg.render, cfg.format, rig, cfg.glb_layout)
    if cfg.get("observed"):
        raise ConfigError(
            "observed=... continues a motion with a prior: give ckpt=<prior checkpoint>"
        )
    data = to_primitive(cfg.data)
    rig = sample_rig(cfg, data)
    datamodule = build_datamodule(data)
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
        return write_motions(motions, cfg.out, cfg.render, cfg.format, rig, cfg.glb_layout)
