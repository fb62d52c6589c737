"""What the demo server holds: the prior, the generation queue, the uploads, and the
files and payloads of finished requests (:class:`Demo`); the web app is
:mod:`posegpt.demo.server`."""

from __future__ import annotations

import json
import math
import os
import shutil
import threading
import uuid
from collections import OrderedDict
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from posegpt.body.kinematics import forward_kinematics_matrix
from posegpt.body.skeleton import smpl_skeleton
from posegpt.data.calibration import RigCalibration
from posegpt.data.retarget import Rig
from posegpt.demo.jobs import Busy, Job, JobQueue
from posegpt.demo.uploads import parse_upload
from posegpt.demo.validation import (
    Limits,
    Model,
    NotFound,
    RequestError,
    check_positive_number,
    check_positive_whole,
    parse_request,
)
from posegpt.export.gltf import glb_bytes
from posegpt.export.rig_bvh import RigTarget
from posegpt.stages.generation import generate_motions, observed_clip
from posegpt.stages.prior import PriorStage
from posegpt.viz.samples import (
    Motions,
    label_name,
    motion_clip,
    sample_stem,
    sample_title,
    write_motions,
)
from posegpt.viz.skeleton import render_animation

# Uploads parsed at once (each may be an 8 MB BVH to retarget); more are refused as busy.
PARSING_AT_ONCE = 2


@dataclass(frozen=True)
class Settings:
    """The server's limits, queue size, finished jobs kept, uploads kept, the rigs a BVH
    upload may have, the device generation runs on, the seconds a request body may take
    to arrive, and the library calibrations of the rigs that have one (``conf/demo.yaml``)."""

    limits: Limits
    queue_size: int
    keep_results: int
    keep_uploads: int
    rigs: Mapping[str, Rig]
    device: str
    body_timeout_s: float
    calibrations: Mapping[str, RigCalibration] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for key in ("queue_size", "keep_results", "keep_uploads"):
            check_positive_whole(key, getattr(self, key))
        check_positive_number("body_timeout_s", self.body_timeout_s)


def motion_payload(motions: Motions, joints: torch.Tensor, observed: int) -> dict[str, Any]:
    """What the page draws of motions and their joints (N, T, 24, 3): per sample its
    joints (T*24*3 floats, millimetre precision), label, frames, the label in force at each
    frame (an index into ``labels``) and its file stem; plus the frame rate, the skeleton's
    parents and the observed frames the motions start with."""
    m = motions
    joints = joints.numpy().astype(np.float64)
    samples = []
    for i in range(joints.shape[0]):
        frames = int(m.length[i])
        label = label_name(m.action[i], m.class_names)
        title = sample_title(m, i)
        names = title if isinstance(title, list) else [title] * frames
        labels = sorted(set(names), key=names.index)
        samples.append(
            {
                "label": label,
                "frames": frames,
                "joints": np.round(joints[i, :frames], 3).reshape(-1).tolist(),
                "labels": labels,
                "frame_label": [labels.index(n) for n in names],
                "stem": sample_stem(i, label),
            }
        )
    parents = list(smpl_skeleton().parents)
    return {"fps": m.fps, "parents": parents, "observed": observed, "samples": samples}


class Demo:
    """The state behind the app: the prior, the generation queue and the uploads; with a
    ``rig``, every sample is also offered as a BVH file of that rig."""

    def __init__(
        self,
        module: PriorStage,
        stored: Mapping,
        settings: Settings,
        folder: Path,
        rig: RigTarget | None = None,
    ) -> None:
        self.module, self.stored, self.settings = module.eval(), stored, settings
        self.rig = rig
        gpt = module.gpt
        self.model = Model(
            module.class_names,
            module.fps,
            bool(gpt.cond_dropout > 0),
            tuple(module.style_names),
            bool(gpt.style_dropout > 0),
        )
        self.uploads: OrderedDict[str, tuple[torch.Tensor, torch.Tensor]] = OrderedDict()
        self._lock = threading.Lock()
        self._parsing = threading.BoundedSemaphore(PARSING_AT_ONCE)
        self._rendering = threading.Lock()
        self.jobs = JobQueue(self.run, folder, settings.queue_size, settings.keep_results)

    def info(self) -> dict[str, Any]:
        """What the page needs to build its form."""
        limits = self.settings.limits
        trained = self.module.trained_frames or self.stored["data"]["seq_len"]
        return {
            "actions": self.model.class_names,
            "fps": self.model.fps,
            "guidance": self.model.guidance,
            "styles": list(self.model.style_names),
            "style_guidance": self.model.style_guidance,
            "trained_seconds": trained / self.model.fps,
            "limits": {
                "max_frames": limits.max_frames,
                "max_seconds": limits.max_frames / self.model.fps,
                "max_samples": limits.max_samples,
                "max_actions": limits.max_actions,
                "max_upload_bytes": limits.max_upload_bytes,
            },
            "rigs": list(self.settings.rigs),
            "rig_download": None if self.rig is None else self.rig.rig.name,
        }

    @contextmanager
    def upload_slot(self) -> Iterator[None]:
        """One of :data:`PARSING_AT_ONCE` places to receive and parse an upload in (Busy
        when none is free), taken before its body is read (which the server gives
        ``body_timeout_s`` to arrive, so a slow client holds a place only that long)."""
        if not self._parsing.acquire(blocking=False):
            raise Busy("busy: other uploads are being read; try again in a moment")
        try:
            yield
        finally:
            self._parsing.release()

    def frames_to_keep(self, fps: float | None) -> int:
        """The first frames of an upload at ``fps`` (None: the prior's) that can start a
        request: those that resample to ``max_frames`` at the prior's frame rate, and the
        one after them (the last ones are interpolated towards it)."""
        source_fps = fps or self.model.fps
        return math.ceil(self.settings.limits.max_frames * source_fps / self.model.fps) + 1

    def upload(self, data: bytes) -> dict[str, Any]:
        """Parse an upload, keep the frames that can start a request (at most
        ``max_frames`` at the prior's frame rate, cut before a BVH is retargeted and before
        resampling, copied so that the rest is freed) and remember it (the newest
        ``keep_uploads``); its id, frames and kind."""
        limits = self.settings.limits
        upload = parse_upload(
            data,
            self.settings.rigs,
            limits.max_unpacked_bytes,
            self.frames_to_keep,
            self.settings.calibrations,
        )
        clip = observed_clip(upload.rot6d, upload.trans, upload.fps, self.model.fps, None, "")
        clip = tuple(x[: limits.max_frames].clone() for x in clip)
        upload_id = uuid.uuid4().hex
        with self._lock:
            self.uploads[upload_id] = clip
            while len(self.uploads) > self.settings.keep_uploads:
                self.uploads.popitem(last=False)
        frames = int(clip[0].shape[0])
        return {"id": upload_id, "frames": frames, "fps": self.model.fps, "kind": upload.kind}

    def submit(self, body: Any) -> Job:
        """Check a request and queue it (RequestError, Busy)."""
        clip = None
        if isinstance(body, dict) and body.get("observed") is not None:
            with self._lock:
                clip = self.uploads.get(str(body["observed"]))
            if clip is None:
                raise RequestError("observed: no such upload (upload the file again)")
        frames = None if clip is None else int(clip[0].shape[0])
        request = parse_request(body, self.model, self.settings.limits, frames)
        if clip is not None:  # the job holds only the frames it continues
            clip = tuple(x[: request["observed_frames"]].clone() for x in clip)
        request.update(device=self.settings.device, observed_clip=clip)
        return self.jobs.submit(request)

    def run(self, job: Job) -> dict[str, Any]:
        """Generate a job's motions (the worker thread): its files and the page's payload."""
        request = job.request
        observed = request.pop("observed_clip")

        def progress(done: int, total: int) -> None:
            job.progress = 0.95 * done / total

        with torch.no_grad():
            motions = generate_motions(
                self.module, self.stored, request, request["sampling"], observed, progress
            )
        write_motions(motions, job.folder, render="none", fmt="bvh", rig=self.rig)
        start = 0 if observed is None else int(observed[0].shape[0])
        joints = forward_kinematics_matrix(motions.rotmat, motions.trans)
        payload = json.dumps(motion_payload(motions, joints, start)).encode()
        job.progress = 1.0
        return {"motions": motions, "joints": joints, "payload": payload}

    def status(self, job: Job) -> dict[str, Any]:
        """A job's state as the page polls it."""
        out = {"id": job.id, "state": job.state, "progress": round(job.progress, 3)}
        if job.state == "queued":
            out["position"] = self.jobs.position(job)
        if job.error is not None:
            out["error"] = job.error
        if job.seconds is not None:
            out["seconds"] = round(job.seconds, 2)
        return out

    def job(self, job_id: str) -> Job:
        """The job of an id, while it is kept (NotFound otherwise)."""
        job = self.jobs.get(job_id)
        if job is None:
            raise NotFound(f"no job {job_id[:40]!r} (finished jobs are kept a while)")
        return job

    def finished(self, job_id: str) -> Job:
        """A done job of an id (NotFound otherwise)."""
        job = self.job(job_id)
        if job.state != "done":
            raise NotFound(f"job {job_id}: {job.state}, no motion")
        return job

    def download(self, job_id: str, name: str) -> tuple[bytes, str]:
        """The bytes and file name of a finished job's ``samples.npz``, or of sample
        ``<i>.bvh`` (written with it; with a rig also ``<i>.<rig>.bvh``), ``<i>.glb``
        (glTF binary, made on each request: a few milliseconds) or ``<i>.gif`` (rendered
        on the first request, one rendering at a time: Busy while another runs)."""
        job = self.finished(job_id)
        if name == "samples.npz":
            return self._read(job, job.folder / name), name
        index, _, suffix = name.partition(".")
        motions: Motions = job.result["motions"]
        count = motions.rotmat.shape[0]
        suffixes = ("bvh", "glb", "gif")
        if self.rig is not None:
            suffixes = (*suffixes, f"{self.rig.rig.name}.bvh")
        if suffix not in suffixes or not index.isdigit():
            shown = ", ".join(f"<i>.{s}" for s in suffixes)
            raise NotFound(f"no download {name[:40]!r} (samples.npz, {shown})")
        if int(index) >= count:
            raise NotFound(f"sample {index}: this job has {count}")
        if suffix == "glb":
            clip = motion_clip(motions, int(index))
            return glb_bytes([clip], motions.fps), f"{clip.name}.glb"
        stem = sample_stem(int(index), label_name(motions.action[int(index)], motions.class_names))
        path = job.folder / f"{stem}.{suffix}"
        if suffix == "gif" and not path.is_file():
            if not self._rendering.acquire(blocking=False):
                raise Busy("busy: another GIF is being rendered; try again in a moment")
            try:
                if not path.is_file():
                    self._render(job, int(index), path)
            finally:
                self._rendering.release()
        return self._read(job, path), path.name

    @staticmethod
    def _gone(job: Job) -> NotFound:
        """The answer for a dropped job's file (its folder, which a rendering may have
        made again, is removed)."""
        shutil.rmtree(job.folder, ignore_errors=True)
        return NotFound(f"job {job.id}: its files were dropped (finished jobs are kept a while)")

    def _read(self, job: Job, path: Path) -> bytes:
        """A job file's bytes, unless the job was dropped meanwhile."""
        try:
            data = path.read_bytes()
        except OSError:
            data = None
        if job.dropped or data is None:
            raise self._gone(job)
        return data

    def _render(self, job: Job, index: int, path: Path) -> None:
        """Render sample ``index``'s GIF to a temporary file, then move it into place, so
        that no request reads a half-written one."""
        motions: Motions = job.result["motions"]
        joints = job.result["joints"][index, : int(motions.length[index])]
        partial = path.with_name(f"{path.stem}.partial.gif")
        try:
            render_animation(
                joints.numpy(), partial, motions.fps, title=sample_title(motions, index)
            )
            os.replace(partial, path)
        except OSError:
            if job.dropped:
                raise self._gone(job) from None
            raise

    def close(self) -> None:
        """Stop the generation worker."""
        self.jobs.close()
