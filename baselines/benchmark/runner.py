"""Run a benchmark's jobs with an incremental, resumable ``results.jsonl``.

Each row is appended to the log (and flushed) as its job finishes, so an interrupted
run keeps every finished row; ``resume=True`` keeps them and runs only the missing
jobs (a line cut by a crash, or a row with an error, is run again). The rows do not
depend on the backend (:mod:`baselines.common.backends`).
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from baselines.benchmark.jobs import Job, row_as_dict, run_jobs
from baselines.cli import append_jsonl, load_done, progress, rewrite_jsonl

__all__ = [
    "BenchmarkRun",
    "TimeLeft",
    "job_kind",
    "load_rows",
    "row_key",
    "run_benchmark",
]


def row_key(row: dict[str, Any]) -> tuple[Any, ...]:
    """A row's identity, the :attr:`Job.key` of the job that produced it."""
    return (row["kind"], row["controller"], row["scenario"], row["seed"])


def load_rows(log: str | Path) -> dict[tuple[Any, ...], dict[str, Any]]:
    """The finished rows of a ``results.jsonl`` by :func:`row_key`."""
    return load_done(log, row_key)


@dataclass
class BenchmarkRun:
    """What :func:`run_benchmark` gives back.

    Attributes
    ----------
    rows : list of dict
        One row per job, in the order of the jobs (resumed rows included).
    trajectories : dict of str to dict
        Controller -> the arrays of its ``keep_trajectory`` episode.
    n_resumed : int
        Rows taken from the log instead of being computed.
    wall_time_s : float
        Time spent running jobs [s].
    """

    rows: list[dict[str, Any]]
    trajectories: dict[str, dict[str, Any]] = field(default_factory=dict)
    n_resumed: int = 0
    wall_time_s: float = 0.0


def job_kind(job: Job) -> str:
    """What a job's duration is like: the bound, any agent's episode, a controller's.

    >>> job_kind(Job("episode", "oracle_mpc", "paper", 0))
    'oracle_mpc'
    """
    if job.kind != "episode":
        return job.kind
    return "agent" if job.agent_path else job.controller


class TimeLeft:
    """The time a run has left, from its finished jobs' durations per kind of job.

    A kind (:func:`job_kind`) has the mean ``wall_time`` of its finished rows; the
    work left is the sum, over the jobs not finished, of their kind's mean (a kind
    not seen yet: the mean of every finished job), and the time left that work
    over the parallelism seen so far (finished work / elapsed time).

    Parameters
    ----------
    jobs : sequence of Job
        The jobs to run.
    clock : callable, optional
        Seconds now (default ``time.perf_counter``; the tests pass their own).
    """

    def __init__(self, jobs: Sequence[Job], clock: Any = time.perf_counter) -> None:
        self._left = Counter(job_kind(j) for j in jobs)
        self._sum: dict[str, float] = {}  # seconds (typeshed: a Counter holds int)
        self._n: Counter[str] = Counter()
        self._clock = clock
        self._t0 = clock()

    def done(self, job: Job, seconds: float) -> None:
        """A job finished after ``seconds`` of work (its row's ``wall_time``)."""
        k = job_kind(job)
        self._left[k] -= 1
        self._sum[k] = self._sum.get(k, 0) + seconds
        self._n[k] += 1

    def seconds_left(self) -> float | None:
        """The estimate (None before any work is measured)."""
        n, work_done = sum(self._n.values()), sum(self._sum.values())
        elapsed = self._clock() - self._t0
        if not n or work_done <= 0 or elapsed <= 0:
            return None
        mean = work_done / n
        work = sum(
            c * (self._sum[k] / self._n[k] if self._n[k] else mean)
            for k, c in self._left.items()
        )
        return work / (work_done / elapsed)


def run_benchmark(
    jobs: Sequence[Job],
    log: Path,
    *,
    resume: bool = False,
    trajectories: bool = True,
    backend: str = "process",
    workers: int | None = None,
    address: str | None = None,
    show_progress: bool = True,
    announce: Any = None,
) -> BenchmarkRun:
    """Run ``jobs`` and append each new row to the JSON-lines file ``log``.

    Parameters
    ----------
    jobs : sequence of Job
        From :func:`baselines.benchmark.jobs.plan_jobs`.
    log : Path
        ``results.jsonl``: replaced (``resume=False``) or kept and cleaned of cut
        lines and error rows (``resume=True``).
    resume : bool
        Keep the finished rows of ``log``; run only the jobs without one.
    trajectories : bool
        Collect the arrays of ``keep_trajectory`` jobs (for the figures); a
        finished job that keeps one runs again for its arrays only (its row stays
        the one in the log).
    backend, workers, address
        As :func:`baselines.benchmark.jobs.run_jobs`.
    show_progress : bool
        A progress bar on stderr (:func:`baselines.cli.progress`), its time left
        from :class:`TimeLeft`.
    announce : callable, optional
        Called as ``announce(n_jobs, n_resumed)`` before the first job runs.

    Raises
    ------
    KeyboardInterrupt
        Passed on; every row finished before it is in ``log``.
    """
    done = load_rows(log) if resume else {}
    # A line cut by a crash must not swallow the next row appended after it.
    rewrite_jsonl(log, done.values())
    todo = [
        j for j in jobs if j.key not in done or (j.keep_trajectory and trajectories)
    ]
    n_resumed = sum(1 for j in jobs if j.key in done)
    if announce is not None:
        announce(len(jobs), n_resumed)
    t0 = time.perf_counter()
    results = dict(done)
    arrays: dict[str, dict[str, Any]] = {}
    eta = TimeLeft(todo)
    fmt = "{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}{postfix}]"
    with (
        log.open("a") as f,
        progress(len(todo), enabled=show_progress, bar_format=fmt) as bar,
    ):
        for job, res in run_jobs(
            todo, backend=backend, workers=workers, address=address
        ):
            if job.key not in done:
                row = row_as_dict(job, res)
                append_jsonl(f, row)
                results[job.key] = row
            if res.trajectory is not None and trajectories:
                arrays[job.controller] = res.trajectory
            eta.done(job, float(res.row.get("wall_time") or 0.0))
            left = eta.seconds_left()
            if left is not None:
                bar.set_postfix_str(f"~{left:.0f} s left", refresh=False)
            bar.update(1)
    rows = [results[j.key] for j in jobs if j.key in results]
    return BenchmarkRun(rows, arrays, n_resumed, time.perf_counter() - t0)
