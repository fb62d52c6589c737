"""Which rig ``sample.py`` and the demo write motions onto (:class:`RigTarget`), with which
reference BVH and which calibration.

- The rig: a name of ``conf/data/rig/`` (the files ``data/rig=<name>`` picks) or the path
  of a rig file of one's own; for the demo, by default the rig of the BVH library the prior
  was trained on (the checkpoint's ``data.rig``).
- The reference BVH (the rig's skeleton): given explicitly, else the rig file's
  ``reference`` key, else, for the rig the prior was trained on, the first BVH file of its
  library (``data.root``, sorted).
- The calibration: for the rig the prior was trained on (the same joints, axes and mode),
  the one its data was prepared with: the one its checkpoint stores (train.py keeps it
  there), else ``calibration-<rig>.json`` in the checkpoint's ``data.cache_dir`` (a
  checkpoint from before), or where that file is gone, pooled again from the library
  (deterministic: the same files give the same constants); where neither is there, a
  one-line error says so. Any other rig is calibrated from its reference clip alone, and a
  rig calibrated from its rest pose needs none.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from posegpt.data.bvh import read_bvh
from posegpt.data.bvh_library import BvhDataModule, bvh_files
from posegpt.data.calibration import RigCalibration
from posegpt.data.datamodule import build_datamodule
from posegpt.data.retarget import Rig, calibrate, rig_file_keys
from posegpt.errors import ConfigError
from posegpt.export.rig_bvh import RigTarget
from posegpt.utils.compose import CONF_DIR

log = logging.getLogger(__name__)

RIG_DIR = CONF_DIR / "data" / "rig"


def rig_keys(spec: str, key: str = "rig") -> dict[str, Any]:
    """The keys of the rig file ``spec`` names: ``conf/data/rig/<spec>.yaml``, or a path to
    a YAML rig file (``key``, the config key, names it in errors)."""
    path = Path(spec)
    if path.suffix not in (".yaml", ".yml"):
        path = RIG_DIR / f"{spec}.yaml"
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in RIG_DIR.glob("*.yaml")))
        raise ConfigError(
            f"{key}={spec}: no such rig (a rig of conf/data/rig/: {known}; or the path of a "
            "rig file)"
        )
    return rig_file_keys(path)


def trained_rig(data: Mapping[str, Any] | None) -> Rig | None:
    """The rig of the BVH library a data config reads (None: the data is not a BVH library)."""
    if not data or not isinstance(data.get("rig"), Mapping):
        return None
    return Rig.from_config(data["rig"])


def library_calibration(
    data: Mapping[str, Any], rig: Rig, where: str, stored: Mapping[str, Any] | None = None
) -> RigCalibration:
    """The calibration a BVH library's clips were prepared with (see the module docstring):
    ``stored``, the one the checkpoint keeps (its JSON form), where given."""
    if stored is not None:
        calibration = RigCalibration.from_json(stored, f"{where}: the checkpoint's calibration")
        calibration.check(rig.name, rig.key, f"{where}: the checkpoint's calibration")
        return calibration
    datamodule = build_datamodule(dict(data))
    if not isinstance(datamodule, BvhDataModule):
        raise ConfigError(f"{where}: data._target_ is not a BVH library, so it has no calibration")
    path = datamodule.calibration_path
    if path.is_file():
        calibration = RigCalibration.read(path)
        calibration.check(rig.name, rig.key, str(path))
        return calibration
    if not bvh_files(datamodule.root):
        raise ConfigError(
            f"{where}: the calibration of rig {rig.name!r} the prior was trained with is "
            f"unavailable: no {path}, and no BVH files under data.root={datamodule.root} to "
            "pool it from again"
        )
    log.info("rig %r: %s is gone; pooling the calibration again from the library", rig.name, path)
    return datamodule.library_calibration()


def rig_target(
    rig: str | Mapping[str, Any],
    reference: str | None,
    data: Mapping[str, Any] | None,
    key: str = "rig",
    calibration: Mapping[str, Any] | None = None,
) -> RigTarget:
    """The :class:`RigTarget` of ``rig`` (a rig name or path, or a rig's keys) for a prior
    trained on ``data`` (its data config; None: unknown), with the reference BVH
    ``reference`` (None: chosen as the module docstring says) and the ``calibration`` its
    checkpoint stored (JSON form; None: found as the module docstring says); ``key`` names
    the config key in errors."""
    keys = rig_keys(rig, key) if isinstance(rig, str) else dict(rig)
    target = Rig.from_config(keys)
    trained = trained_rig(data)
    same = trained is not None and trained.key == target.key
    reference = reference or keys.get("reference")
    if reference is None and same:
        reference = next(iter(bvh_files(data["root"])), None)
    if reference is None:
        raise ConfigError(
            f"{key}={target.name}: no reference BVH of the rig (its skeleton): give "
            f"{key}_reference=<a BVH file of the rig>, or set reference: in its rig file"
        )
    where = f"{key}={target.name}"
    if not isinstance(reference, str | Path):
        raise ConfigError(f"{where}: reference must be the path of a BVH file, got {reference!r}")
    motion = read_bvh(reference)
    target.check(motion)
    constants = None
    if target.calibrate == "motion":
        if same:
            constants = library_calibration(data, target, where, calibration)
        else:
            log.info("%s: calibrated from its reference %s alone", where, reference)
            constants = calibrate(motion, target)
    return RigTarget(target, motion, constants)
