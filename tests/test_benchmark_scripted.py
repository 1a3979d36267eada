"""The benchmark's scripted batches: a controller's episodes on a scenario together.

Every comparison is with the single-episode path (``run_job``, ``rollout``), which
does not batch; rows and arrays must be equal to the bit. The batched runs are made
to fail if they fall back on the single path.
"""

from __future__ import annotations

import numpy as np
import pytest
from _compare import assert_same_trajectory

from baselines.benchmark import jobs as bj
from baselines.evaluation import model_following_reference, rollout, seed_draws


def _strip(row: dict) -> dict:
    return {k: v for k, v in row.items() if k != "wall_time"}


def _same(a, b):
    assert_same_trajectory(a, b)


#: random: the vector env; random_parameters (the vector env has no notification),
#: noise and the rig: single envs in lockstep. random 0-4 loses seed 4 under fixed.
@pytest.mark.parametrize("scenario", ["random", "random_parameters", "noise",
                                      "physical_v1"])  # fmt: skip
@pytest.mark.parametrize("controller", ["fixed", "self_tuning_tuned", "oracle"])
def test_scripted_rollouts_are_the_single_rollouts(scenario, controller):
    seeds = [0, 4, 2]
    envs = [bj.make_env(scenario) for _ in seeds]
    ctrl = bj.make_controller(controller, envs[0], scenario=scenario)
    got = bj.scripted_rollouts(envs, ctrl, seeds)
    assert got is not None
    for seed, traj in zip(seeds, got, strict=True):
        env = bj.make_env(scenario)
        one = rollout(env, bj.make_controller(controller, env, scenario=scenario),
                      seed=seed)  # fmt: skip
        _same(traj, one)


@pytest.mark.parametrize("scenario", ["paper", "random", "noise"])
def test_batches_give_the_run_job_rows(scenario, monkeypatch):
    batch = tuple(
        bj.Job("episode", c, scenario, s, keep_trajectory=s == 0)
        for c in ("self_tuning",) for s in range(3)
    )  # fmt: skip
    single = [bj.run_job(j) for j in batch]
    calls = []
    run_job = bj.run_job
    monkeypatch.setattr(bj, "run_job", lambda j: calls.append(j) or run_job(j))
    got = bj.run_batch(batch).results
    # paper draws nothing from its seed: one episode for the three rows; the others
    # step together, the single path unused.
    assert calls == ([batch[0]] if scenario == "paper" else [])
    for res, one in zip(got, single, strict=True):
        assert _strip(res.row) == _strip(one.row)
        assert (res.trajectory is None) == (one.trajectory is None)
        for k, v in (one.trajectory or {}).items():
            np.testing.assert_array_equal(res.trajectory[k], v, err_msg=k)


def test_every_seed_of_a_scenario_that_draws_nothing_is_one_episode():
    draws = {s: seed_draws(bj.make_env(s)) for s in ("paper", "printed", "random",
                                                       "noise", "physical_v1")}  # fmt: skip
    assert draws == {
        "paper": frozenset(), "printed": frozenset(),
        "random": {"schedule"}, "noise": {"noise"}, "physical_v1": {"unknown", "noise"},
    }  # fmt: skip
    assert seed_draws(bj.make_env("fault_spikes")) == {"unknown"}  # a wrapper
    a, b = (bj.run_job(bj.Job("episode", "oracle_mpc", "paper", s)).row for s in (0, 7))
    assert _strip(a) == {**_strip(b), "seed": 0}


def test_model_following_reference_is_the_plain_recursion():
    """Against the definition, written out on numpy scalars."""
    rng = np.random.default_rng(3)
    for n, nT in [(1, 1), (4, 3), (700, 2), (1001, 4)]:
        th = np.repeat(rng.normal(size=(1, 6)), n, axis=0)
        th[n // 3 :] = rng.normal(size=6)
        r, T = rng.normal(size=n), np.r_[1.0, rng.normal(size=nT - 1) * 0.4]
        ym = np.zeros(n)
        for k in range(n):
            b = th[k, 3:]
            kf = float(T.sum() / b.sum())
            acc = 0.0
            for j in range(1, 4):
                if k - j >= 0:
                    acc += kf * b[j - 1] * r[k - j]
            for i in range(1, T.size):
                if k - i >= 0:
                    acc -= T[i] * ym[k - i]
            ym[k] = acc
        np.testing.assert_array_equal(model_following_reference(r, th, T), ym)
