"""Checking the demo's generate requests: a JSON body checked against the model and the
limits, turned into the request mapping of
:func:`posegpt.stages.generation.generate_motions` and its
:class:`~posegpt.sampling.settings.SamplingSettings`; the errors the server answers with.

A body: ``{"actions": [{"action": "walk", "seconds": 2, "style": "elderly"}, ...],
"seed": 0, "num_samples": 2, "temperature": 1, "top_k": null, "top_p": null, "guidance": 1,
"guidance_style": 1, "foot_lock": false, "observed": <upload id or null>,
"observed_frames": <frames or null>}`` (``foot_lock``: pin planted feet after generation,
:mod:`posegpt.sampling.foot_lock`; ``style``, for a prior with styles: absent or null for
any style; ``guidance_style``: guidance on the style alone). One entry is
one action for its duration; several make a sequence, one continuous motion whose
conditioning switches at each boundary. With an upload, the motion continues its first
``observed_frames`` frames and the durations count after them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from posegpt.errors import BadInputError, ConfigError
from posegpt.sampling.long import DEFAULT_TAIL
from posegpt.sampling.settings import DEFAULT_SAMPLING, SamplingSettings


class RequestError(BadInputError):
    """A request the demo refuses (400); its message is shown on the page as it is."""


class TooLarge(RequestError):
    """A request body over its size limit (413)."""


class TimedOut(RequestError):
    """A request body slower to arrive than ``demo.body_timeout_s`` (408)."""


class NotFound(RequestError):
    """No such job, sample or download (404)."""


@dataclass(frozen=True)
class Limits:
    """What one request may ask for: frames in all (observed ones included), samples,
    actions in a sequence, and upload bytes (packed, and unpacked for an npz)."""

    max_frames: int = 1200
    max_samples: int = 8
    max_actions: int = 16
    max_upload_bytes: int = 8 * 2**20
    max_unpacked_bytes: int = 64 * 2**20

    def __post_init__(self) -> None:
        for key, value in vars(self).items():
            check_positive_whole(key, value)


def check_positive_whole(key: str, value: Any) -> None:
    """Refuse a setting that is not a positive whole number, naming ``demo.<key>``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConfigError(f"demo.{key} must be a positive whole number, got {value!r}")


def check_positive_number(key: str, value: Any) -> None:
    """Refuse a setting that is not a positive finite number, naming ``demo.<key>``."""
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or not (math.isfinite(value) and value > 0)
    ):
        raise ConfigError(f"demo.{key} must be a positive number, got {value!r}")


@dataclass(frozen=True)
class Model:
    """What the loaded prior can do: its actions, frame rate, classifier-free guidance,
    and its styles (none for a prior without) with guidance on them."""

    class_names: list[str]
    fps: float
    guidance: bool
    style_names: tuple[str, ...] = ()
    style_guidance: bool = False


def _number(body: dict, key: str, default: float | None, low: float, high: float) -> Any:
    """``body[key]`` (null or absent: ``default``), a number within [low, high]."""
    value = body.get(key)
    if value is None:
        return default
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise RequestError(f"{key} must be a number, got {str(value)[:40]!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise RequestError(f"{key} must be a finite number, got {value}")
    if not low <= value <= high:
        shown = f"{value:g}" if abs(value) < 1e30 else "a huge number"
        raise RequestError(f"{key} must be between {low:g} and {high:g}, got {shown}")
    return value


def _whole(body: dict, key: str, default: int | None, low: int, high: int) -> int | None:
    value = _number(body, key, default, low, high)
    if value is not None and value != int(value):
        raise RequestError(f"{key} must be a whole number, got {value!r}")
    return None if value is None else int(value)


def _segments(body: dict, model: Model, limits: Limits) -> list[tuple[int, int, int | None]]:
    """(class id, frames, style id or None: any) of every requested action."""
    items = body.get("actions")
    if not isinstance(items, list) or not items:
        raise RequestError("actions must be a list of {action, seconds}; it is empty or missing")
    if len(items) > limits.max_actions:
        raise RequestError(f"{len(items)} actions: at most {limits.max_actions} in a sequence")
    segments = []
    for i, item in enumerate(items, 1):
        if not isinstance(item, dict):
            raise RequestError(f"action {i}: expected {{action, seconds}}, got {str(item)[:60]!r}")
        name = item.get("action")
        if name not in model.class_names:
            raise RequestError(
                f"action {i}: unknown action {str(name)[:60]!r}; actions: {', '.join(model.class_names)}"
            )
        seconds = _number(item, "seconds", None, 0, 1e6)
        if seconds is None:
            raise RequestError(f"action {i} ({name}): seconds is missing")
        frames = round(seconds * model.fps)
        if frames < 1:
            raise RequestError(f"action {i} ({name}): {seconds:g} s is under one frame")
        style = item.get("style")
        if style is not None and not model.style_names:
            raise RequestError(f"action {i} ({name}): this prior has no styles; leave style out")
        if style is not None and style not in model.style_names:
            raise RequestError(
                f"action {i} ({name}): unknown style {str(style)[:60]!r}; styles: "
                f"{', '.join(model.style_names)}"
            )
        index = None if style is None else model.style_names.index(style)
        segments.append((model.class_names.index(name), frames, index))
    return segments


def _flag(body: dict[str, Any], key: str) -> bool:
    """A true / false key of the body (absent or null: false)."""
    value = body.get(key)
    if value is None:
        return False
    if not isinstance(value, bool):
        raise RequestError(f"{key}: true or false, got {value!r}")
    return value


def parse_request(
    body: Any, model: Model, limits: Limits, observed_frames: int | None
) -> dict[str, Any]:
    """The generation request of a JSON body (see the module docstring), refused with a
    RequestError naming the key; its ``sampling`` is the body's settings within the
    demo's bounds (absent ones the defaults). ``observed_frames``: the frames of the
    upload the body names (None without one), whose count is checked here."""
    if not isinstance(body, dict):
        raise RequestError("the request must be a JSON object")
    segments = _segments(body, model, limits)
    start = 0
    if observed_frames is not None:
        start = _whole(body, "observed_frames", observed_frames, 1, observed_frames)
    total = start + sum(frames for _, frames, _ in segments)
    if total > limits.max_frames:
        raise RequestError(
            f"{total} frames in all ({total / model.fps:.1f} s at {model.fps:g} fps) exceed "
            f"the limit of {limits.max_frames} ({limits.max_frames / model.fps:.0f} s)"
        )
    default = DEFAULT_SAMPLING
    sampling = SamplingSettings(
        temperature=_number(body, "temperature", default.temperature, 0.01, 10),
        top_k=_whole(body, "top_k", default.top_k, 1, 1 << 20),
        top_p=_number(body, "top_p", default.top_p, 1e-6, 1),
        guidance=_number(body, "guidance", default.guidance, 0, 20),
        guidance_style=_number(body, "guidance_style", default.guidance_style, 0, 20),
    )
    if sampling.guided and not model.guidance:
        raise RequestError("guidance: this prior was trained without cond_dropout; keep it at 1")
    if sampling.style_guided and not model.style_guidance:
        raise RequestError(
            "guidance_style: this prior has no styles trained with style_dropout; keep it at 1"
        )
    request = {
        "num_samples": _whole(body, "num_samples", 1, 1, limits.max_samples),
        "seed": _whole(body, "seed", 0, 0, 2**31 - 1),
        "sampling": sampling,
        "max_length": limits.max_frames,
        "blend": 8,
        "tail": DEFAULT_TAIL,
        "observed_frames": start or None,
        "foot_lock": _flag(body, "foot_lock"),
    }
    if len(segments) == 1:
        action, _, style = segments[0]
        request.update(action=action, length=total, actions=None, style=style)
    else:
        actions = [f"{a}:{f}" if s is None else f"{a}/{s}:{f}" for a, f, s in segments]
        request.update(action=None, length=None, actions=actions, style=None)
    return request
