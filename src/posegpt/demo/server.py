"""The demo's web app: a static page (``static/``) and a small JSON API over a
:class:`posegpt.demo.state.Demo`.

    GET  /                                the page
    GET  /api/info                        actions, frame rate, limits, what sampling supports
    POST /api/upload                      raw bytes of an npz or BVH motion -> {id, frames, fps}
    POST /api/generate                    a JSON request (posegpt.demo.validation) -> 202 {job}
    GET  /api/jobs/<id>                   state, queue position, progress, error
    GET  /api/jobs/<id>/motion            joints of every sample for the 3D view
    GET  /api/jobs/<id>/samples.npz       the samples (posegpt.export.npz)
    GET  /api/jobs/<id>/<i>.bvh           sample i as BVH; <i>.gif: its rendering

Every refusal is ``{"error": message}``: 400 (a bad request), 403 (another site's page
or host name), 404, 413 (a body over its size limit), 503 (busy) or 500 (a bug, logged);
the page shows the message as it is. Posts from another origin, and on a loopback
address requests naming another host (DNS rebinding), are refused.
"""

from __future__ import annotations

import json
import socket
from importlib import resources
from typing import Any
from urllib.parse import urlsplit

import uvicorn
from fastapi import FastAPI, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException

from posegpt.demo.jobs import Busy
from posegpt.demo.state import Demo
from posegpt.demo.validation import NotFound, RequestError, TooLarge
from posegpt.errors import ConfigError

STATIC = resources.files("posegpt.demo") / "static"
LOOPBACK = {"127.0.0.1", "localhost", "::1"}
MAX_REQUEST_BYTES = 1 << 20
MEDIA = {"npz": "application/octet-stream", "bvh": "text/plain", "gif": "image/gif"}


def _error(message: str, status: int) -> JSONResponse:
    return JSONResponse({"error": message}, status_code=status)


async def _read_capped(request: Request, limit: int, what: str) -> bytes:
    """The request body, refused (TooLarge) past ``limit`` bytes. A body up to 4x the
    limit is read to its end (and dropped), so that the client, still sending, gets the
    message rather than a reset connection; a larger one is cut off."""
    declared = request.headers.get("content-length", "")
    too_big = TooLarge(f"{what}: over the limit of {limit / 2**20:g} MiB")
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


def _host_allowed(request: Request, loopback_only: bool) -> bool:
    """Whether the Host header names this machine (checked when bound to loopback)."""
    if not loopback_only:
        return True
    try:
        host = urlsplit("//" + request.headers.get("host", "")).hostname
    except ValueError:  # e.g. "[::1" (an unclosed IPv6 bracket)
        return False
    return host in LOOPBACK


def create_app(demo: Demo, host: str = "127.0.0.1") -> FastAPI:
    """The FastAPI app of a :class:`Demo` served on ``host`` (see the module docstring)."""
    app = FastAPI(title="PoseGPT demo", docs_url=None, redoc_url=None, openapi_url=None)
    app.mount("/static", StaticFiles(directory=str(STATIC)), name="static")
    loopback_only = host in LOOPBACK

    @app.middleware("http")
    async def same_site(request: Request, call_next: Any) -> Response:
        if not _host_allowed(request, loopback_only):
            return _error("refused: this server answers to its loopback address only", 403)
        origin = request.headers.get("origin")
        foreign = origin is not None and urlsplit(origin).netloc != request.headers.get("host")
        if request.method == "POST" and foreign:
            return _error("refused: a request from another site's page", 403)
        return await call_next(request)

    statuses = ((TooLarge, 413), (NotFound, 404), (RequestError, 400), (Busy, 503))
    for kind, status in statuses:

        async def refused(request: Request, err: Exception, status: int = status) -> JSONResponse:
            return _error(str(err), status)

        app.add_exception_handler(kind, refused)

    @app.exception_handler(HTTPException)
    async def http_error(request: Request, err: HTTPException) -> JSONResponse:
        return _error(str(err.detail), err.status_code)

    @app.exception_handler(Exception)
    async def bug(request: Request, err: Exception) -> JSONResponse:  # uvicorn logs it
        return _error(f"internal error: {type(err).__name__} (the server log has it)", 500)

    @app.get("/")
    async def page() -> FileResponse:
        return FileResponse(str(STATIC / "index.html"), headers={"Cache-Control": "no-store"})

    @app.get("/api/info")
    async def info() -> dict[str, Any]:
        return demo.info()

    @app.post("/api/upload")
    async def upload(request: Request) -> dict[str, Any]:
        limit = demo.settings.limits.max_upload_bytes
        with demo.upload_slot():
            data = await _read_capped(request, limit, "upload")
            return await run_in_threadpool(demo.upload, data)

    @app.post("/api/generate", status_code=202)
    async def generate(request: Request) -> dict[str, Any]:
        kind = request.headers.get("content-type", "").split(";")[0].strip()
        if kind != "application/json":
            raise RequestError("send the request as JSON (Content-Type: application/json)")
        data = await _read_capped(request, MAX_REQUEST_BYTES, "request")
        try:
            body = json.loads(data)
        except (ValueError, RecursionError):  # JSONDecodeError, bad UTF-8, huge integers
            raise RequestError("the request body is not JSON (or nests too deep)") from None
        return demo.status(demo.submit(body))

    @app.get("/api/jobs/{job_id}")
    async def status(job_id: str) -> dict[str, Any]:
        return demo.status(demo.job(job_id))

    @app.get("/api/jobs/{job_id}/motion")
    async def motion(job_id: str) -> Response:
        payload = demo.finished(job_id).result["payload"]
        return Response(payload, media_type="application/json")

    @app.get("/api/jobs/{job_id}/{name}")
    def download(job_id: str, name: str) -> Response:  # a thread: a GIF renders on demand
        data, filename = demo.download(job_id, name)
        media = MEDIA[filename.rpartition(".")[2]]
        disposition = f'attachment; filename="{filename}"'
        return Response(data, media_type=media, headers={"Content-Disposition": disposition})

    return app


def serve(app: FastAPI, host: str, port: int) -> None:
    """Serve ``app`` on host:port (port 0: a free one) until interrupted, printing the
    address once the socket listens."""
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
