"""The benchmark's batches: an agent's episodes stepped together give the single rows.

Every comparison is with the single-episode path (``rollout``, ``run_job``), which
does not batch; the rows must be equal to the bit.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import gymnasium as gym  # noqa: E402
from _compare import assert_same_trajectory

import eha_gym  # noqa: E402, F401
from baselines.benchmark import jobs as bj  # noqa: E402
from baselines.benchmark.runner import run_benchmark  # noqa: E402
from baselines.evaluation import rollout, rollouts  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
AGENTS = bj.discover_agents(ROOT / "models")
if not AGENTS:  # pragma: no cover
    pytest.skip("no committed checkpoints", allow_module_level=True)
FEED_FORWARD = "ppo_eha_v0_seed0"
RECURRENT = "recurrent_ppo_eha_v0_seed0"
#: Episodes of three lengths: two end before the others (masked in the batch).
ENV_KWARGS = [{"duration": 10.0}, {}, {"duration": 30.0, "change_time": 5.0}]


def _fresh_envs():
    return [gym.make("EHA-v0", **kw) for kw in ENV_KWARGS]


def _same(a, b):
    assert_same_trajectory(a, b)


@pytest.mark.parametrize("name", [FEED_FORWARD, RECURRENT])
def test_rollouts_equal_single_rollouts_to_the_bit(name):
    agent = bj._load_agent(AGENTS[name]).exact_rows()
    seeds = [3, 0, 7]
    batch = rollouts(_fresh_envs(), agent, seeds)
    assert [t.n_steps for t in batch] == [200, 1000, 600]  # two ended early: masked
    for env, seed, got in zip(_fresh_envs(), seeds, batch, strict=True):
        _same(got, rollout(env, agent, seed=seed))


def test_a_plain_batched_forward_pass_rounds_otherwise():
    """Why the agent's layers run row by row: without, this comparison fails here."""
    from baselines.rl import load_agent

    agent = load_agent(AGENTS[FEED_FORWARD])  # a fresh one: SB3's batched products
    rng = np.random.default_rng(0)
    stats = agent.statistics
    X = stats.mean + rng.normal(0, 0.01, (8, stats.mean.size)) * np.sqrt(stats.var)
    single = np.array([agent.predict(x)[0] for x in X])
    plain = agent.predict(X)[0]
    assert agent.exact_rows() is agent
    assert np.array_equal(agent.predict(X)[0], single)
    assert np.array_equal(np.array([agent.predict(x)[0] for x in X]), single)
    if np.array_equal(plain, single):  # pragma: no cover - depends on the BLAS
        pytest.skip("this BLAS rounds a batch as it rounds single rows")
    np.testing.assert_allclose(plain, single, rtol=0, atol=1e-6)  # last bits only


def test_rollouts_input_errors():
    agent = bj._load_agent(AGENTS[FEED_FORWARD])
    with pytest.raises(ValueError, match="2 envs and 1 seeds"):
        rollouts(_fresh_envs()[:2], agent, [0])
    fixed = bj.make_controller("fixed", gym.make("EHA-v0"))
    fixed.theta = np.zeros(6)
    with pytest.raises(ValueError, match="parameter estimate"):
        rollouts(_fresh_envs(), fixed, [0, 1, 2])


def test_batch_jobs_groups_by_checkpoint_or_controller_and_scenario():
    agents = {n: AGENTS[n] for n in (FEED_FORWARD, RECURRENT)}
    jobs = bj.plan_jobs(["paper", "random"], ["fixed", *agents], 3, agents,
                        agent_seeds=2)  # fmt: skip
    batches = bj.batch_jobs(jobs)
    assert sorted(j.key for b in batches for j in b) == sorted(j.key for j in jobs)
    got = [[(j.controller, j.scenario, j.seed) for j in b] for b in batches]
    fixed = [[("fixed", s, seed) for seed in range(3)] for s in ("paper", "random")]
    assert got == [  # in the order of their first job
        *([("clairvoyant", s, seed) for seed in range(3)] for s in ("paper", "random")),
        fixed[0],
        *(
            [(c, s, seed) for s in ("paper", "random") for seed in (0, 1)]
            for c in (FEED_FORWARD, RECURRENT)
        ),
        fixed[1],
    ]


def _without_wall_time(row):
    return {k: v for k, v in row.items() if k != "wall_time"}


@pytest.mark.parametrize("name", [FEED_FORWARD, RECURRENT])
def test_run_batch_rows_equal_run_job_rows(name):
    path = AGENTS[name]
    batch = tuple(
        bj.Job("episode", name, scenario, s, path, keep_trajectory=s == 0)
        for scenario in ("paper", "random", "noise")
        for s in range(2)
    )
    got = bj.run_batch(batch)
    for job, res in zip(batch, got.results, strict=True):
        one = bj.run_job(job)
        assert res.row["error"] is None
        assert _without_wall_time(res.row) == _without_wall_time(one.row)
        assert res.row["wall_time"] > 0
        assert (res.trajectory is None) == (one.trajectory is None) == (job.seed > 0)
        if one.trajectory is not None:
            for k, v in one.trajectory.items():
                if v is None:
                    assert res.trajectory[k] is None, k
                else:
                    np.testing.assert_array_equal(res.trajectory[k], v, err_msg=k)


def test_a_failing_batch_runs_its_jobs_one_by_one(monkeypatch):
    path = AGENTS[FEED_FORWARD]
    batch = (bj.Job("episode", FEED_FORWARD, "paper", 0, path),
             bj.Job("episode", FEED_FORWARD, "mars", 1, path))  # fmt: skip
    res = bj.run_batch(batch)
    assert res.results[0].row["error"] is None
    assert "unknown scenario" in res.results[1].row["error"]
    assert res.row is res.results[1].row  # what the backends' retry looks at


def test_agent_batches_give_the_serial_rows_on_the_process_backend():
    path = AGENTS[FEED_FORWARD]
    jobs = [bj.Job("episode", FEED_FORWARD, "paper", s, path) for s in range(2)]
    jobs += [bj.Job("episode", "fixed", "paper", 0)]
    serial = {j.key: _without_wall_time(r.row) for j, r in bj.run_jobs(jobs, "serial")}
    pairs = list(bj.run_jobs(jobs, "process", workers=2))
    assert sorted(j.key for j, _ in pairs) == sorted(j.key for j in jobs)
    assert {j.key: _without_wall_time(r.row) for j, r in pairs} == serial


def test_resume_reruns_only_the_missing_episodes_of_a_batch(tmp_path):
    path = AGENTS[FEED_FORWARD]
    jobs = [bj.Job("episode", FEED_FORWARD, "paper", s, path) for s in range(3)]
    log = tmp_path / "results.jsonl"
    first = run_benchmark(jobs, log, backend="serial", show_progress=False)
    lines = log.read_text().splitlines()
    log.write_text("\n".join(lines[:1] + lines[2:]) + "\n")  # seed 1's row lost
    again = run_benchmark(jobs, log, resume=True, backend="serial",
                          show_progress=False)  # fmt: skip
    assert again.n_resumed == 2
    assert [_without_wall_time(r) for r in again.rows] == [
        _without_wall_time(r) for r in first.rows
    ]
    assert len([json.loads(x) for x in log.read_text().splitlines()]) == 3


def test_time_left_weighs_the_jobs_left_by_their_kind():
    from baselines.benchmark.runner import TimeLeft, job_kind

    fixed = [bj.Job("episode", "fixed", "paper", s) for s in range(10)]
    mpc = [bj.Job("episode", "oracle_mpc", "paper", s) for s in range(10)]
    bound = [bj.Job("optimum", "clairvoyant", "paper", s) for s in range(2)]
    agent = bj.Job("episode", FEED_FORWARD, "paper", 0, AGENTS[FEED_FORWARD])
    assert [job_kind(j) for j in (fixed[0], mpc[0], bound[0], agent)] == [
        "fixed", "oracle_mpc", "optimum", "agent"
    ]  # fmt: skip
    now = [0.0]
    eta = TimeLeft(fixed + mpc + bound, clock=lambda: now[0])
    assert eta.seconds_left() is None
    for j in fixed:  # 10 jobs of 0.01 s, then one of 1 s, on two workers
        eta.done(j, 0.01)
    eta.done(mpc[0], 1.0)
    now[0] = 0.55  # 1.1 s of work in 0.55 s: parallelism 2
    # Left: 9 MPC jobs of 1 s, 2 bounds of the mean so far (1.1 / 11): 9.2 s of work.
    assert eta.seconds_left() == pytest.approx(9.2 / 2, rel=1e-12)
    # (A rate of 11 jobs in 0.55 s would say 11 / 20 = 0.55 s: 8x too soon.)
