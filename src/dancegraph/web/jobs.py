"""The one bounded pool for the web app's heavy work, and background jobs on top of it.

:class:`WorkPool` runs every heavy task of the server (song analysis, tempo edits,
decoding uploads, dances, MP4 renders) on a fixed number of threads, refuses work
beyond ``max_pending`` (:class:`QueueFullError`, HTTP 503) and shares identical work
in flight: two requests for the same key get the same future, so ten analyses of one
new song compute it once.

:class:`JobManager` adds the long-running jobs the page polls: each runs in a fresh
folder with a generated name, reports ``progress(fraction, message)``, can be cancelled
(:meth:`JobManager.cancel`: a queued job never starts, a running one stops at its next
progress report, and either way its folder is deleted) and expires ``ttl`` seconds
after it finished.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import functools
import secrets
import shutil
import threading
import time
import traceback
from collections.abc import Callable, Hashable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from ..errors import DanceGraphError

__all__ = ["Job", "JobManager", "JobCancelled", "QueueFullError", "WorkPool"]

T = TypeVar("T")
_PREFIX = "dancegraph-work"
JobFn = Callable[[Path, Callable[[float, str], None]], dict[str, Any]]


class QueueFullError(DanceGraphError):
    """Too much work is waiting or running; try again later."""


class JobCancelled(Exception):  # noqa: N818 - a control-flow signal, not an error
    """Raised inside a job's progress callback once the job was cancelled."""


def trim_memory() -> None:
    """Hand freed heap back to the system (glibc's allocator keeps it otherwise), so the
    server's memory returns near its idle level once the heavy work is done."""
    libc = _libc()
    if libc is not None:
        with contextlib.suppress(Exception):
            libc.malloc_trim(0)


@functools.cache
def _libc() -> ctypes.CDLL | None:
    try:
        name = ctypes.util.find_library("c")
        lib = ctypes.CDLL(name) if name else None
        return lib if lib is not None and hasattr(lib, "malloc_trim") else None
    except OSError:
        return None


class WorkPool:
    """A fixed-size thread pool with a bound on waiting work and shared in-flight work.

    Parameters
    ----------
    workers : int
        Tasks running at once (each heavy task may hold a song's audio and its copies).
    max_pending : int
        Tasks queued or running at once; :meth:`submit` raises :class:`QueueFullError`
        beyond it.

    Examples
    --------
    >>> pool = WorkPool(workers=1)
    >>> pool.run(("square", 3), lambda: 3 * 3)
    9
    >>> pool.shutdown()
    """

    def __init__(self, workers: int = 2, max_pending: int = 64) -> None:
        self.workers = int(workers)
        self.max_pending = int(max_pending)
        self._pool = ThreadPoolExecutor(max_workers=self.workers,
                                        thread_name_prefix=_PREFIX)
        self._lock = threading.Lock()
        self._pending = 0
        self._inflight: dict[Hashable, Future] = {}

    @property
    def pending(self) -> int:
        """Tasks queued or running now."""
        return self._pending

    def submit(self, key: Hashable | None, fn: Callable[[], T]) -> Future:
        """Queue ``fn()``; a task with the same ``key`` still in flight is shared.

        Parameters
        ----------
        key : hashable or None
            What the task computes (None: never shared).
        fn : callable
            The work, called without arguments on a pool thread.

        Returns
        -------
        concurrent.futures.Future

        Raises
        ------
        QueueFullError
            If ``max_pending`` tasks are already queued or running.
        """
        with self._lock:
            if key is not None:
                fut = self._inflight.get(key)
                if fut is not None:
                    return fut
            if self._pending >= self.max_pending:
                raise QueueFullError(f"{self._pending} tasks are already waiting; "
                                     "try again later")
            self._pending += 1
            try:
                fut = self._pool.submit(fn)
            except RuntimeError:  # shut down
                self._pending -= 1
                raise QueueFullError("the server is shutting down") from None
            if key is not None:
                self._inflight[key] = fut
        fut.add_done_callback(lambda f: self._done(key, f))
        return fut

    def _done(self, key: Hashable | None, fut: Future) -> None:
        with self._lock:
            self._pending -= 1
            if key is not None and self._inflight.get(key) is fut:
                del self._inflight[key]
            idle = self._pending == 0
        if idle:
            trim_memory()

    def run(self, key: Hashable | None, fn: Callable[[], T]) -> T:
        """Run ``fn()`` on the pool (shared with identical work in flight); its result.

        Called from a pool thread (a job needing a song's analysis, say), ``fn`` runs
        right there: waiting for another pool thread could deadlock the pool.
        """
        if threading.current_thread().name.startswith(_PREFIX):
            return fn()
        return self.submit(key, fn).result()

    def shutdown(self, *, wait: bool = True) -> None:
        """Stop taking work; drop queued tasks; wait for running ones if ``wait``."""
        self._pool.shutdown(wait=wait, cancel_futures=True)


@dataclass
class Job:
    """One background job (the fields are read by the status endpoint)."""

    id: str
    kind: str
    folder: Path
    status: str = "queued"          # queued | running | done | error | cancelled
    progress: float = 0.0
    message: str = "queued"
    result: dict[str, Any] = field(default_factory=dict)
    error: str | None = None
    created: float = field(default_factory=time.time)
    finished: float | None = None
    meta: dict[str, Any] = field(default_factory=dict)
    stage: str = ""
    cancel_event: threading.Event = field(default_factory=threading.Event, repr=False)
    future: Future | None = field(default=None, repr=False)

    @property
    def active(self) -> bool:
        """Queued or running."""
        return self.status in ("queued", "running")

    def status_dict(self) -> dict[str, Any]:
        """A JSON-ready snapshot (no server paths)."""
        return {"id": self.id, "kind": self.kind, "status": self.status,
                "progress": round(float(self.progress), 4), "message": self.message,
                "stage": self.stage, "error": self.error, "created": self.created,
                "finished": self.finished,
                **{k: v for k, v in self.meta.items() if not k.startswith("_")}}


class JobManager:
    """Run jobs on a :class:`WorkPool`, each in its own generated folder.

    Parameters
    ----------
    root : Path
        Folder holding one sub-folder per job (created if missing).
    pool : WorkPool, optional
        The pool to run on (default: a new one of ``workers`` threads).
    workers, max_pending : int
        For the pool made when ``pool`` is not given.
    ttl : float
        Seconds a finished job (and its folder) is kept.
    max_jobs : int
        Finished jobs kept at most (the oldest go first).

    Examples
    --------
    >>> import tempfile
    >>> jm = JobManager(Path(tempfile.mkdtemp()), workers=1)
    >>> job = jm.submit("demo", lambda folder, progress: {"answer": 42})
    >>> jm.wait(job.id).result
    {'answer': 42}
    >>> jm.shutdown()
    """

    def __init__(self, root: Path, *, pool: WorkPool | None = None, workers: int = 2,
                 max_pending: int = 64, ttl: float = 3600.0, max_jobs: int = 200) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self._own_pool = pool is None
        self.pool = pool or WorkPool(workers, max_pending)
        self.ttl = float(ttl)
        self.max_jobs = int(max_jobs)
        self._jobs: dict[str, Job] = {}
        self._lock = threading.Lock()

    # -- public -------------------------------------------------------------------------
    def submit(self, kind: str, fn: JobFn, *, meta: dict[str, Any] | None = None) -> Job:
        """Queue ``fn(folder, progress)``; returns the new :class:`Job` at once.

        Raises
        ------
        QueueFullError
            If the pool has ``max_pending`` tasks already.
        """
        self.cleanup()
        job_id = secrets.token_hex(8)
        folder = self.root / job_id
        folder.mkdir()
        job = Job(id=job_id, kind=kind, folder=folder, meta=dict(meta or {}))
        with self._lock:
            self._jobs[job_id] = job
        try:
            job.future = self.pool.submit(None, lambda: self._run(job, fn))
        except BaseException:
            with self._lock:
                del self._jobs[job_id]
            shutil.rmtree(folder, ignore_errors=True)
            raise
        return job

    def get(self, job_id: str) -> Job | None:
        """The job called ``job_id`` or None (unknown or expired)."""
        with self._lock:
            return self._jobs.get(job_id)

    def jobs(self) -> list[Job]:
        """All known jobs, oldest first."""
        with self._lock:
            return sorted(self._jobs.values(), key=lambda j: j.created)

    def active(self) -> list[Job]:
        """Jobs queued or running."""
        return [j for j in self.jobs() if j.active]

    def cancel(self, job_id: str) -> Job | None:
        """Cancel a job: a queued one never starts, a running one stops at its next
        progress report; its folder is deleted. None if there is no such job."""
        job = self.get(job_id)
        if job is None:
            return None
        job.cancel_event.set()
        if job.status == "queued" and job.future is not None and job.future.cancel():
            self._finish_cancelled(job)
        return job

    def wait(self, job_id: str, timeout: float = 60.0) -> Job:
        """Block until the job finishes (for tests and scripts)."""
        end = time.monotonic() + timeout
        while True:
            job = self.get(job_id)
            if job is None:
                raise KeyError(job_id)
            if not job.active:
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

    def shutdown(self, *, remove: bool = True, wait: bool = True) -> None:
        """Stop accepting work, cancel queued jobs, wait for running ones (if ``wait``;
        else ask them to stop), optionally delete every folder."""
        for job in self.jobs():
            if job.status == "queued" or not wait:
                self.cancel(job.id)
        if self._own_pool:
            self.pool.shutdown(wait=wait)
        elif wait:
            for job in self.jobs():
                if job.future is not None and not job.future.cancelled():
                    try:
                        job.future.result()
                    except Exception:  # noqa: BLE001, S110 - recorded on the job
                        pass
        if remove:
            shutil.rmtree(self.root, ignore_errors=True)

    # -- worker side --------------------------------------------------------------------
    def _finish_cancelled(self, job: Job) -> None:
        # The folder goes first and the status last: whoever sees "cancelled" (a page
        # polling the job, JobManager.wait) must find the files already gone.
        shutil.rmtree(job.folder, ignore_errors=True)
        job.result = {}
        job.message = "cancelled"
        job.finished = time.time()
        job.status = "cancelled"

    def _run(self, job: Job, fn: JobFn) -> None:
        def progress(fraction: float, message: str = "") -> None:
            if job.cancel_event.is_set():
                raise JobCancelled(job.id)
            job.progress = min(1.0, max(job.progress, float(fraction)))
            if message:
                job.message = str(message)

        if job.cancel_event.is_set():
            self._finish_cancelled(job)
            return
        job.status = "running"
        job.message = "running"
        try:
            result = fn(job.folder, progress)
            if job.cancel_event.is_set():
                raise JobCancelled(job.id)
        except JobCancelled:
            self._finish_cancelled(job)
            return
        except DanceGraphError as exc:
            job.error = str(exc)
            job.meta["_error"] = exc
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
            if job.finished is None:
                job.finished = time.time()
