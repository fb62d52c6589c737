"""The conditioning of samples from action names or ids, as users give them."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from omegaconf import ListConfig

from posegpt.errors import ConfigError


def _lookup(value: str | int, names: list[str], key: str) -> int:
    """The id of ``value``, a name of ``names`` or an id into them; the error names ``key``
    (``action``, ``style``) and the choices."""
    if isinstance(value, int) or (isinstance(value, str) and value.isdigit()):
        idx = int(value)
        if not 0 <= idx < len(names):
            raise ConfigError(f"{key}={value}: ids are 0..{len(names) - 1}")
        return idx
    if value not in names:
        raise ConfigError(f"{key}={value!r}: unknown; {key}s: {', '.join(names)}")
    return names.index(value)


def resolve_action(action: str | int | None, class_names: list[str]) -> int | None:
    """A class id from a name or an id; None stays None. Unknown values name the choices."""
    return None if action is None else _lookup(action, class_names, "action")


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


def resolve_style(style: str | int | None, style_names: list[str]) -> int | None:
    """A style id from a name or an id (``sample.py style=elderly``); None stays None (any
    style). A style for a prior without styles, or an unknown one, is refused."""
    if style is None:
        return None
    if not style_names:
        raise ConfigError(
            f"style={style}: this prior is not conditioned on a style (trained without "
            "data.style_from); leave style out"
        )
    return _lookup(style, style_names, "style")


@dataclass(frozen=True)
class ActionSegment:
    """One step of an action sequence: a class id held for ``frames`` frames, in a style
    (its id; None: the request's ``style``, or any)."""

    action: int
    frames: int
    style: int | None = None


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
    items: list | tuple | ListConfig,
    class_names: list[str],
    fps: float,
    max_frames: int,
    style_names: list[str] | None = None,
) -> list[ActionSegment]:
    """``["walk:60", "turn:30", "wave:2s"]`` (``sample.py actions=[...]``, a Hydra list) ->
    segments: an action name or id, optionally ``/`` and a style of ``style_names``
    (``walk/elderly:60``), a colon, then frames or seconds. Unknown actions or styles, a
    style for a prior without styles, durations under one frame, a malformed item and a
    total over ``max_frames`` are refused with a ConfigError naming the item."""
    if isinstance(items, str) or not isinstance(items, list | tuple | ListConfig) or not items:
        raise ConfigError(
            f"actions={items!r}: give a list of action:duration, e.g. actions=[walk:60,turn:2s]"
        )
    segments = []
    for item in items:
        name, sep, duration = str(item).rpartition(":")
        if not sep or not name or not duration:
            raise ConfigError(f"actions: {item!r} is not action:duration (walk:60 or walk:2s)")
        name, slash, style_name = name.partition("/")
        try:
            action = resolve_action(name, class_names)
            style = resolve_style(style_name, list(style_names or [])) if slash else None
        except ConfigError as err:
            raise ConfigError(f"actions: {item!r}: {err}") from None
        segments.append(ActionSegment(action, _duration(duration, fps, str(item)), style))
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


def segment_styles(
    segments: list[ActionSegment],
    styles: list | tuple | ListConfig | None,
    style: int | None,
    style_names: list[str],
) -> list[ActionSegment]:
    """The segments with their styles: a ``styles=[...]`` list (``sample.py``; one per
    segment, names or ids, null for any) or each segment's own (``walk/elderly:60``), else
    ``style`` (the request's one style, None: any). A list of another length than the
    segments, or beside styles in the segments, is refused."""
    if styles is None:
        return [
            s if s.style is not None else ActionSegment(s.action, s.frames, style) for s in segments
        ]
    if style is not None:
        raise ConfigError("give style= (every segment) or styles=[...] (one per segment), not both")
    if isinstance(styles, str) or not isinstance(styles, list | tuple | ListConfig):
        raise ConfigError(f"styles={styles!r}: give a list, one style per segment of actions=")
    if len(styles) != len(segments):
        raise ConfigError(
            f"styles: {len(styles)} styles for the {len(segments)} segments of actions=; "
            "give one per segment (null for any style)"
        )
    if any(s.style is not None for s in segments):
        raise ConfigError(
            "give the styles in actions=[walk/elderly:60,...] or styles=[...], not both"
        )
    return [
        ActionSegment(s.action, s.frames, resolve_style(name, style_names))
        for s, name in zip(segments, styles, strict=True)
    ]


def frame_styles(segments: list[ActionSegment]) -> torch.Tensor:
    """The style id of every frame (T,) of a sequence of segments (-1: any style)."""
    return torch.cat(
        [
            torch.full((s.frames,), -1 if s.style is None else s.style, dtype=torch.long)
            for s in segments
        ]
    )
