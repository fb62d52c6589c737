"""Config helpers: OmegaConf resolvers and instantiation of config groups."""

from __future__ import annotations

import importlib
import os
import secrets
from typing import Any

from hydra.utils import get_class, instantiate
from omegaconf import DictConfig, ListConfig, OmegaConf

from posegpt.errors import ConfigError

RUN_ID = secrets.token_hex(4)


def register_resolvers() -> None:
    """``${run_id:}``: a random id fixed for this process, to keep run dirs unique (cached
    in the config, so the jobs and ranks a launcher starts in other processes, such as
    submitit's on SLURM, resolve the sweep dir the launcher made);
    ``${cwd:}``: the directory the command was started in (resolvable before Hydra's
    runtime config exists, as the sweep directory needs); ``${ensure_dir:path}``: the
    path, created if missing (for files that sweepers open before any run dir exists,
    such as Optuna's SQLite storage); ``${class_names:babel,${data.num_classes}}``: the
    class names of a dataset's class set of that size (so ``data.num_classes=120`` alone
    switches BABEL to BABEL-120; for ``bandai_namco`` the key is the subset, 1 or 2);
    ``${len:${data.class_names}}``: the length of a list (the number of classes of a
    dataset whose class names are configured); ``${style_names:bandai_namco,2}``: a
    dataset's style names; ``${label_names:<target>,<class names>,<style names>}``: the
    names of the labels ``data.target`` trains on; ``${used_styles:<style_from>,<style
    names>}``: the styles a prior conditions on. The sweeps' own resolver is registered by
    :func:`posegpt.sweeps.launch.register_slurm_resolver`."""
    if not OmegaConf.has_resolver("run_id"):
        OmegaConf.register_new_resolver("run_id", lambda: RUN_ID, use_cache=True)
    if not OmegaConf.has_resolver("cwd"):
        OmegaConf.register_new_resolver("cwd", os.getcwd, use_cache=True)
    if not OmegaConf.has_resolver("ensure_dir"):
        OmegaConf.register_new_resolver("ensure_dir", _ensure_dir)
    if not OmegaConf.has_resolver("class_names"):
        OmegaConf.register_new_resolver("class_names", dataset_class_names)
    if not OmegaConf.has_resolver("style_names"):
        OmegaConf.register_new_resolver("style_names", dataset_style_names)
    if not OmegaConf.has_resolver("used_styles"):
        OmegaConf.register_new_resolver("used_styles", used_styles)
    if not OmegaConf.has_resolver("label_names"):
        OmegaConf.register_new_resolver("label_names", label_names)
    if not OmegaConf.has_resolver("len"):
        OmegaConf.register_new_resolver("len", len)


def _ensure_dir(path: str) -> str:
    os.makedirs(path, exist_ok=True)
    return path


def dataset_class_names(dataset: str, num_classes: int) -> list[str]:
    """The class names of ``posegpt.data.<dataset>`` for ``num_classes`` (its ``classes_for``).

    An unsupported size gives an empty list: the datamodule then refuses ``num_classes``
    with a ConfigError, which the CLI reports as one line (an error raised inside a
    resolver would reach the user wrapped in OmegaConf's traceback).
    """
    try:
        return importlib.import_module(f"posegpt.data.{dataset}").classes_for(int(num_classes))
    except ConfigError:
        return []


def dataset_style_names(dataset: str, subset: int) -> list[str]:
    """The style names of ``posegpt.data.<dataset>`` (its ``styles_for``), or an empty list
    for a subset it does not have (the datamodule then refuses it, as for class names)."""
    try:
        return importlib.import_module(f"posegpt.data.{dataset}").styles_for(int(subset))
    except ConfigError:
        return []


def used_styles(style_from: str | None, style_names: Any) -> ListConfig:
    """The styles a prior is conditioned on
    (``${used_styles:${data.style_from},${data.style_names}}``): the data's style names
    when it takes a style from its clips' tags, else none. (A ListConfig: a plain list
    from a resolver cannot be resolved in place, ``OmegaConf.resolve``.)"""
    return OmegaConf.create(list(style_names or []) if style_from else [])


def label_names(target: str, class_names: Any, style_names: Any) -> ListConfig:
    """The names of the labels a batch's ``action`` holds under ``data.target``
    (``${label_names:${data.target},${data.class_names},${data.style_names}}``, what the
    classifier stage is built for): the styles for ``style``, else the actions."""
    names = style_names if target == "style" else class_names
    return OmegaConf.create(list(names or []))


def to_primitive(cfg: DictConfig | dict | None) -> dict[str, Any]:
    """A resolved plain-dict copy of a config node (for hparams and checkpoints)."""
    if cfg is None:
        return {}
    if isinstance(cfg, DictConfig):
        return OmegaConf.to_container(cfg, resolve=True, throw_on_missing=True)
    return dict(cfg)


def build_module(cfg: DictConfig) -> Any:
    """Instantiate a LightningModule from ``stage.module`` with plain-dict arguments.

    Nested configs (the ``net`` of a stage) stay plain dicts with their ``_target_``:
    the module instantiates them and saves them in its hparams, so a checkpoint holds
    only primitives (Lightning loads checkpoints with weights_only).
    """
    params = to_primitive(cfg)
    target = params.pop("_target_")
    return get_class(target)(**params)


def build_group(cfg: DictConfig | None) -> list[Any]:
    """Instantiate every entry with a ``_target_`` of a group such as callbacks or logger."""
    if not cfg:
        return []
    return [
        instantiate(node)
        for node in cfg.values()
        if isinstance(node, DictConfig) and "_target_" in node
    ]


def flatten(node: Any, sep: str = "/") -> dict[str, Any]:
    """A nested dict flattened to ``a/b/c`` keys (leaves are kept as they are)."""
    out: dict[str, Any] = {}

    def walk(value: Any, prefix: str) -> None:
        if isinstance(value, dict):
            for key, child in value.items():
                walk(child, f"{prefix}{sep}{key}" if prefix else str(key))
        else:
            out[prefix] = value

    walk(node, "")
    return out


def flat_config(cfg: DictConfig) -> dict[str, Any]:
    """The resolved config flattened to ``a/b/c`` keys, for logger hyperparameters."""
    return flatten(OmegaConf.to_container(cfg, resolve=True))
