"""Motions from a prior stage as users ask for them: ``sample.py`` and the demo server.

A request is a mapping of the keys of ``conf/sample.yaml`` (``action`` or ``actions``,
``style`` or ``styles`` for a prior with styles, ``length``, ``num_samples``, ``seed``, ``max_length``, ``device``, the sliding-window keys
and ``foot_lock``, a clean-up of the generated motion by :mod:`posegpt.sampling.foot_lock`); with its :class:`~posegpt.sampling.settings.SamplingSettings` (the ``sampling:``
block), :func:`generate_motions` turns it into :class:`posegpt.viz.samples.Motions`
through the prior's :class:`~posegpt.stages.inference.PriorSampler`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import torch

from posegpt.body.rotations import axis_angle_to_rot6d, rot6d_to_axis_angle
from posegpt.body.transforms import resample
from posegpt.errors import ConfigError
from posegpt.sampling.actions import (
    frame_actions,
    frame_styles,
    parse_action_sequence,
    resolve_actions,
    resolve_style,
    segment_styles,
)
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


@dataclass
class RequestedFrames:
    """What a request asks for: the samples' labels (N,) or (N, C), their styles (N,)
    (None: no style given; -1 any), the label and style of every frame for
    ``actions=[...]`` (else None), and the frames in all (observed ones included)."""

    action: torch.Tensor
    style: torch.Tensor | None
    frame_action: torch.Tensor | None
    frame_style: torch.Tensor | None
    frames: int


def requested_frames(
    prior: PriorSampler, stored: Mapping, request: Mapping[str, Any], start: int, num: int
) -> RequestedFrames:
    """The labels, styles and frames of a request (``start`` observed frames first)."""
    class_names, style_names = prior.class_names, list(prior.style_names)
    style = resolve_style(request.get("style"), style_names)
    if not request.get("actions"):
        if request.get("styles") is not None:
            raise ConfigError(
                "styles=[...] gives each segment of actions=[...] a style: use style="
            )
        frames = request.get("length") or prior.trained_frames or stored["data"]["seq_len"]
        if frames > request["max_length"]:
            raise ConfigError(f"length={frames} exceeds max_length={request['max_length']} frames")
        action = resolve_actions(request.get("action"), class_names, prior.multi_label, num)
        styles = None if style is None else torch.full((num,), style, dtype=torch.long)
        return RequestedFrames(action, styles, None, None, frames)
    if request.get("action") is not None or request.get("length"):
        raise ConfigError("give actions=[...] or action= and length=, not both")
    segments = parse_action_sequence(
        request["actions"], class_names, prior.fps, request["max_length"] - start, style_names
    )
    segments = segment_styles(segments, request.get("styles"), style, style_names)
    per_frame = frame_actions(segments)
    per_frame = torch.cat([per_frame[:1].expand(start), per_frame])  # observed: the first
    if prior.multi_label:
        per_frame = torch.nn.functional.one_hot(per_frame, len(class_names)).float()
    per_frame = per_frame.expand(num, *per_frame.shape).clone()
    frame_style = None
    if any(s.style is not None for s in segments):
        per_style = frame_styles(segments)
        per_style = torch.cat([per_style[:1].expand(start), per_style])
        frame_style = per_style.expand(num, *per_style.shape).clone()
    return RequestedFrames(
        per_frame[:, 0],
        None if frame_style is None else frame_style[:, 0],
        per_frame,
        frame_style,
        per_frame.shape[1],
    )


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
    asked = requested_frames(prior, stored, request, start, num)
    action, frame_action, frames = asked.action, asked.frame_action, asked.frames
    if start > frames:
        raise ConfigError(f"length={frames} is shorter than the {start} observed frames")
    if observed is not None:
        observed = tuple(x.to(device).expand(num, *x.shape) for x in observed)
    generator = torch.Generator(device=device).manual_seed(request["seed"])
    if frame_action is None and frames <= prior.windows()[0]:
        lengths = torch.full((num,), frames, device=device)
        motion = prior.sample_motions(
            action.to(device),
            lengths,
            style=None if asked.style is None else asked.style.to(device),
            observed=observed,
            sampling=sampling,
            generator=generator,
        )
    else:
        labels, styles = frame_action, asked.frame_style
        if labels is None:  # one action, past the trained length
            labels = action[:, None].expand(num, frames, *action.shape[1:])
            if asked.style is not None:
                styles = asked.style[:, None].expand(num, frames)
        motion = prior.sample_sequence(
            labels.to(device),
            frames,
            frame_style=None if styles is None else styles.to(device),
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
        style=asked.style,
        frame_style=asked.frame_style,
        style_names=list(prior.style_names),
    )
