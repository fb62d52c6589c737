"""The body of ``python demo.py``: serve the demo page over a trained prior and its VQ."""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, ListConfig

from posegpt.data.calibration import RigCalibration
from posegpt.data.retarget import Rig
from posegpt.demo.prior_choice import demo_checkpoint
from posegpt.demo.server import check_allowed_hosts, create_app, serve
from posegpt.demo.state import Demo, Settings
from posegpt.demo.validation import Limits, check_positive_number
from posegpt.errors import CheckpointError, ConfigError, PosegptError, report_user_errors
from posegpt.export.rig_bvh import RigTarget
from posegpt.export.rig_choice import rig_target
from posegpt.stages.loading import load_stage
from posegpt.stages.prior import PriorStage
from posegpt.utils.checkpoint_io import stored_calibration
from posegpt.utils.config import to_primitive
from posegpt.utils.device import resolve_device

log = logging.getLogger(__name__)


def demo_settings(cfg: DictConfig) -> Settings:
    """The server's settings from ``cfg.demo`` (limits checked, rigs read)."""
    d = cfg.demo
    for key in ("max_upload_mb", "max_unpacked_mb"):
        check_positive_number(key, d[key])
    limits = Limits(
        max_frames=d.max_frames,
        max_samples=d.max_samples,
        max_actions=d.max_actions,
        max_upload_bytes=int(d.max_upload_mb * 2**20),
        max_unpacked_bytes=int(d.max_unpacked_mb * 2**20),
    )
    rigs = {name: Rig.from_config(rig) for name, rig in to_primitive(d.rigs).items()}
    calibrations = demo_calibrations(to_primitive(d.get("calibrations")) or {}, rigs)
    return Settings(
        limits,
        d.queue_size,
        d.keep_results,
        d.keep_uploads,
        rigs,
        cfg.device,
        d.body_timeout_s,
        calibrations,
    )


def demo_calibrations(
    paths: Mapping[str, Any], rigs: Mapping[str, Rig]
) -> dict[str, RigCalibration]:
    """The library calibrations of ``demo.calibrations`` (rig name -> the calibration file
    preparing that rig's data wrote), checked against the rigs; a rig whose file is absent
    is calibrated from each upload alone."""
    out = {}
    for name, path in paths.items():
        if name not in rigs:
            raise ConfigError(
                f"demo.calibrations.{name}: no such rig in demo.rigs ({', '.join(rigs)})"
            )
        if path is None or not Path(path).is_file():
            log.info(
                "demo: no calibration file for rig %r (%s): uploads calibrate alone", name, path
            )
            continue
        calibration = RigCalibration.read(path)
        calibration.check(name, rigs[name].key, f"demo.calibrations.{name}={path}")
        out[name] = calibration
    return out


def demo_rig(
    cfg: DictConfig,
    data: Mapping[str, Any] | None,
    calibration: Mapping[str, Any] | None = None,
) -> RigTarget | None:
    """The rig whose BVH files the demo offers beside the SMPL skeleton's, for a prior
    trained on ``data`` (with the ``calibration`` its checkpoint stores, if any):
    ``demo.rig``, else the rig of the BVH library it was trained on (None, said in one
    line, where it cannot be written: no reference, no calibration)."""
    rig, reference = cfg.demo.get("rig"), cfg.demo.get("rig_reference")
    if rig is not None:
        return rig_target(str(rig), reference, data, key="demo.rig", calibration=calibration)
    if not data or not isinstance(data.get("rig"), Mapping):
        return None
    try:
        return rig_target(data["rig"], reference, data, key="demo.rig", calibration=calibration)
    except PosegptError as err:
        log.warning("demo: no BVH downloads of the prior's rig: %s", err)
        return None


@report_user_errors
def demo(cfg: DictConfig) -> None:
    """Load the prior (``ckpt``, ``run`` or the newest quickstart run) and serve the page
    on ``demo.host``:``demo.port`` until interrupted."""
    settings = demo_settings(cfg)
    hosts = cfg.demo.allowed_hosts
    hosts = check_allowed_hosts(list(hosts) if isinstance(hosts, ListConfig) else hosts)
    ckpt = demo_checkpoint(cfg.get("ckpt"), cfg.get("run"), cfg.paths.log_dir)
    module, stored = load_stage(str(ckpt))
    if not isinstance(module, PriorStage):
        raise CheckpointError(
            f"{ckpt}: a {type(module).__name__} checkpoint; the demo serves a stage=prior one"
        )
    module = module.to(resolve_device(cfg.device))
    log.info("demo: serving the prior %s", ckpt)
    rig = demo_rig(cfg, stored.get("data"), stored_calibration(ckpt))
    server = Demo(module, stored, settings, Path(cfg.paths.output_dir) / "jobs", rig)
    try:
        serve(create_app(server, cfg.demo.host, hosts), cfg.demo.host, cfg.demo.port)
    finally:
        server.close()
