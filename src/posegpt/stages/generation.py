"""Motions from a prior stage as users ask for them: ``sample.py`` and the demo server.

A request is a mapping of the keys of ``conf/sample.yaml`` (``action`` or ``actions``,
``length``, ``num_samples``, ``seed``, ``max_length``, ``device``, the sliding-window keys
and ``foot_lock``, a clean-up of the generated motion by :mod:`posegpt.sampling.foot_lock`); with its :class:`~posegpt.sampling.settings.SamplingSettings` (the ``sampling:``
block), :func:`generate_motions` turns it into :class:`posegpt.viz.samples.Motions`
through the prior's :class:`~posegpt.stages.inference.PriorSampler`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import torch

from posegpt.body.rotations import axis_angle_to_rot6d, rot6d_to_axis_angle
from posegpt.body.transforms import resample
from posegpt.errors import ConfigError
from posegpt.sampling.actions import frame_actions, parse_action_sequence, resolve_actions
from posegpt.sampling.foot_lock import foot_lock
from posegpt.sampling.long import DEFAULT_TAIL
from posegpt.sampling.settings import SamplingSettings
from posegpt.stages.inference import PriorSampler
from posegpt.stages.prior import PriorStage
from posegpt.utils.device import resolve_device
from posegpt.viz.samples import Motions


def observed_clip(
    rot6d: torch.Tensor,
    trans: torch.Tensor,
    file_fps: float | None,
    fps: float,
    count: int | None,
    where: str,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The first ``count`` frames (None: all) of a motion rot6d (T, 24, 6), trans (T, 3)
    recorded at ``file_fps`` (None: ``fps``), resampled to ``fps``; ``where`` names the
    motion in the error of a count out of range."""
    if file_fps is not None and abs(file_fps - fps) > 1e-6:
        aa, trans = resample(rot6d_to_axis_angle(rot6d), trans, file_fps, fps)
        rot6d = axis_angle_to_rot6d(aa)
    count = count or rot6d.shape[0]
    if not 1 <= count <= rot6d.shape[0]:
        raise ConfigError(
            f"observed_frames={count}: {where} has {rot6d.shape[0]} frames at {fps:g} fps"
        )
    return rot6d[:count], trans[:count]


def requested_frames(
    prior: PriorSampler, stored: Mapping, request: Mapping[str, Any], start: int, num: int
) -> tuple[torch.Tensor, torch.Tensor | None, int]:
    """The samples' labels (N,) or (N, C), the label of every frame for ``actions=[...]``
    (else None), and the frames in all (``start`` observed ones included)."""
    class_names = prior.class_names
    if not request.get("actions"):
        frames = request.get("length") or prior.trained_frames or stored["data"]["seq_len"]
        if frames > request["max_length"]:
            raise ConfigError(f"length={frames} exceeds max_length={request['max_length']} frames")
        return (
            resolve_actions(request.get("action"), class_names, prior.multi_label, num),
            None,
            frames,
        )
    if request.get("action") is not None or request.get("length"):
        raise ConfigError("give actions=[...] or action= and length=, not both")
    segments = parse_action_sequence(
        request["actions"], class_names, prior.fps, request["max_length"] - start
    )
    per_frame = frame_actions(segments)
    per_frame = torch.cat([per_frame[:1].expand(start), per_frame])  # observed: the first
    if prior.multi_label:
        per_frame = torch.nn.functional.one_hot(per_frame, len(class_names)).float()
    per_frame = per_frame.expand(num, *per_frame.shape).clone()
    return per_frame[:, 0], per_frame, per_frame.shape[1]


def generate_motions(
    module: PriorStage,
    stored: Mapping,
    request: Mapping[str, Any],
    sampling: SamplingSettings,
    observed: tuple[torch.Tensor, torch.Tensor] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Motions:
    """``request['num_samples']`` motions from a prior stage, drawn with ``sampling``: of
    one length within its training crops, or past them and for ``actions=[...]`` in
    sliding windows, continuing ``observed`` (rot6d (K, 24, 6), trans (K, 3) at the
    prior's fps) when given. ``stored``: the checkpoint's config (its crop length is the
    default length); ``progress(frames done, frames in all)`` is called as windows
    complete. The window keys are checked whether or not windows are needed."""
    device = resolve_device(request["device"])
    prior = module.to(device).sampler()
    keys = ("window", "context", "switch_context")
    window, context = prior.windows(*(request.get(k) for k in keys))
    num = request["num_samples"]
    start = 0 if observed is None else observed[0].shape[0]
    action, frame_action, frames = requested_frames(prior, stored, request, start, num)
    if start > frames:
        raise ConfigError(f"length={frames} is shorter than the {start} observed frames")
    if observed is not None:
        observed = tuple(x.to(device).expand(num, *x.shape) for x in observed)
    generator = torch.Generator(device=device).manual_seed(request["seed"])
    if frame_action is None and frames <= prior.windows()[0]:
        lengths = torch.full((num,), frames, device=device)
        motion = prior.sample_motions(
            action.to(device), lengths, observed=observed, sampling=sampling, generator=generator
        )
    else:
        labels = frame_action
        if labels is None:  # one action, past the trained length
            labels = action[:, None].expand(num, frames, *action.shape[1:])
        motion = prior.sample_sequence(
            labels.to(device),
            frames,
            window=window,
            context=context,
            switch_context=request.get("switch_context"),
            blend=request["blend"],
            tail=request.get("tail", DEFAULT_TAIL),
            observed=observed,
            sampling=sampling,
            generator=generator,
            progress=progress,
        )
    rotmat, trans = motion.rotmat, motion.trans
    if request.get("foot_lock"):  # the observed frames stay as given
        rotmat, trans = foot_lock(rotmat, trans, prior.fps, fixed=start)
    if progress is not None:
        progress(frames, frames)
    return Motions(
        rotmat.cpu(),
        trans.cpu(),
        action,
        motion.length.cpu(),
        prior.fps,
        prior.class_names,
        frame_action,
    )
