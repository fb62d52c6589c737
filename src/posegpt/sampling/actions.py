"""The conditioning of samples from action names or ids, as users give them."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from omegaconf import ListConfig

from posegpt.errors import ConfigError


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


@dataclass(frozen=True)
class ActionSegment:
    """One step of an action sequence: a class id held for ``frames`` frames."""

    action: int
    frames: int


def _duration(text: str, fps: float, item: str) -> int:
    """Frames from ``60`` (frames) or ``2s`` / ``1.5s`` (seconds at ``fps``)."""
    try:
        value = float(text[:-1]) * fps if text.endswith("s") else int(text)
    except ValueError:
        raise ConfigError(
            f"actions: {item!r}: the duration {text!r} is neither frames (60) nor seconds (2s)"
        ) from None
    frames = round(value)
    if frames < 1:
        raise ConfigError(f"actions: {item!r}: the duration must be at least one frame")
    return frames


def parse_action_sequence(
    items: list | tuple | ListConfig, class_names: list[str], fps: float, max_frames: int
) -> list[ActionSegment]:
    """``["walk:60", "turn:30", "wave:2s"]`` (``sample.py actions=[...]``, a Hydra list) ->
    segments: an action name or id, a colon, then frames or seconds. Unknown actions,
    durations under one frame, a malformed item and a total over ``max_frames`` are refused
    with a ConfigError naming the item."""
    if isinstance(items, str) or not isinstance(items, list | tuple | ListConfig) or not items:
        raise ConfigError(
            f"actions={items!r}: give a list of action:duration, e.g. actions=[walk:60,turn:2s]"
        )
    segments = []
    for item in items:
        name, sep, duration = str(item).rpartition(":")
        if not sep or not name or not duration:
            raise ConfigError(f"actions: {item!r} is not action:duration (walk:60 or walk:2s)")
        try:
            action = resolve_action(name, class_names)
        except ConfigError as err:
            raise ConfigError(f"actions: {item!r}: {err}") from None
        segments.append(ActionSegment(action, _duration(duration, fps, str(item))))
    total = sum(s.frames for s in segments)
    if total > max_frames:
        raise ConfigError(
            f"actions: {total} frames in all ({total / fps:.1f} s at {fps:g} fps) exceed the "
            f"maximum of {max_frames} (max_length)"
        )
    return segments


def frame_actions(segments: list[ActionSegment]) -> torch.Tensor:
    """The class id of every frame (T,) of a sequence of segments."""
    return torch.cat([torch.full((s.frames,), s.action, dtype=torch.long) for s in segments])
