"""Composing configs with Hydra's compose API from conf/, inside a Hydra app or outside
it, and config values written as overrides, so that one config's settings can be
applied to another as it is composed."""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import DictConfig, OmegaConf, flag_override, open_dict
from omegaconf.errors import ConfigKeyError

from posegpt.errors import ConfigError

# The repository's conf/ (for composing outside a Hydra app).
CONF_DIR = Path(__file__).resolve().parents[3] / "conf"
# Backslashes run into a quote, or into the closing quote: Hydra reads them as escapes.
_BEFORE_QUOTE = re.compile(r"(\\*)('|$)")


def compose_config(config_name: str, overrides: Sequence[str] = ()) -> DictConfig:
    """``config_name`` composed with ``overrides``: by the running app's config loader, or
    outside a Hydra app by one over the repository's conf/."""
    if GlobalHydra.instance().is_initialized():
        return compose(config_name=config_name, overrides=list(overrides))
    if not CONF_DIR.is_dir():
        raise ConfigError(
            f"composing {config_name}.yaml needs {CONF_DIR}, which is missing: run this from "
            "a source checkout"
        )
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name=config_name, overrides=list(overrides))


def run_overrides(overrides: Sequence[str] | None = None) -> list[str]:
    """``overrides``, or when None this Hydra run's own (``hydra.overrides.task``: what
    composes this run's config again)."""
    if overrides is not None:
        return list(overrides)
    if not HydraConfig.initialized():
        raise ValueError("outside a Hydra app, pass the overrides the config was composed with")
    return list(HydraConfig.get().overrides.task)


def split_overrides(
    overrides: Sequence[str], section: str, drop: Sequence[str] = ()
) -> tuple[list[str], list[list[str]]]:
    """``overrides`` split into those outside config section ``section`` (as given, less
    those of the keys or groups ``drop``) and the key paths within ``section`` of those
    setting something in it (deletions left out). A config group override counts where
    its package puts it (``evaluator@pipeline.evaluator=...`` is in ``pipeline``)."""
    outside, inside = [], []
    for override in OverridesParser.create().parse_overrides(list(overrides)):
        path = override.package or override.key_or_group
        keys = path.split(".")
        if keys[0] == section:
            if not override.is_delete():
                inside.append(keys[1:])
        elif path not in drop:
            outside.append(override.input_line)
    return outside, inside


def merged(base: DictConfig, *values: Mapping[str, Any] | DictConfig) -> DictConfig:
    """``values`` merged over ``base`` in turn, new keys allowed; the result is struct."""
    with open_dict(base):
        out = OmegaConf.merge(base, *values)
    OmegaConf.set_struct(out, True)
    return out


def merged_known(
    base: DictConfig, values: Mapping[str, Any], name: str, unknown: str
) -> DictConfig:
    """``values`` (the config section ``name``) merged over ``base``, which must have
    every key of them: a misspelt key is a ConfigError ``<name>.<key>: <unknown>``, not a
    new key."""
    try:
        with flag_override(base, "struct", True):
            return OmegaConf.merge(base, values)
    except ConfigKeyError as err:
        key = f"{name}.{err.full_key}" if err.full_key else name
        raise ConfigError(f"{key}: {unknown}") from err


def override_value(value: Any) -> str:
    """``value`` (a primitive, list or dict, as ``OmegaConf.to_container`` gives it) in
    Hydra's override grammar; strings are quoted, so an interpolation stays one and
    resolves in the config it is applied to."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        escaped = _BEFORE_QUOTE.sub(lambda m: 2 * m[1] + ("\\'" if m[2] else ""), value)
        return f"'{escaped}'"
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{k}: {override_value(v)}" for k, v in value.items()) + "}"
    if isinstance(value, Sequence):
        return "[" + ", ".join(override_value(v) for v in value) + "]"
    raise TypeError(f"no override form for {type(value).__name__}: {value!r}")


def force_override(key: str, value: Any) -> str:
    """``++key=value``: sets ``key`` whether or not the config has it; a dict merges into
    the node there (its other keys stay)."""
    return f"++{key}={override_value(value)}"
