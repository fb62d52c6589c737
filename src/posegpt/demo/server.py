"""The demo's web app: a static page (``static/``) and a small JSON API over a
:class:`posegpt.demo.state.Demo`.

    GET  /                                the page
    GET  /api/info                        actions, frame rate, limits, what sampling supports
    POST /api/upload                      raw bytes of an npz or BVH motion -> {id, frames, fps}
    POST /api/generate                    a JSON request (posegpt.demo.validation) -> 202 {job}
    GET  /api/jobs/<id>                   state, queue position, progress, error
    GET  /api/jobs/<id>/motion            joints of every sample for the 3D view
    GET  /api/jobs/<id>/samples.npz       the samples (posegpt.export.npz)
    GET  /api/jobs/<id>/<i>.bvh           sample i as BVH; <i>.<rig>.bvh: on the rig (demo.rig);
                                          <i>.glb: as glTF; <i>.gif: its rendering

Every refusal is ``{"error": message}``: 400 (a bad request), 403 (another site's page,
host name or no token), 404, 408 (a body slower than ``demo.body_timeout_s``), 413 (a
body over its size limit), 503 (busy) or 500 (a bug, logged); the page shows the message
as it is. Posts from another origin are refused. Which requests are answered:

- on a loopback address, those naming a loopback host (or one of ``demo.allowed_hosts``)
  in their Host header: a page whose name was rebound to 127.0.0.1 (DNS rebinding) names
  its own;
- on any other address (``demo.host=0.0.0.0``: the network), those carrying the token
  printed at start, as notebook servers do: in the address (``?token=...``, which the
  answer also sets as a cookie, so the page's own requests and downloads carry it), that
  cookie, or an ``Authorization: Bearer`` header; and with ``demo.allowed_hosts`` set,
  only those naming one of them or a loopback host. A browser sends a site's cookie only
  to that site, so a rebound name gets no token.
"""

from __future__ import annotations

import asyncio
import hashlib
import ipaddress
import json
import secrets
import socket
from collections.abc import Sequence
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
from posegpt.demo.validation import NotFound, RequestError, TimedOut, TooLarge
from posegpt.errors import ConfigError

STATIC = resources.files("posegpt.demo") / "static"
LOOPBACK = {"127.0.0.1", "localhost", "::1"}
MAX_REQUEST_BYTES = 1 << 20
MEDIA = {
    "npz": "application/octet-stream",
    "bvh": "text/plain",
    "glb": "model/gltf-binary",
    "gif": "image/gif",
}


def _error(message: str, status: int) -> JSONResponse:
    return JSONResponse({"error": message}, status_code=status)


async def _read_capped(request: Request, limit: int, what: str, seconds: float) -> bytes:
    """The request body, refused (TooLarge) past ``limit`` bytes, or (TimedOut) when it
    takes over ``seconds`` to arrive. A body up to 4x the limit is read to its end (and
    dropped), so that the client, still sending, gets the message rather than a reset
    connection; a larger one is cut off."""
    declared = request.headers.get("content-length", "")
    too_big = TooLarge(f"{what}: over the limit of {limit / 2**20:g} MiB")
    if declared.isdigit() and int(declared) > 4 * limit:
        raise too_big

    async def read() -> tuple[list[bytes], int]:
        chunks, size = [], 0
        async for chunk in request.stream():
            size += len(chunk)
            if size > 4 * limit:
                break
            if size <= limit:
                chunks.append(chunk)
        return chunks, size

    try:
        chunks, size = await asyncio.wait_for(read(), seconds)
    except asyncio.TimeoutError:
        raise TimedOut(
            f"{what}: the body took over {seconds:g} s to arrive (demo.body_timeout_s)"
        ) from None
    if size > limit:
        raise too_big
    return b"".join(chunks)


def _host(request: Request) -> str | None:
    """The host name a request's Host header names (None: a malformed one)."""
    try:
        return urlsplit("//" + request.headers.get("host", "")).hostname
    except ValueError:  # e.g. "[::1" (an unclosed IPv6 bracket)
        return None


def check_allowed_hosts(hosts: object) -> tuple[str, ...]:
    """``demo.allowed_hosts`` as lower-case host names or addresses (a ConfigError names
    the key and the entry)."""
    if isinstance(hosts, str) or not isinstance(hosts, Sequence):
        raise ConfigError(f"demo.allowed_hosts must be a list of host names, got {hosts!r}")
    names = []
    for entry in hosts:
        name = entry.strip().strip("[]").lower() if isinstance(entry, str) else ""
        try:
            ipaddress.ip_address(name)
        except ValueError:
            if not name or any(c in name for c in ":/@ "):
                raise ConfigError(
                    f"demo.allowed_hosts: {entry!r} is not a host name (a name or an "
                    "address, without a port)"
                ) from None
        names.append(name)
    return tuple(names)


class _Gate:
    """Who a server on ``host`` answers (see the module docstring): the Host check, and
    on a network address the token."""

    def __init__(self, host: str, allowed_hosts: Sequence[str], token: str | None) -> None:
        self.network = host not in LOOPBACK
        self.hosts = set(LOOPBACK) | set(check_allowed_hosts(allowed_hosts))
        self.check_host = not self.network or bool(allowed_hosts)
        self.named = "loopback host names" + (" and demo.allowed_hosts" if allowed_hosts else "")
        self.token = (token or secrets.token_urlsafe()) if self.network else None
        # named after the token, so that two demos' cookies on one machine coexist
        digest = hashlib.sha256(self.token.encode()).hexdigest()[:16] if self.token else ""
        self.cookie = f"posegpt_demo_{digest}"

    def refusal(self, request: Request) -> str | None:
        """Why a request is refused (None: it is answered)."""
        if self.check_host and _host(request) not in self.hosts:
            return f"refused: this server answers to {self.named} only"
        if self.token is None:
            return None
        bearer = request.headers.get("authorization", "").removeprefix("Bearer ")
        given = request.query_params.get("token") or request.cookies.get(self.cookie) or bearer
        if not secrets.compare_digest(given.encode(), self.token.encode()):
            return (
                "refused: no token or a wrong one; open the address the demo printed at "
                "start (with its ?token=)"
            )
        return None


def create_app(
    demo: Demo,
    host: str = "127.0.0.1",
    allowed_hosts: Sequence[str] = (),
    token: str | None = None,
) -> FastAPI:
    """The FastAPI app of a :class:`Demo` served on ``host`` (see the module docstring);
    on a network address every request needs ``token`` (None: a random one; the app's
    ``state.token``, printed by :func:`serve`)."""
    app = FastAPI(title="PoseGPT demo", docs_url=None, redoc_url=None, openapi_url=None)
    app.mount("/static", StaticFiles(directory=str(STATIC)), name="static")
    gate = _Gate(host, allowed_hosts, token)
    app.state.token = gate.token

    @app.middleware("http")
    async def same_site(request: Request, call_next: Any) -> Response:
        refusal = gate.refusal(request)
        if refusal is not None:
            return _error(refusal, 403)
        origin = request.headers.get("origin")
        foreign = origin is not None and urlsplit(origin).netloc != request.headers.get("host")
        if request.method == "POST" and foreign:
            return _error("refused: a request from another site's page", 403)
        response = await call_next(request)
        if gate.token is not None and "token" in request.query_params:
            response.set_cookie(gate.cookie, gate.token, httponly=True, samesite="strict")
        return response

    statuses = (
        (TooLarge, 413),
        (TimedOut, 408),
        (NotFound, 404),
        (RequestError, 400),
        (Busy, 503),
    )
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
            data = await _read_capped(request, limit, "upload", demo.settings.body_timeout_s)
            return await run_in_threadpool(demo.upload, data)

    @app.post("/api/generate", status_code=202)
    async def generate(request: Request) -> dict[str, Any]:
        kind = request.headers.get("content-type", "").split(";")[0].strip()
        if kind != "application/json":
            raise RequestError("send the request as JSON (Content-Type: application/json)")
        seconds = demo.settings.body_timeout_s
        data = await _read_capped(request, MAX_REQUEST_BYTES, "request", seconds)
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
    address once the socket listens (on a network address, first the one with the
    token)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as err:
        raise ConfigError(f"demo.host={host} demo.port={port}: cannot listen ({err})") from None
    sock.listen(256)  # connections made before uvicorn accepts wait in the backlog
    port = sock.getsockname()[1]
    shown = f"[{host}]" if family == socket.AF_INET6 else host
    if app.state.token is not None:
        name = socket.gethostname() if host in ("", "0.0.0.0", "::") else shown
        print(
            f"demo: requests from the network need the token: open "
            f"http://{name}:{port}/?token={app.state.token}",
            flush=True,
        )
    print(f"demo: serving http://{shown}:{port}/ (Ctrl-C stops)", flush=True)
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning", timeout_graceful_shutdown=2))
    server.run(sockets=[sock])
