"""Running ``python demo.py`` for the tests: a server process on a free port of 127.0.0.1,
and small HTTP helpers against it."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclass
class Server:
    """A running demo: its address, process and the lines it printed."""

    url: str
    process: subprocess.Popen
    output: list[str]

    def rss_bytes(self, peak: bool = False) -> int:
        """The server process's resident memory, or the most it has had (Linux /proc)."""
        status = Path(f"/proc/{self.process.pid}/status").read_text()
        key = "VmHWM" if peak else "VmRSS"
        return int(re.search(rf"{key}:\s+(\d+) kB", status).group(1)) * 1024

    def request(
        self,
        path: str,
        body: bytes | dict | list | None = None,
        timeout: float = 60,
        headers: dict[str, str] | None = None,
    ) -> tuple[int, dict]:
        """(status, JSON body) of a GET, or a POST of ``body`` (bytes as they are, anything
        else as JSON); posts to /api/generate are sent as application/json."""
        raw = body is None or isinstance(body, bytes)
        data = body if raw else json.dumps(body).encode()
        method = "GET" if data is None else "POST"
        req = urllib.request.Request(self.url + path, data=data, method=method)
        if not raw or path == "/api/generate":
            req.add_header("Content-Type", "application/json")
        for key, value in (headers or {}).items():
            req.add_header(key, value)
        try:
            with urllib.request.urlopen(req, timeout=timeout) as response:
                return response.status, json.loads(response.read() or b"{}")
        except urllib.error.HTTPError as err:
            return err.code, json.loads(err.read() or b"{}")

    def download(self, path: str) -> bytes:
        """The bytes of a GET (raises on an error status)."""
        with urllib.request.urlopen(self.url + path, timeout=60) as response:
            return response.read()

    def wait(self, job_id: str, timeout: float = 60) -> dict:
        """Poll a job until it is done or failed."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            status, job = self.request(f"/api/jobs/{job_id}")
            assert status == 200, job
            if job["state"] in ("done", "failed"):
                return job
            time.sleep(0.1)
        raise TimeoutError(f"job {job_id} still {job['state']} after {timeout} s")


@contextmanager
def demo_server(ckpt: Path, run_dir: Path, overrides: list[str] = ()) -> Iterator[Server]:
    """``python demo.py ckpt=<ckpt> demo.port=0 <overrides>`` until the block ends."""
    command = [
        sys.executable,
        str(ROOT / "demo.py"),
        f"ckpt={ckpt}",
        "demo.port=0",
        "device=cpu",
        f"hydra.run.dir={run_dir}",
        *overrides,
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "WANDB_MODE": "disabled"}
    process = subprocess.Popen(
        command, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    output: list[str] = []
    found: list[str] = []

    def read() -> None:
        for line in process.stdout:
            output.append(line)
            match = re.search(r"demo: serving (http://\S+?)/? ", line)
            if match:
                found.append(match.group(1))

    threading.Thread(target=read, daemon=True).start()
    end = time.monotonic() + 120
    while not found and process.poll() is None and time.monotonic() < end:
        time.sleep(0.1)
    if not found:
        process.kill()
        raise RuntimeError("demo.py did not start:\n" + "".join(output))
    try:
        yield Server(found[0], process, output)
    finally:
        process.terminate()
        try:
            process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            process.kill()
