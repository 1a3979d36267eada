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
