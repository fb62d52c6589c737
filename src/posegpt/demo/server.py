"""The demo's web app: a static page (``static/``) and a small JSON API over a prior.

    GET  /                                the page
    GET  /api/info                        actions, frame rate, limits, what sampling supports
    POST /api/upload                      raw bytes of an npz or BVH motion -> {id, frames, fps}
    POST /api/generate                    a request (posegpt.demo.requests) -> 202 {job}
    GET  /api/jobs/<id>                   state, queue position, progress, error
    GET  /api/jobs/<id>/motion            joints of every sample for the 3D view
    GET  /api/jobs/<id>/samples.npz       the samples (posegpt.export.npz)
    GET  /api/jobs/<id>/samples/<i>.bvh   one sample as BVH; .gif: its rendering

Refusals are ``{"error": message}`` with 400 (a bad request), 404, 413 (an upload over the
size limit) or 503 (the queue is full); the page shows the message as it is.
"""

from __future__ import annotations

import json
import logging
import re
import socket
import threading
import uuid
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import torch
import uvicorn
from fastapi import FastAPI, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException

from posegpt.body.kinematics import forward_kinematics_matrix
from posegpt.body.skeleton import smpl_skeleton
from posegpt.data.retarget import Rig
from posegpt.demo.jobs import Busy, Job, JobQueue
from posegpt.demo.requests import Limits, Model, RequestError, parse_request
from posegpt.demo.uploads import parse_upload
from posegpt.errors import ConfigError
from posegpt.stages.generation import generate_motions, observed_clip
from posegpt.stages.prior import PriorStage
from posegpt.viz.samples import Motions, label_name, sample_stem, write_motions
from posegpt.viz.skeleton import render_animation

log = logging.getLogger(__name__)

JOB_ID = re.compile(r"[0-9a-f]{32}")
STATIC = resources.files("posegpt.demo") / "static"


@dataclass(frozen=True)
class Settings:
    """The server's limits, queue size, finished jobs kept, uploads kept, the rigs a BVH
    upload may have, and the device generation runs on."""

    limits: Limits
    queue_size: int = 4
    keep_results: int = 8
    keep_uploads: int = 8
    rigs: Mapping[str, Rig] | None = None
    device: str = "auto"


def motion_payload(motions: Motions) -> dict[str, Any]:
    """What the page draws: per sample its joints (T*24*3 floats, millimetre precision),
    label, frames, the label in force at each frame (an index into ``labels``) and its
    file stem; plus the frame rate and the skeleton's parents."""
    m = motions
    joints = forward_kinematics_matrix(m.rotmat, m.trans).numpy()
    samples = []
    for i in range(joints.shape[0]):
        frames = int(m.length[i])
        label = label_name(m.action[i], m.class_names)
        names = [label] * frames
        if m.frame_action is not None:
            names = [label_name(a, m.class_names) for a in m.frame_action[i, :frames]]
        labels = sorted(set(names), key=names.index)
        samples.append(
            {
                "label": label,
                "frames": frames,
                "joints": np.round(joints[i, :frames].astype(np.float64), 3).reshape(-1).tolist(),
                "labels": labels,
                "frame_label": [labels.index(n) for n in names],
                "stem": sample_stem(i, label),
            }
        )
    return {"fps": m.fps, "parents": list(smpl_skeleton().parents), "samples": samples}


class Demo:
    """The state behind the app: the prior, the generation queue and the uploads."""

    def __init__(
        self, module: PriorStage, stored: Mapping, settings: Settings, folder: Path
    ) -> None:
        self.module, self.stored, self.settings = module.eval(), stored, settings
        gpt = module.gpt
        self.model = Model(module.class_names, module.fps, bool(gpt.cond_dropout > 0))
        self.uploads: OrderedDict[str, tuple[torch.Tensor, torch.Tensor]] = OrderedDict()
        self._lock = threading.Lock()
        self._render_lock = threading.Lock()
        self.jobs = JobQueue(self.run, folder, settings.queue_size, settings.keep_results)

    def info(self) -> dict[str, Any]:
        """What the page needs to build its form."""
        limits = self.settings.limits
        trained = self.module.trained_frames or self.stored["data"]["seq_len"]
        return {
            "actions": self.model.class_names,
            "fps": self.model.fps,
            "guidance": self.model.guidance,
            "trained_seconds": trained / self.model.fps,
            "limits": {
                "max_frames": limits.max_frames,
                "max_seconds": limits.max_frames / self.model.fps,
                "max_samples": limits.max_samples,
                "max_actions": limits.max_actions,
                "max_upload_bytes": limits.max_upload_bytes,
            },
            "rigs": list(self.settings.rigs or {}),
        }

    def upload(self, data: bytes) -> dict[str, Any]:
        """Parse an upload, resample it to the prior's frame rate and keep it (the newest
        ``keep_uploads``); its id, frames and kind."""
        upload = parse_upload(
            data, self.settings.rigs or {}, self.settings.limits.max_unpacked_bytes
        )
        clip = observed_clip(upload.rot6d, upload.trans, upload.fps, self.model.fps, None, "upload")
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
        request.update(device=self.settings.device, observed_clip=clip)
        return self.jobs.submit(request)

    def run(self, job: Job) -> dict[str, Any]:
        """Generate a job's motions (the worker thread): its files and the page's payload."""
        request, clip = job.request, job.request["observed_clip"]
        observed = None
        if clip is not None:
            observed = tuple(x[: request["observed_frames"]] for x in clip)

        def progress(done: int, total: int) -> None:
            job.progress = 0.95 * done / total

        with torch.no_grad():
            motions = generate_motions(self.module, self.stored, request, observed, progress)
        write_motions(motions, job.folder, render="none", fmt="bvh")
        payload = json.dumps(motion_payload(motions)).encode()
        job.progress = 1.0
        return {"motions": motions, "payload": payload}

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

    def sample_file(self, job: Job, index: int, suffix: str) -> Path:
        """A finished job's sample ``index`` as BVH (written with it) or GIF (rendered on
        the first request, one rendering at a time)."""
        motions: Motions = job.result["motions"]
        if not 0 <= index < motions.rotmat.shape[0]:
            raise LookupError(f"sample {index}: this job has {motions.rotmat.shape[0]}")
        stem = sample_stem(index, label_name(motions.action[index], motions.class_names))
        path = job.folder / f"{stem}.{suffix}"
        if suffix == "gif":
            with self._render_lock:
                if not path.is_file():
                    self._render(motions, index, path)
        return path

    @staticmethod
    def _render(motions: Motions, index: int, path: Path) -> None:
        frames = int(motions.length[index])
        joints = forward_kinematics_matrix(
            motions.rotmat[index, :frames], motions.trans[index, :frames]
        )
        title: str | list[str] = label_name(motions.action[index], motions.class_names)
        if motions.frame_action is not None:
            title = [label_name(a, motions.class_names) for a in motions.frame_action[index]]
        render_animation(joints.numpy(), path, motions.fps, title=title[:frames])

    def close(self) -> None:
        """Stop the generation worker."""
        self.jobs.close()


def _error(message: str, status: int) -> JSONResponse:
    return JSONResponse({"error": message}, status_code=status)


async def _read_capped(request: Request, limit: int) -> bytes:
    """The request body, refused (RequestError, status 413) past ``limit`` bytes. A body up
    to 4x the limit is read to its end (and dropped), so that the client, still sending,
    gets the message rather than a reset connection; a larger one is cut off."""
    declared = request.headers.get("content-length", "")
    too_big = RequestError(f"upload: over the limit of {limit / 2**20:.0f} MiB")
    if declared.isdigit() and int(declared) > 4 * limit:
        raise too_big
    chunks, size = [], 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > 4 * limit:
            break
        if size <= limit:
            chunks.append(chunk)
    if size > limit:
        raise too_big
    return b"".join(chunks)


def create_app(demo: Demo) -> FastAPI:
    """The FastAPI app of a :class:`Demo` (see the module docstring for its routes)."""
    app = FastAPI(title="PoseGPT demo", docs_url=None, redoc_url=None, openapi_url=None)
    app.mount("/static", StaticFiles(directory=str(STATIC)), name="static")

    @app.exception_handler(RequestError)
    async def refused(request: Request, err: RequestError) -> JSONResponse:
        status = 413 if str(err).startswith("upload: over the limit") else 400
        return _error(str(err), status)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, err: StarletteHTTPException) -> JSONResponse:
        return _error(str(err.detail), err.status_code)

    @app.exception_handler(Busy)
    async def busy(request: Request, err: Busy) -> JSONResponse:
        return _error(str(err), 503)

    def job_of(job_id: str) -> Job:
        job = demo.jobs.get(job_id) if JOB_ID.fullmatch(job_id) else None
        if job is None:
            raise LookupError(f"no job {job_id[:40]!r} (finished jobs are kept a while)")
        return job

    @app.exception_handler(LookupError)
    async def missing(request: Request, err: LookupError) -> JSONResponse:
        return _error(str(err).strip("'\""), 404)

    @app.get("/")
    async def page() -> FileResponse:
        return FileResponse(str(STATIC / "index.html"), headers={"Cache-Control": "no-store"})

    @app.get("/api/info")
    async def info() -> dict[str, Any]:
        return demo.info()

    @app.post("/api/upload")
    async def upload(request: Request) -> dict[str, Any]:
        data = await _read_capped(request, demo.settings.limits.max_upload_bytes)
        return await run_in_threadpool(demo.upload, data)

    @app.post("/api/generate", status_code=202)
    async def generate(request: Request) -> dict[str, Any]:
        try:
            body = json.loads(await _read_capped(request, 1 << 20))
        except (json.JSONDecodeError, UnicodeDecodeError):
            raise RequestError("the request body is not JSON") from None
        return demo.status(demo.submit(body))

    @app.get("/api/jobs/{job_id}")
    async def status(job_id: str) -> dict[str, Any]:
        return demo.status(job_of(job_id))

    def finished(job_id: str) -> Job:
        job = job_of(job_id)
        if job.state != "done":
            raise LookupError(f"job {job_id}: {job.state}, no motion")
        return job

    @app.get("/api/jobs/{job_id}/motion")
    async def motion(job_id: str) -> Response:
        return Response(finished(job_id).result["payload"], media_type="application/json")

    @app.get("/api/jobs/{job_id}/samples.npz")
    async def samples(job_id: str) -> FileResponse:
        job = finished(job_id)
        return FileResponse(str(job.folder / "samples.npz"), filename="samples.npz")

    @app.get("/api/jobs/{job_id}/samples/{index}.{suffix}")
    def sample(job_id: str, index: int, suffix: str) -> FileResponse:
        if suffix not in ("bvh", "gif"):
            raise LookupError(f"no .{suffix[:10]} download (bvh or gif)")
        path = demo.sample_file(finished(job_id), index, suffix)
        return FileResponse(str(path), filename=path.name)

    return app


def serve(app: FastAPI, host: str, port: int) -> None:
    """Serve ``app`` on host:port (port 0: a free one) until interrupted, printing the
    address once the socket is bound."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as err:
        raise ConfigError(f"demo.host={host} demo.port={port}: cannot listen ({err})") from None
    sock.listen(256)  # connections made before uvicorn accepts wait in the backlog
    shown = f"[{host}]" if family == socket.AF_INET6 else host
    print(f"demo: serving http://{shown}:{sock.getsockname()[1]}/ (Ctrl-C stops)", flush=True)
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning", timeout_graceful_shutdown=2))
    server.run(sockets=[sock])
