"""A bounded pool of background jobs with progress, per-job folders and expiry.

Each job runs a callable in a :class:`concurrent.futures.ThreadPoolExecutor` of a
fixed size, in a fresh folder with a generated name under the manager's root. The
callable gets the job's folder and a ``progress(fraction, message)`` function and
returns a dict of results. Finished jobs older than ``ttl`` seconds are deleted with
their folders; at most ``max_pending`` jobs wait or run at once (more are refused).
"""

from __future__ import annotations

import secrets
import shutil
import threading
import time
import traceback
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import DanceGraphError

__all__ = ["Job", "JobManager", "QueueFullError"]

JobFn = Callable[[Path, Callable[[float, str], None]], dict[str, Any]]


class QueueFullError(DanceGraphError):
    """Too many jobs are waiting or running; try again later."""


@dataclass
class Job:
    """One background job (the fields are read by the status endpoint)."""

    id: str
    kind: str
    folder: Path
    status: str = "queued"          # queued | running | done | error
    progress: float = 0.0
    message: str = "queued"
    result: dict[str, Any] = field(default_factory=dict)
    error: str | None = None
    created: float = field(default_factory=time.time)
    finished: float | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    def status_dict(self) -> dict[str, Any]:
        """A JSON-ready snapshot (no server paths)."""
        return {"id": self.id, "kind": self.kind, "status": self.status,
                "progress": round(float(self.progress), 4), "message": self.message,
                "error": self.error, "created": self.created, "finished": self.finished,
                **{k: v for k, v in self.meta.items() if not k.startswith("_")}}


class JobManager:
    """Run jobs in a bounded thread pool, each in its own generated folder.

    Parameters
    ----------
    root : Path
        Folder holding one sub-folder per job (created if missing).
    workers : int
        Jobs running at once.
    max_pending : int
        Jobs queued or running at once; :meth:`submit` raises
        :class:`QueueFullError` beyond it.
    ttl : float
        Seconds a finished job (and its folder) is kept.
    max_jobs : int
        Finished jobs kept at most (the oldest go first).

    Examples
    --------
    >>> jm = JobManager(Path("/tmp/jobs"), workers=2)            # doctest: +SKIP
    >>> job = jm.submit("dance", lambda folder, progress: {})    # doctest: +SKIP
    """

    def __init__(self, root: Path, *, workers: int = 2, max_pending: int = 64,
                 ttl: float = 3600.0, max_jobs: int = 200) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.workers = int(workers)
        self.max_pending = int(max_pending)
        self.ttl = float(ttl)
        self.max_jobs = int(max_jobs)
        self._pool = ThreadPoolExecutor(max_workers=self.workers,
                                        thread_name_prefix="dancegraph-job")
        self._jobs: dict[str, Job] = {}
        self._lock = threading.Lock()

    # -- public -------------------------------------------------------------------------
    def submit(self, kind: str, fn: JobFn, *, meta: dict[str, Any] | None = None) -> Job:
        """Queue ``fn(folder, progress)``; returns the new :class:`Job` at once."""
        self.cleanup()
        with self._lock:
            pending = sum(j.status in ("queued", "running") for j in self._jobs.values())
            if pending >= self.max_pending:
                raise QueueFullError(f"{pending} jobs are already waiting; try again later")
            job_id = secrets.token_hex(8)
            folder = self.root / job_id
            folder.mkdir()
            job = Job(id=job_id, kind=kind, folder=folder, meta=dict(meta or {}))
            self._jobs[job_id] = job
        self._pool.submit(self._run, job, fn)
        return job

    def get(self, job_id: str) -> Job | None:
        """The job called ``job_id`` or None (unknown or expired)."""
        with self._lock:
            return self._jobs.get(job_id)

    def jobs(self) -> list[Job]:
        """All known jobs, oldest first."""
        with self._lock:
            return sorted(self._jobs.values(), key=lambda j: j.created)

    def wait(self, job_id: str, timeout: float = 60.0) -> Job:
        """Block until the job finishes (for tests and scripts)."""
        end = time.monotonic() + timeout
        while True:
            job = self.get(job_id)
            if job is None:
                raise KeyError(job_id)
            if job.status in ("done", "error"):
                return job
            if time.monotonic() > end:
                raise TimeoutError(f"job {job_id} still {job.status} after {timeout} s")
            time.sleep(0.05)

    def cleanup(self, now: float | None = None) -> list[str]:
        """Delete finished jobs older than ``ttl`` and the oldest beyond ``max_jobs``."""
        now = time.time() if now is None else now
        with self._lock:
            done = sorted((j for j in self._jobs.values() if j.finished is not None),
                          key=lambda j: j.finished or 0.0)
            old = [j for j in done if now - (j.finished or now) > self.ttl]
            extra = len(done) - len(old) - self.max_jobs
            if extra > 0:
                old += [j for j in done if j not in old][:extra]
            for j in old:
                del self._jobs[j.id]
        for j in old:
            shutil.rmtree(j.folder, ignore_errors=True)
        return [j.id for j in old]

    def shutdown(self, *, remove: bool = True) -> None:
        """Stop accepting work, wait for running jobs, optionally delete every folder."""
        self._pool.shutdown(wait=True, cancel_futures=True)
        if remove:
            shutil.rmtree(self.root, ignore_errors=True)

    # -- worker side --------------------------------------------------------------------
    def _run(self, job: Job, fn: JobFn) -> None:
        def progress(fraction: float, message: str = "") -> None:
            job.progress = min(1.0, max(job.progress, float(fraction)))
            if message:
                job.message = str(message)

        job.status = "running"
        job.message = "running"
        try:
            result = fn(job.folder, progress)
        except DanceGraphError as exc:
            job.error = str(exc)
            job.status = "error"
            job.message = "failed"
        except Exception as exc:  # a bug: keep the trace in the job for the log
            job.error = f"internal error: {type(exc).__name__}: {exc}"
            job.meta["_traceback"] = traceback.format_exc()
            job.status = "error"
            job.message = "failed"
        else:
            job.result = dict(result or {})
            job.progress = 1.0
            job.message = "done"
            job.status = "done"
        finally:
            job.finished = time.time()
