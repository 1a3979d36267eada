"""The stress suite's batches: one (family, controller) stepped together.

Every comparison is with the serial path (``run_stress_job``: one env, one
controller, one episode), which does not batch; the rows must be equal to the bit.
The batched runs are made to fail if they fall back on the serial path.
"""

from __future__ import annotations

import pytest

from baselines.benchmark import stress, stress_summary
from baselines.evaluation import vector_twin

#: Seeds of each kind of family: the ARX plants (the vector env), EHA-Random-v0 (its
#: draws read from single envs, then the vector env), the noise family and the rig
#: (single envs in lockstep). plant_unstable 6-11 loses some episodes early under the
#: fixed design (masked rows) and not others.
CASES = [
    ("plant_unstable", range(6, 12)),
    ("random", range(3, 6)),
    ("noise", range(3)),
    ("rig_seal_wear", range(2)),
]


def _strip(row: dict) -> dict:
    return {k: v for k, v in row.items() if k != "wall_time"}


def _no_serial(monkeypatch: pytest.MonkeyPatch) -> None:
    def serial(job):  # pragma: no cover - reached only if the batch falls back
        raise AssertionError(f"{job} ran on the serial path")

    monkeypatch.setattr(stress, "run_stress_job", serial)


@pytest.mark.parametrize("family, seeds", CASES)
@pytest.mark.parametrize("controller", stress.DEFAULT_CONTROLLERS)
def test_batched_rows_are_the_serial_rows(family, seeds, controller, monkeypatch):
    jobs = tuple(stress.StressJob(controller, family, s) for s in seeds)
    serial = [_strip(stress.run_stress_job(j)) for j in jobs]
    with monkeypatch.context() as m:
        _no_serial(m)
        got = [r.row for r in stress.run_stress_batch(jobs).results]
    assert [_strip(r) for r in got] == serial
    assert all(r["error"] is None and r["wall_time"] > 0 for r in got)
    if family == "plant_unstable" and controller == "fixed":
        assert 0 < sum(r["lost"] for r in got) < len(got)  # masked rows on the way


def test_the_vector_env_plays_the_families_that_draw_only_their_schedule():
    for family, vector in [("plant_unstable", True), ("random", True),
                           ("noise", False), ("rig", False)]:  # fmt: skip
        envs = [stress.make_env(stress.draw_episode(family, s)) for s in (0, 1)]
        assert (vector_twin(envs, [0, 1]) is not None) is vector, family


@pytest.mark.parametrize("controller", ["self_tuning_mm", "oracle_delay1"])
def test_controllers_without_a_twin_run_one_by_one(controller):
    """The batched twins refuse multiple models and a delay: the serial rows."""
    jobs = tuple(stress.StressJob(controller, "gain_b", s) for s in (0, 1))
    got = [_strip(r.row) for r in stress.run_stress_batch(jobs).results]
    assert got == [_strip(stress.run_stress_job(j)) for j in jobs]


def test_run_stress_jobs_batches_on_every_backend():
    jobs = [stress.StressJob(c, f, s) for f in ("gain_b", "noise")
            for c in ("fixed", "oracle") for s in (0, 1)]  # fmt: skip
    assert stress.batch_stress_jobs(jobs) == [
        tuple(stress.StressJob(c, f, s) for s in (0, 1))
        for f in ("gain_b", "noise")
        for c in ("fixed", "oracle")
    ]
    serial = [_strip(stress.run_stress_job(j)) for j in jobs]
    for backend in ("serial", "process"):
        rows = list(stress.run_stress_jobs(jobs, backend, workers=2))
        key = lambda r: (r["family"], r["controller"], r["seed"])  # noqa: E731
        assert sorted(map(_strip, rows), key=key) == sorted(serial, key=key)


def test_an_agents_batched_rows_are_its_serial_rows(monkeypatch):
    """An RL agent on a family: one batched predict a step, the serial rows to the
    bit (its layers run row by row); a rig agent plays only the rig families."""
    pytest.importorskip("torch")
    from pathlib import Path

    models = Path(__file__).resolve().parents[1] / "models"
    path = str(models / "ppo_eha_v0" / "seed0" / "best_model.zip")
    rig = str(models / "ppo_eha_physical_v1" / "seed0" / "best_model.zip")
    assert stress.agent_fits(path, "gain_b") and not stress.agent_fits(path, "rig")
    assert stress.agent_fits(rig, "rig") and not stress.agent_fits(rig, "gain_b")
    jobs = [stress.StressJob("ppo_eha_v0_seed0", "gain_b", s, path) for s in (0, 1)]
    serial = [_strip(stress.run_stress_job(j)) for j in jobs]
    _no_serial(monkeypatch)
    batched = [_strip(r.row) for r in stress.run_stress_batch(tuple(jobs)).results]
    assert batched == serial and not any(r["error"] for r in batched)
    summary = stress_summary.summarize(batched)  # the seeds of one agent pool
    assert [(s["controller"], s["seeds"]) for s in summary] == [("ppo_eha_v0", 2)]
