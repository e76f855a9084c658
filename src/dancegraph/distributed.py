"""Where the tasks run: in this process, or on Dask workers (this machine or a cluster).

One small backend shared by the batch of songs (:mod:`dancegraph.batch`) and the graph
build, so that ``--workers N`` and ``--scheduler ADDRESS`` mean the same thing
everywhere:

- :func:`check_backend`: validate ``workers``/``scheduler`` (a one-line error, and the
  install line when Dask is missing) before any work starts.
- :func:`open_backend`: a context manager yielding an :class:`InProcess` backend
  (``workers == 1``, no scheduler) or a :class:`DaskBackend` (a ``dask.distributed``
  ``LocalCluster`` of ``workers`` single-threaded worker processes, or the cluster at
  ``scheduler``).
- ``Backend.share(obj)``: an object every task needs (the motion graph), sent to the
  workers once (``scatter(..., broadcast=True)``) and passed to each task.
- ``Backend.run(fn, items, shared=...)``: ``fn(item, **shared)`` for each item, yielded
  as ``(index, result)`` in the order the tasks finish; ``Backend.map`` returns the
  results in item order. Each task's worker is recorded in ``Backend.task_workers``.

Task functions must be module-level functions (workers import them by name) and their
results must depend on their inputs only, so a run gives the same bytes on any backend.

Dask is an optional extra (``pip install "dancegraph[dask]"``): this module imports it
only inside :class:`DaskBackend`.
"""

from __future__ import annotations

import contextlib
import logging
import os
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from typing import Any

from ._util import progress as progress_bar
from .errors import InputError, ToolMissingError

__all__ = [
    "INSTALL_HINT",
    "SINGLE_THREADED_ENV",
    "QUIET_CLUSTER_CONFIG",
    "have_dask",
    "max_local_workers",
    "check_backend",
    "open_backend",
    "Backend",
    "InProcess",
    "DaskBackend",
]

#: How to get the optional Dask extra.
INSTALL_HINT = 'pip install "dancegraph[dask]"'

#: Environment of each worker process: BLAS and OpenMP single-threaded, so N workers
#: use N cores and not N times the machine.
SINGLE_THREADED_ENV: dict[str, str] = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "VECLIB_MAXIMUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
}

#: Dask settings of the ``LocalCluster`` a :class:`DaskBackend` starts (its scheduler,
#: nannies and workers): the statistical profiler (a stack sample of the worker thread
#: every 10 ms), the 20 ms event-loop tick and the 100 ms / 500 ms memory and system
#: monitors feed the dashboard; together they cost an idle worker ~33 ms of CPU per
#: second and the scheduler's process as much again, which a batch of short songs pays
#: per worker for as long as it runs. With these settings an idle worker spends ~4 ms
#: per second (``benchmarks/scale.py batch`` reports both). Spilling, pausing and the
#: blocked-event-loop warning still work, at a coarser interval.
QUIET_CLUSTER_CONFIG: dict[str, Any] = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
}

#: The worker name recorded for tasks run by :class:`InProcess`.
IN_PROCESS = "in-process"


def have_dask() -> bool:
    """Whether ``dask.distributed`` can be imported."""
    try:
        import distributed  # noqa: F401
    except ImportError:
        return False
    return True


def max_local_workers() -> int:
    """The most worker processes ``--workers`` may start on this machine: 4 per CPU, at
    least 8 (each is an interpreter with numpy and dancegraph; ``--workers 100000`` tried
    to start them all)."""
    return max(8, 4 * (os.cpu_count() or 1))


def check_backend(workers: int = 1, scheduler: str | None = None) -> None:
    """Refuse a bad ``workers``/``scheduler`` pair with a one-line error.

    Parameters
    ----------
    workers : int
        Number of worker processes (1 runs in this process).
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``); excludes ``workers > 1``.

    Raises
    ------
    InputError
        ``workers`` is not a positive integer, or both are given.
    ToolMissingError
        Dask is needed (``workers > 1`` or a scheduler) but not installed; the message
        gives :data:`INSTALL_HINT`.

    Examples
    --------
    >>> check_backend(1)
    >>> check_backend(0)
    Traceback (most recent call last):
    ...
    dancegraph.errors.InputError: --workers must be a whole number >= 1, got 0
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InputError(f"--workers must be a whole number >= 1, got {workers!r}")
    limit = max_local_workers()
    if workers > limit:
        raise InputError(f"--workers {workers}: more worker processes than this machine "
                         f"runs (at most {limit}, 4 per CPU); for more, start a Dask "
                         "cluster and give --scheduler ADDRESS")
    if scheduler is not None:
        if workers > 1:
            raise InputError("give --workers N or --scheduler ADDRESS, not both "
                             "(the cluster at ADDRESS has its own workers)")
        if not str(scheduler).strip():
            raise InputError("--scheduler needs an address, e.g. tcp://host:8786")
    if (workers > 1 or scheduler is not None) and not have_dask():
        what = f"--scheduler {scheduler}" if scheduler is not None else f"--workers {workers}"
        raise ToolMissingError(f"{what} needs Dask, which is not installed: {INSTALL_HINT}")


def _worker_name() -> str:
    """Name of the Dask worker running the current task (or :data:`IN_PROCESS`)."""
    try:
        from distributed import get_worker

        return str(get_worker().name)
    except (ImportError, ValueError):
        return IN_PROCESS


def _call(fn: Callable[..., Any], item: Any, shared: Mapping[str, Any]
          ) -> tuple[Any, str, float]:
    """Run one task; return its result, the worker it ran on and its thread's CPU time."""
    c0 = time.thread_time()
    result = fn(item, **shared)
    return result, _worker_name(), time.thread_time() - c0


class Backend:
    """Runs ``fn(item, **shared)`` for many items (see the module docstring).

    Attributes
    ----------
    n_workers : int
        Number of workers (1 for :class:`InProcess`).
    task_workers : list of str
        The worker of each task run so far, in the order the tasks finished.
    task_cpu : list of float
        The CPU time of each of those tasks (its thread's, ``time.thread_time``), s.
    """

    n_workers: int = 1

    def __init__(self) -> None:
        self.task_workers: list[str] = []
        self.task_cpu: list[float] = []

    def share(self, obj: Any) -> Any:
        """A handle of ``obj`` to pass in ``shared`` (the object itself, in process)."""
        return obj

    def _run(self, fn: Callable[..., Any], items: Sequence[Any],
             shared: Mapping[str, Any]) -> Iterator[tuple[int, Any, str, float]]:
        raise NotImplementedError

    def run(self, fn: Callable[..., Any], items: Iterable[Any], *,
            shared: Mapping[str, Any] | None = None, progress: bool | None = False,
            desc: str = "", unit: str = "task") -> Iterator[tuple[int, Any]]:
        """``fn(item, **shared)`` for each item, yielded as ``(index, result)`` when done.

        Parameters
        ----------
        fn : callable
            A module-level function (Dask workers import it by name).
        items : iterable
            One task per item.
        shared : mapping, optional
            Keyword arguments of every call; values from :meth:`share` are sent once.
        progress : bool or None
            A progress bar over the tasks (None: on a terminal only).
        desc, unit : str
            The bar's label and the name of one task.

        Yields
        ------
        (int, object)
            The item's index and ``fn``'s result, in the order the tasks finish.
        """
        items = list(items)
        done = self._run(fn, items, dict(shared or {}))
        for index, result, worker, cpu in progress_bar(done, total=len(items), desc=desc,
                                                       unit=unit, enable=progress):
            self.task_workers.append(worker)
            self.task_cpu.append(cpu)
            yield index, result

    def map(self, fn: Callable[..., Any], items: Iterable[Any], *,
            shared: Mapping[str, Any] | None = None, progress: bool | None = False,
            desc: str = "", unit: str = "task") -> list[Any]:
        """As :meth:`run`, but the results in item order.

        Examples
        --------
        >>> with open_backend(1) as backend:
        ...     backend.map(round, [1.234, 5.678], shared={"ndigits": 1})
        [1.2, 5.7]
        """
        items = list(items)
        out: list[Any] = [None] * len(items)
        for i, r in self.run(fn, items, shared=shared, progress=progress, desc=desc, unit=unit):
            out[i] = r
        return out

    def close(self) -> None:
        """Release the workers (nothing in process)."""


class InProcess(Backend):
    """Every task in this process, one after another, in item order."""

    def _run(self, fn: Callable[..., Any], items: Sequence[Any],
             shared: Mapping[str, Any]) -> Iterator[tuple[int, Any, str, float]]:
        for i, item in enumerate(items):
            yield (i, *_call(fn, item, shared))


class DaskBackend(Backend):
    """Tasks on Dask workers: a ``LocalCluster`` of ``workers`` processes, or ``scheduler``.

    Parameters
    ----------
    workers : int
        Worker processes of a new ``LocalCluster`` (one thread each, BLAS
        single-threaded: :data:`SINGLE_THREADED_ENV`; the dashboard's monitors slowed
        down: :data:`QUIET_CLUSTER_CONFIG`); ignored with ``scheduler``.
    scheduler : str, optional
        Address of a running scheduler; its workers must be able to import dancegraph.

    Raises
    ------
    ToolMissingError
        Dask is not installed.
    InputError
        The scheduler cannot be reached.
    """

    def __init__(self, workers: int = 2, scheduler: str | None = None) -> None:
        super().__init__()
        check_backend(1 if scheduler is not None else max(2, workers), scheduler)
        import dask
        from distributed import Client, LocalCluster

        self._cluster = None
        if scheduler is None:
            # Workers inherit sys.path (spawned processes), so a source checkout works too.
            env = dict(SINGLE_THREADED_ENV)
            if os.environ.get("PYTHONPATH"):
                env["PYTHONPATH"] = os.pathsep.join(
                    os.path.abspath(p) for p in os.environ["PYTHONPATH"].split(os.pathsep) if p)
            # the nannies hand the configuration to the worker processes they spawn
            with dask.config.set(QUIET_CLUSTER_CONFIG):
                self._cluster = LocalCluster(n_workers=int(workers), threads_per_worker=1,
                                             processes=True, dashboard_address=":0",
                                             silence_logs=logging.ERROR, env=env)
                self.client = Client(self._cluster)
        else:
            try:
                self.client = Client(scheduler, timeout="20s")
            except (OSError, TimeoutError, ValueError) as exc:
                raise InputError(f"cannot reach the Dask scheduler at {scheduler}: "
                                 f"{exc}") from None
        self.n_workers = max(1, len(self.client.scheduler_info().get("workers", {})))

    def share(self, obj: Any) -> Any:
        """``obj`` scattered once to every worker; pass the returned future in ``shared``."""
        return self.client.scatter(obj, broadcast=True, hash=False)

    def _run(self, fn: Callable[..., Any], items: Sequence[Any],
             shared: Mapping[str, Any]) -> Iterator[tuple[int, Any, str, float]]:
        from distributed import as_completed

        futures = [self.client.submit(_call, fn, item, shared, pure=False) for item in items]
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            for future in as_completed(futures):
                yield (index[future.key], *future.result())
        finally:
            for f in futures:
                f.cancel()

    def close(self) -> None:
        """Close the client (and the cluster this backend started)."""
        with contextlib.suppress(Exception):
            self.client.close()
        if self._cluster is not None:
            with contextlib.suppress(Exception):
                self._cluster.close()


@contextlib.contextmanager
def open_backend(workers: int = 1, scheduler: str | None = None, *,
                 cluster: bool = False) -> Iterator[Backend]:
    """The backend for ``--workers``/``--scheduler``, closed on exit.

    Parameters
    ----------
    workers : int
        1 runs in this process (unless ``cluster``); more starts a ``LocalCluster``.
    scheduler : str, optional
        Address of a running Dask scheduler.
    cluster : bool
        Use Dask even for one worker (a cluster of one, e.g. to compare with two).

    Yields
    ------
    Backend

    Raises
    ------
    InputError, ToolMissingError
        As :func:`check_backend`.

    Examples
    --------
    >>> with open_backend(1) as backend:
    ...     type(backend).__name__, backend.map(abs, [-1, 2])
    ('InProcess', [1, 2])
    """
    check_backend(workers, scheduler)
    if scheduler is None and workers == 1 and not cluster:
        backend: Backend = InProcess()
    else:
        if not have_dask():
            raise ToolMissingError(f"a Dask cluster needs Dask, which is not installed: "
                                   f"{INSTALL_HINT}")
        backend = DaskBackend(workers, scheduler)
    try:
        yield backend
    finally:
        backend.close()
