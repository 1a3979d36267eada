"""Adaptation metrics: detection delay per episode, regret after the change."""

import dataclasses

import gymnasium as gym
import pytest

import eha_gym  # noqa: F401
from baselines.benchmark import aggregate
from baselines.control.fixed import FixedPolePlacementController
from baselines.evaluation import detection_delay, metrics, rollout


@pytest.fixture(scope="module")
def fixed_traj():
    env = gym.make("EHA-v0", duration=30.0)
    return rollout(env, FixedPolePlacementController(env=env), seed=0)


def test_detection_delay_from_the_first_detection_after_the_change(fixed_traj):
    tc = fixed_traj.change_times[0]
    assert tc == pytest.approx(15.0)  # the middle of the 30 s episode
    assert detection_delay(fixed_traj) is None  # the fixed design detects nothing
    seen = dataclasses.replace(fixed_traj, reset_times=(3.0, tc + 0.15, tc + 2.0))
    assert detection_delay(seen) == pytest.approx(0.15)
    missed = dataclasses.replace(fixed_traj, reset_times=(3.0,))
    assert detection_delay(missed) is None
    assert metrics(seen)["detection_delay"] == pytest.approx(0.15)


def _row(controller, seed, cost_after, scenario="paper"):
    return {"kind": "episode", "controller": controller, "scenario": scenario,
            "seed": seed, "cost": 2 * cost_after, "cost_after": cost_after}  # fmt: skip


def test_regret_after_change_against_the_oracle_mpc_else_the_oracle():
    rows = [_row("oracle_mpc", 0, 100.0), _row("oracle", 0, 300.0),
            _row("self_tuning", 0, 350.0), _row("oracle", 0, 640.0, "rig"),
            _row("self_tuning", 0, 650.0, "rig"), _row("self_tuning", 1, 9.0)]  # fmt: skip
    aggregate.attach_ratios(rows)
    regret = {(r["scenario"], r["controller"], r["seed"]): r["regret_after_change"]
              for r in rows}  # fmt: skip
    assert regret[("paper", "self_tuning", 0)] == 250.0  # against oracle_mpc's 100
    assert regret[("paper", "oracle", 0)] == 200.0
    assert regret[("paper", "oracle_mpc", 0)] == 0.0
    assert regret[("rig", "self_tuning", 0)] == 10.0  # no MPC: against the oracle
    assert regret[("paper", "self_tuning", 1)] is None  # no reference on seed 1


def _steps(errors, change_times=(1.0,), terminated=False):
    """A 0.5 s-sampled trajectory with these tracking errors (r = 0, y = -e)."""
    import numpy as np

    e = np.asarray(errors, dtype=float)
    return type("T", (), dict(time=0.5 * np.arange(e.size), dt=0.5, reference=np.zeros(e.size),
                              position=-e, change_times=change_times,
                              terminated=terminated))()  # fmt: skip


def test_time_to_recover_by_hand():
    import numpy as np

    from baselines.evaluation import time_to_recover

    zero = np.zeros(6)
    # Samples at 0, 0.5, ..., 2.5 s; the change at 1 s; the band is 1 mm over zero.
    assert time_to_recover(_steps([0, 0, 5e-3, 3e-3, 5e-4, 2e-4]), zero) == 1.0
    assert time_to_recover(_steps([9e-3, 0, 5e-4, 0, 0, 0]), zero) == 0.0  # before
    assert time_to_recover(_steps([0, 0, 0, 0, 0, 2e-3]), zero) is None  # ends out
    # Back in the band at 2.5 s, 0.5 s before the end: less than RECOVERY_HOLD.
    assert time_to_recover(_steps([0, 0, 0, 0, 5e-3, 0]), zero) is None
    assert time_to_recover(_steps([0] * 6, terminated=True), zero) is None
    assert time_to_recover(_steps([0] * 6, change_times=()), zero) is None
    # A second change at 2 s ends the segment: its last sample (1.5 s) is out.
    assert time_to_recover(_steps([0, 0, 5e-3, 3e-3, 0, 0], (1.0, 2.0)), zero) is None
    # 1.1 x the oracle's 10 mm plus 1 mm: 10.5 mm is inside, 13 mm outside.
    oracle = np.array([0, 0, 1e-2, 1e-2, 0, 0])
    assert time_to_recover(_steps([0, 0, 1.05e-2, 0, 0, 0]), oracle) == 0.0
    assert time_to_recover(_steps([0, 0, 1.3e-2, 0, 0, 0]), oracle) == 0.5


def test_benchmark_rows_carry_time_to_recover():
    """The oracle is inside its own band; the fixed design on the paper's change is
    not, for a while (its static gain on H' is 1.06: 2.4 mm off on a 40 mm step)."""
    from baselines.benchmark import jobs

    def row(controller):
        job = jobs.Job("episode", controller, "paper", 0)
        return jobs.row_as_dict(job, jobs.run_job(job))

    assert row("oracle")["time_to_recover"] == 0.0
    assert row("fixed")["time_to_recover"] > 20.0
