"""Backends (serial, process, ray) give the same rows; failures, retries.

The training sweeps over these backends are tested in tests/test_sweep.py.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from baselines.benchmark.jobs import Job, run_job, run_jobs  # noqa: E402
from baselines.common import backends  # noqa: E402
from baselines.common.backends import JobFailure, run  # noqa: E402

MATRIX = [
    Job("episode", c, s, seed)
    for c in ("fixed", "oracle")
    for s in ("paper", "random")
    for seed in (0, 1)
]


@pytest.fixture(scope="module")
def ray_cluster():
    """One local Ray cluster of 2 CPUs for the module (the tests' jobs reuse it)."""
    ray = pytest.importorskip("ray")
    started = backends.init_ray(num_cpus=2)
    yield ray
    if started:
        ray.shutdown()


def _rows(pairs):
    out = {}
    for job, res in pairs:
        row = dict(res.row)
        row.pop("wall_time")
        out[job.key] = row
    return out


# ------------------------------------------------------------------ same rows
@pytest.fixture(scope="module")
def serial_rows():
    rows = _rows(run_jobs(MATRIX, backend="serial"))
    assert len(rows) == len(MATRIX)
    assert all(r["error"] is None and r["cost"] > 0 for r in rows.values())
    return rows


def test_process_backend_gives_the_serial_rows(serial_rows):
    pairs = list(run_jobs(MATRIX, backend="process", workers=2))
    assert sorted(j.key for j, _ in pairs) == sorted(j.key for j in MATRIX)
    assert _rows(pairs) == serial_rows


def test_ray_backend_gives_the_serial_rows(ray_cluster, serial_rows):
    pairs = list(run_jobs(MATRIX, backend="ray"))
    assert sorted(j.key for j, _ in pairs) == sorted(j.key for j in MATRIX)
    assert _rows(pairs) == serial_rows


def test_rows_match_a_direct_run(serial_rows):
    # Independent of the backends: run_job called here, in this process.
    direct = run_job(MATRIX[-1]).row
    direct.pop("wall_time")
    assert serial_rows[MATRIX[-1].key] == direct


# ------------------------------------------------------------------- failures
def flaky(job: tuple[str, str, str]) -> dict:
    """Test job: counts its calls in a file; 'raise' raises, 'row' returns an error."""
    name, counter, mode = job
    path = Path(counter)
    with path.open("a") as f:
        f.write("x")
    if mode == "raise":
        raise RuntimeError(f"boom in {name}")
    if mode == "row":
        return {"name": name, "error": "bad row"}
    return {"name": name, "error": None}


def _flaky_jobs(tmp_path: Path, tag: str) -> list[tuple[str, str, str]]:
    modes = {"a": "ok", "b": "raise", "c": "ok", "d": "row", "e": "ok"}
    return [(n, str(tmp_path / f"{tag}_{n}.count"), m) for n, m in modes.items()]


@pytest.mark.parametrize("backend", ["serial", "process", "ray"])
def test_failed_job_is_retried_once_and_reported(tmp_path, backend, request):
    if backend == "ray":
        request.getfixturevalue("ray_cluster")
    jobs = _flaky_jobs(tmp_path, backend)
    out = dict(run(jobs, flaky, backend=backend, workers=2))
    assert set(out) == set(jobs)
    calls = {j[0]: len(Path(j[1]).read_text()) for j in jobs}
    assert calls == {"a": 1, "b": 2, "c": 1, "d": 2, "e": 1}
    failure = out[jobs[1]]
    assert isinstance(failure, JobFailure) and failure.attempts == 2
    text = str(failure)
    assert repr(jobs[1]) in text  # the job's parameters
    assert "RuntimeError: boom in b" in text and "Traceback" in text
    assert out[jobs[3]] == {"name": "d", "error": "bad row"}
    assert all(
        out[j] == {"name": j[0], "error": None} for j in (jobs[0], jobs[2], jobs[4])
    )


def test_benchmark_error_row_names_the_job():
    job = Job("episode", "fixed", "mars", 3)
    ((j, res),) = list(run_jobs([job], backend="serial"))
    assert j == job and res.row["scenario"] == "mars" and res.row["seed"] == 3
    assert "unknown scenario 'mars'" in res.row["error"]


def test_benchmark_job_that_raises_gets_an_error_row(monkeypatch):
    import baselines.benchmark.jobs as bm

    calls = []

    def crash(job):
        calls.append(job)
        raise MemoryError("worker lost")

    monkeypatch.setattr(bm, "run_job", crash)
    job = Job("episode", "oracle", "paper", 7)
    ((j, res),) = list(bm.run_jobs([job], backend="serial"))
    assert calls == [job, job]  # retried once
    assert set(res.row) == set(bm.ROW_FIELDS) and res.row["seed"] == 7
    assert res.row["cost"] is None
    assert (
        repr(job) in res.row["error"] and "MemoryError: worker lost" in res.row["error"]
    )


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"backend": "dask"}, "unknown backend 'dask'"),
        ({"backend": "process", "workers": 0}, "workers must be >= 1, got 0"),
        ({"backend": "serial", "address": "auto"}, "only used by the ray backend"),
    ],
)
def test_bad_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        list(run([1], abs, **kwargs))


def test_ray_missing_names_the_extra(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(
        backends.MissingExtraError, match=r"pip install 'eha-gym\[ray\]'"
    ):
        list(run([1], abs, backend="ray"))
    from scripts.benchmark import parse_args

    with pytest.raises(SystemExit):
        parse_args(["--backend", "ray"])
    assert "the ray backend needs the 'ray' extra" in capsys.readouterr().err


def test_importing_the_backends_does_not_import_ray():
    code = "import sys, baselines.common.backends, baselines.benchmark.jobs; print('ray' in sys.modules)"
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT
    )
    assert proc.stdout.strip() == "False", proc.stderr


_DRIVER = """
import os, sys, time
sys.path.insert(0, {root!r})
from baselines.common.backends import run
import tests.test_backends as tb
for _ in run([{pidfile!r}], tb.write_pid_and_sleep, backend="process", workers=1):
    pass
"""


def write_pid_and_sleep(path):
    """A job that records its worker's pid, then outlives any test."""
    import os
    import time
    from pathlib import Path

    Path(path).write_text(str(os.getpid()))
    time.sleep(120)


def test_process_workers_exit_when_the_driver_is_killed(tmp_path):
    import os
    import signal
    import subprocess
    import time

    pidfile = tmp_path / "worker.pid"
    root = str(Path(__file__).resolve().parents[1])
    code = _DRIVER.format(root=root, pidfile=str(pidfile))
    driver = subprocess.Popen([sys.executable, "-c", code], cwd=root)
    try:
        deadline = time.monotonic() + 60
        while not (pidfile.exists() and pidfile.read_text()):
            assert time.monotonic() < deadline, "the worker never started"
            time.sleep(0.1)
        worker = int(pidfile.read_text())
        os.kill(driver.pid, signal.SIGKILL)  # no finally, no atexit in the driver
        driver.wait(10)
        deadline = time.monotonic() + 15
        while _alive(worker):
            assert time.monotonic() < deadline, f"worker {worker} outlived its driver"
            time.sleep(0.2)
    finally:
        driver.kill()


def _alive(pid):
    import os

    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie (exited, not yet reaped by its new parent) counts as gone.
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ")[1][0] != "Z"
    except OSError:
        return False
