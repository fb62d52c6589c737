"""The conditioning of samples from action names or ids, as users give them."""

from __future__ import annotations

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
