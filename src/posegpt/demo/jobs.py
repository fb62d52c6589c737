"""The demo's generation queue: one worker thread runs jobs off the request threads.

A request becomes a :class:`Job` in a bounded queue; when the queue is full it is refused
at once (:class:`Busy`), so a burst of requests costs memory for at most ``size`` queued
jobs. Finished jobs are kept for their downloads, the newest ``keep`` of them; an older
one's files are deleted when it is dropped.
"""

from __future__ import annotations

import logging
import queue
import shutil
import threading
import time
import uuid
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from posegpt.errors import PosegptError

log = logging.getLogger(__name__)


class Busy(Exception):
    """The queue is full: the request is refused, to be sent again later."""


@dataclass
class Job:
    """One generation: its request, files folder, state (queued, running, done or failed),
    progress in [0, 1], error message, result (what the runner returned), seconds it ran,
    and whether it was dropped (its files are gone or going)."""

    request: dict[str, Any]
    folder: Path
    id: str
    state: str = "queued"
    progress: float = 0.0
    error: str | None = None
    result: Any = None
    seconds: float | None = None
    dropped: bool = False


class JobQueue:
    """Runs ``run(job)`` for each submitted job on one worker thread; ``run`` reports
    progress by setting ``job.progress`` and returns the job's result."""

    def __init__(self, run: Callable[[Job], Any], folder: Path, size: int, keep: int) -> None:
        self._run = run
        self._folder = folder
        self._queue: queue.Queue[Job | None] = queue.Queue(maxsize=size)
        self._jobs: OrderedDict[str, Job] = OrderedDict()
        self._lock = threading.Lock()
        self._keep = keep
        self._closed = False
        self._worker = threading.Thread(target=self._work, name="demo-generation", daemon=True)
        self._worker.start()

    def submit(self, request: dict[str, Any]) -> Job:
        """Queue a job, or raise Busy when ``size`` jobs already wait (or the server stops)."""
        job_id = uuid.uuid4().hex
        job = Job(request, self._folder / job_id, job_id)
        with self._lock:
            if self._closed:
                raise Busy("the server is stopping")
            try:
                self._queue.put_nowait(job)
            except queue.Full:
                raise Busy(
                    f"busy: {self._queue.maxsize} requests are already waiting; "
                    "try again in a moment"
                ) from None
            self._jobs[job.id] = job
        return job

    def get(self, job_id: str) -> Job | None:
        """The job of an id, while it is kept."""
        with self._lock:
            return self._jobs.get(job_id)

    def position(self, job: Job) -> int:
        """Jobs queued before ``job`` (0 when it is next, running or finished)."""
        with self._lock:
            queued = [j for j in self._jobs.values() if j.state == "queued"]
        return queued.index(job) if job in queued else 0

    def close(self, timeout: float = 5.0) -> None:
        """Refuse new jobs, fail the queued ones and stop the worker after the job it runs
        (waiting at most ``timeout`` seconds: it is a daemon thread)."""
        with self._lock:
            self._closed = True
            while not self._queue.empty():
                job = self._queue.get_nowait()
                job.error, job.state = "the server stopped", "failed"
            self._queue.put_nowait(None)
        self._worker.join(timeout=timeout)

    def _work(self) -> None:
        while (job := self._queue.get()) is not None:
            job.state = "running"
            start = time.perf_counter()
            try:
                job.result = self._run(job)
                job.state = "done"
            except PosegptError as err:
                job.error, job.state = str(err), "failed"
            except Exception as err:  # a bug: the server logs it and goes on serving
                log.exception("demo: job %s failed", job.id)
                job.error, job.state = f"internal error: {type(err).__name__}: {err}", "failed"
            job.seconds = time.perf_counter() - start
            self._forget_old()

    def _forget_old(self) -> None:
        """Drop the finished jobs past the newest ``keep``; their files are deleted outside
        the lock (the request threads take it)."""
        with self._lock:
            finished = [j for j in self._jobs.values() if j.state in ("done", "failed")]
            dropped = finished[: max(0, len(finished) - self._keep)]
            for job in dropped:
                job.dropped = True
                del self._jobs[job.id]
        for job in dropped:
            shutil.rmtree(job.folder, ignore_errors=True)
