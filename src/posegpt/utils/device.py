"""The device a command runs on, from its ``device`` setting, and the devices and nodes a
trainer config asks for."""

from __future__ import annotations

from typing import Any

import torch
from omegaconf import DictConfig, ListConfig

from posegpt.errors import ConfigError


def resolve_device(name: str = "auto") -> torch.device:
    """``auto`` (CUDA when available, else the CPU), ``cpu`` or ``cuda``; CUDA asked for
    where there is none is refused."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name not in ("cpu", "cuda"):
        raise ConfigError(f"device must be auto, cpu or cuda; got {name!r}")
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError("device=cuda, but no CUDA device is available")
    return torch.device(name)


def _visible_devices(accelerator: str) -> int:
    """What ``devices=auto`` (or -1) means for ``accelerator`` on this machine."""
    if accelerator in ("gpu", "cuda", "auto") and torch.cuda.is_available():
        return torch.cuda.device_count()
    return 1


def trainer_devices(trainer: DictConfig) -> int:
    """The number of devices (ranks per node) a trainer config asks for."""
    devices: Any = trainer.get("devices", "auto")
    accelerator = str(trainer.get("accelerator", "auto"))
    if isinstance(devices, ListConfig | list | tuple):
        return len(devices)
    if isinstance(devices, str):
        text = devices.strip()
        if text in ("auto", "-1"):
            return _visible_devices(accelerator)
        if "," in text:  # a list of device ids, "0,1" or "0,"
            return len([d for d in text.split(",") if d.strip()])
        devices = int(text)
    devices = int(devices)
    return _visible_devices(accelerator) if devices == -1 else devices


def trainer_nodes(trainer: DictConfig) -> int:
    """The number of nodes a trainer config asks for."""
    return int(trainer.get("num_nodes", 1) or 1)
