"""Where jobs run: in this process, in a local process pool, or on a Ray cluster.

A backend takes picklable jobs and a picklable function ``fn(job) -> result`` and
yields ``(job, result)`` as each job finishes. It decides *where* a job runs, never
*what* it returns: the benchmark (:func:`baselines.benchmark.jobs.run_jobs`) and the
training sweeps (``scripts/sweep.py``) write the same rows whatever the backend.

``serial`` runs the jobs one after the other in this process; ``process`` on a
local :class:`~concurrent.futures.ProcessPoolExecutor` (``spawn`` start method: no
forked torch or BLAS state); ``ray`` as Ray tasks of ``num_cpus=1`` each, on the
cluster at ``address`` or on a local one started for the call (``docs/CLUSTER.md``).
Ray is optional (``pip install 'eha-gym[ray]'``); importing this module never
imports it.

A job *fails* when ``fn`` raises (or its worker dies) or when it returns a row with
a non-empty ``"error"`` (see :func:`error_of`); it is then run once more, and the
other jobs go on either way.

Examples
--------
>>> from baselines.common.backends import run
>>> sorted(r for _, r in run([1, 2, 3], abs, backend="serial"))
[1, 2, 3]
"""

from __future__ import annotations

import importlib
import logging
import math
import os
import sys
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from types import ModuleType
from typing import Any, Literal, get_args

__all__ = [
    "BACKENDS",
    "RAY_EXTRA_MESSAGE",
    "Backend",
    "JobFailure",
    "MissingExtraError",
    "check_backend",
    "error_of",
    "init_ray",
    "ray_available",
    "require_ray",
    "run",
    "run_batches",
]

#: A backend name, as a type (the CLIs' choices).
Backend = Literal["serial", "process", "ray"]
#: The backends :func:`run` accepts.
BACKENDS: tuple[str, ...] = get_args(Backend)

#: Extra attempts of a failed job.
RETRIES = 1

#: Message of the error raised when the ray backend is asked for without Ray.
RAY_EXTRA_MESSAGE = "the ray backend needs the 'ray' extra: pip install 'eha-gym[ray]'"

_log = logging.getLogger(__name__)


class MissingExtraError(ImportError):
    """An optional dependency (a package extra) is not installed."""


@dataclass(frozen=True)
class JobFailure:
    """A job whose function raised on every attempt.

    ``error`` is ``"ExceptionType: message"`` and the traceback of the last attempt
    (the remote one for Ray tasks); ``attempts`` how many times the job ran.
    """

    job: Any
    error: str
    attempts: int

    def __str__(self) -> str:
        """One line naming the job, then the traceback."""
        return f"job {self.job!r} failed after {self.attempts} attempt(s): {self.error}"


def error_of(result: Any) -> str | None:
    """The error text of a result, or None if the job succeeded.

    ``result`` is a :class:`JobFailure` (its text), a row (dict) or an object with a
    ``row`` dict (the row's non-empty ``"error"``).
    """
    if isinstance(result, JobFailure):
        return str(result)
    row = result if isinstance(result, dict) else getattr(result, "row", None)
    if isinstance(row, dict) and row.get("error"):
        return str(row["error"])
    return None


def ray_available() -> bool:
    """Whether Ray can be imported (without importing it)."""
    import importlib.util

    try:
        return importlib.util.find_spec("ray") is not None
    except (ImportError, ValueError):
        return False


def require_ray() -> ModuleType:
    """Import and return :mod:`ray`; :class:`MissingExtraError` naming the extra."""
    try:
        return importlib.import_module("ray")
    except ImportError as e:
        raise MissingExtraError(f"{RAY_EXTRA_MESSAGE} ({e})") from e


def _driver_pythonpath() -> str:
    """The driver's import path, so Ray workers import what this process imports.

    Ray workers do not inherit the driver's ``sys.path`` (the process pool's spawned
    children do); modules found through a path added at run time (``scripts/``, a
    test folder) would not import there otherwise.
    """
    extra = os.environ.get("PYTHONPATH", "").split(os.pathsep)
    paths = [os.path.abspath(p) for p in [*sys.path, *extra] if p and os.path.isdir(p)]
    return os.pathsep.join(dict.fromkeys(paths))


def init_ray(address: str | None = None, num_cpus: int | None = None) -> bool:
    """Connect to a Ray cluster, or start a local one, unless Ray is already up.

    Parameters
    ----------
    address : str, optional
        Address of a running cluster (``"auto"``, ``"10.0.0.1:6379"`` or
        ``"ray://host:10001"``). None: start a local cluster.
    num_cpus : int, optional
        CPUs of the local cluster (default ``os.cpu_count()``); ignored with
        ``address``.

    Returns
    -------
    bool
        True if this call initialised Ray (the caller shuts it down).

    Notes
    -----
    No dashboard, no worker output on the driver; workers get the driver's import
    path through ``PYTHONPATH`` (the same folders on every node, ``docs/CLUSTER.md``).
    """
    ray = require_ray()
    if ray.is_initialized():
        return False
    kwargs: dict[str, Any] = {
        "include_dashboard": False,
        "log_to_driver": False,
        "runtime_env": {"env_vars": {"PYTHONPATH": _driver_pythonpath()}},
    }
    if address:
        kwargs["address"] = address
    else:
        kwargs["num_cpus"] = num_cpus or os.cpu_count() or 1
    ray.init(**kwargs)
    return True


def _format_exception(e: BaseException) -> str:
    tb = "".join(traceback.format_exception(type(e), e, e.__traceback__))
    return f"{type(e).__name__}: {e}\n{tb}"


def _retry(job: Any, result: Any, attempt: int) -> bool:
    """Whether to run ``job`` again after this attempt gave ``result``."""
    err = error_of(result)
    if err is None or attempt > RETRIES:
        return False
    first = err.strip().splitlines()[0] if err.strip() else err
    _log.warning(
        "job %r failed (attempt %d of %d), retrying: %s",
        job,
        attempt,
        RETRIES + 1,
        first[:300],
    )
    return True


def check_backend(
    backend: str, workers: int | None = None, address: str | None = None
) -> None:
    """Check a backend choice before any work (what :func:`run` checks first).

    ValueError for a backend not in :data:`BACKENDS`, ``workers < 1`` or an
    ``address`` given to another backend than ``ray``; :class:`MissingExtraError`
    for ``ray`` without Ray.
    """
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; expected one of {BACKENDS}")
    if workers is not None and workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if address is not None and backend != "ray":
        raise ValueError(
            f"address {address!r} is only used by the ray backend, got {backend!r}"
        )
    if backend == "ray":
        require_ray()


def run(
    jobs: Iterable[Any],
    fn: Callable[[Any], Any],
    backend: str = "process",
    workers: int | None = None,
    address: str | None = None,
) -> Iterator[tuple[Any, Any]]:
    """Run ``fn(job)`` for every job on a backend, yielding as each one finishes.

    Parameters
    ----------
    jobs : iterable
        Picklable jobs (for ``process`` and ``ray``).
    fn : callable
        ``fn(job) -> result``; a module-level function (or a ``functools.partial``
        of one) for ``process`` and ``ray``.
    backend : {"serial", "process", "ray"}
        Where the jobs run (see the module notes).
    workers : int, optional
        Most jobs running at once: the pool size for ``process`` (default
        ``os.cpu_count()``), a cap on tasks in flight for ``ray`` (default: as many
        as the cluster's CPUs take). Ignored by ``serial``.
    address : str, optional
        Ray cluster address (``ray`` only; default a local cluster).

    Yields
    ------
    job : object
        A job of ``jobs`` (each exactly once, in finishing order).
    result : object
        ``fn(job)``'s last result (of at most ``1 +`` :data:`RETRIES` attempts), or a
        :class:`JobFailure` if it raised every time.

    Raises
    ------
    ValueError, MissingExtraError
        As :func:`check_backend`.

    Notes
    -----
    Closing the generator early (an interrupted benchmark) cancels the jobs not yet
    started and, if this call started a local Ray cluster, shuts it down.
    """
    check_backend(backend, workers, address)
    jobs = list(jobs)
    if backend == "serial":
        yield from _run_serial(jobs, fn)
    elif backend == "process":
        yield from _run_process(jobs, fn, workers)
    else:
        yield from _run_ray(jobs, fn, workers, address)


def run_batches(
    batches: Iterable[tuple[Any, ...]],
    fn: Callable[[tuple[Any, ...]], Any],
    failed: Callable[[Any, str], Any],
    backend: str = "process",
    workers: int | None = None,
    address: str | None = None,
) -> Iterator[tuple[Any, Any]]:
    """:func:`run` of batches of jobs, yielding ``(job, result)`` per job.

    ``fn(batch).results`` are the results of the batch's jobs, in its order; the
    jobs of a batch that raised on both attempts get ``failed(job, error text)``.
    """
    for batch, res in run(batches, fn, backend, workers, address):
        if isinstance(res, JobFailure):  # the worker raised or died: no row came back
            yield from ((job, failed(job, str(res))) for job in batch)
        else:
            yield from zip(batch, res.results, strict=True)


def _run_serial(jobs: list[Any], fn: Callable[[Any], Any]) -> Iterator[tuple[Any, Any]]:
    for job in jobs:
        for attempt in range(1, RETRIES + 2):
            try:
                result = fn(job)
            except Exception as e:  # reported, the other jobs go on
                result = JobFailure(job, _format_exception(e), attempt)
            if not _retry(job, result, attempt):
                break
        yield job, result


def _run_process(
    jobs: list[Any], fn: Callable[[Any], Any], workers: int | None
) -> Iterator[tuple[Any, Any]]:
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    if not jobs:
        return
    n = min(workers or os.cpu_count() or 1, len(jobs))
    ctx = mp.get_context("spawn")

    def new_pool() -> ProcessPoolExecutor:
        return ProcessPoolExecutor(
            max_workers=n,
            mp_context=ctx,
            initializer=_exit_with_parent,
            initargs=(os.getpid(),),
        )

    pool = new_pool()
    inflight: dict[Future[Any], tuple[Any, int]] = {}

    def submit(job: Any, attempt: int) -> None:
        nonlocal pool
        try:
            fut = pool.submit(fn, job)
        except BrokenProcessPool:  # a worker died: every job in flight is retried
            pool.shutdown(wait=False, cancel_futures=True)
            pool = new_pool()
            fut = pool.submit(fn, job)
        inflight[fut] = (job, attempt)

    try:
        for job in jobs:
            submit(job, 1)
        while inflight:
            done, _ = wait(inflight, return_when=FIRST_COMPLETED)
            for fut in done:
                job, attempt = inflight.pop(fut)
                try:
                    result = fut.result()
                except Exception as e:  # raised in fn, or the worker died
                    result = JobFailure(job, _format_exception(e), attempt)
                if _retry(job, result, attempt):
                    submit(job, attempt + 1)
                else:
                    yield job, result
    finally:
        pool.shutdown(wait=not inflight, cancel_futures=True)


def _exit_with_parent(parent: int, period: float = 1.0) -> None:
    """Pool-worker initializer: exit within ``period`` s once ``parent`` is gone.

    A driver killed by a signal runs no ``finally``; its workers would go on as
    orphans. A daemon thread polls the parent's pid (POSIX re-parents an orphan, so
    ``getppid`` changes; portable, unlike ``prctl(PR_SET_PDEATHSIG)``).
    """
    import threading

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(period)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def _call(fn: Callable[[Any], Any], job: Any) -> Any:
    """Ray task body: ``fn(job)`` (a function of its own: ``fn`` may be a partial)."""
    return fn(job)


def _run_ray(
    jobs: list[Any], fn: Callable[[Any], Any], workers: int | None, address: str | None
) -> Iterator[tuple[Any, Any]]:
    ray = require_ray()
    started = init_ray(address)
    inflight: dict[Any, tuple[Any, int]] = {}
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(_call)
        fn_ref = ray.put(fn)
        limit = workers or math.inf
        queue: deque[tuple[Any, int]] = deque((job, 1) for job in jobs)

        def fill() -> None:
            while queue and len(inflight) < limit:
                job, attempt = queue.popleft()
                inflight[task.remote(fn_ref, job)] = (job, attempt)

        fill()
        while inflight:
            ready, _ = ray.wait(list(inflight), num_returns=1)
            ref = ready[0]
            job, attempt = inflight.pop(ref)
            try:
                result = ray.get(ref)
            except Exception as e:  # RayTaskError (with the remote traceback), crash
                result = JobFailure(job, _format_exception(e), attempt)
            again = _retry(job, result, attempt)
            if again:
                queue.appendleft((job, attempt + 1))
            fill()
            if not again:
                yield job, result
    finally:
        for ref in inflight:
            try:
                ray.cancel(ref, force=True)
            except Exception:  # noqa: BLE001, S110 - best effort on the way out
                pass
        if started:
            ray.shutdown()
