"""The physical vector env against SyncVectorEnv of single envs (issue 15).

HydraulicVectorEnv (EHA-Physical-v1).
"""

from __future__ import annotations

import math
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
from _compare import assert_tree
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import eha_gym  # noqa: F401  (registers the ids)
from eha_gym.core import hydraulic_physics as physics
from eha_gym.core import hydraulics as hyd
from eha_gym.core.hydraulics import HydraulicParams
from eha_gym.physical_vector_env import HydraulicVectorEnv

N = 3


# 20-step episodes with the change at sample 10; a 0.1 m bound inside the 0.15 m
# stroke, so that random actions terminate some episodes (the envs leave lock step
# and the parameter groups split) and the others truncate.
KWARGS = dict(duration=1.0, change_time=0.5, position_limit=0.1)


# ------------------------------------------------------------------ EHA-Physical-v1
# A 150 kg load, a 39 bar cylinder rating under the 40 bar supply and a 0.1 m
# safety bound: the random actions below end episodes by overpressure, by an
# end-stop impact and by the safety bound, and truncate others (20-step episodes, so the envs leave lock
# step and the groups of coefficients split). The sensor has a bias, a drift after
# the change and a 10 um resolution; the drift schedule ramps the supply pressure
# and the bias over 0.4 s (8 samples, so the envs in it are in different groups).
_V1 = HydraulicParams(
    mass=150.0, pressure_rating=3.9e6, sensor_resolution=1e-5, sensor_bias=1e-3
)
V1_SCHEDULES = {
    "step": [(0.0, _V1), (0.5, replace(_V1, supply_pressure=2.5e6, sensor_drift=1e-4))],
    "drift": [
        (0.0, replace(_V1, sensor_resolution=0.0)),
        (0.3, replace(_V1, supply_pressure=2.5e6, sensor_bias=2e-3), 0.4),
    ],
}
# The vector env steps each row with the function the single plant calls
# (eha_gym.core.hydraulic_physics.step), compiled or not: every value is compared
# bit for bit.


def _v1_leaf(got, want, where):
    assert got.dtype == want.dtype, (where, got.dtype, want.dtype)
    np.testing.assert_array_equal(got, want, err_msg=where)


def _assert_v1(got, want, where):
    assert_tree(got, want, where, _v1_leaf)


def _v1_pair(mode, **kwargs):
    # (noise-free: the vector env draws its noise from its own generator)
    kwargs.setdefault("measurement_noise_std", 0.0)
    vec = gym.make_vec(
        "EHA-Physical-v1",
        num_envs=N + 1,
        vectorization_mode="vector_entry_point",
        autoreset_mode=mode,
        **kwargs,
    )
    sync = SyncVectorEnv(
        [
            lambda: gym.make("EHA-Physical-v1", disable_env_checker=True, **kwargs)
            for _ in range(N + 1)
        ],
        autoreset_mode=mode,
    )
    return vec, sync


def _reasons_of(info, mode):
    return [r for r in info.get("termination_reason", []) if r is not None]


@pytest.mark.parametrize("schedule", ["step", "drift"])
@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP])
def test_v1_matches_sync_vector_env_of_single_envs(mode, schedule):
    kwargs = dict(duration=1.0, position_limit=0.1, schedule=V1_SCHEDULES[schedule])
    vec, sync = _v1_pair(mode, **kwargs)
    assert isinstance(vec, HydraulicVectorEnv)
    _assert_v1(vec.reset(seed=7), sync.reset(seed=7), "reset")
    rng = np.random.default_rng(1)
    reasons, truncated = [], 0
    for t in range(100):
        act = rng.uniform(-1.5, 1.5, (N + 1, 1)).astype(np.float32)
        got, want = vec.step(act), sync.step(act)
        for j, name in enumerate(("obs", "reward", "terminated", "truncated", "info")):
            _assert_v1(got[j], want[j], f"step {t} {name}")
        reasons += _reasons_of(want[4], mode)
        truncated += int(want[3].sum())
        if t == 49:  # reseeding mid-run, every env from its seed, the other
            # schedule for this episode (a second parameter set; the autoresets
            # return to the constructor's)
            other = {
                "schedule": V1_SCHEDULES["drift" if schedule == "step" else "step"]
            }
            got, want = (
                vec.reset(seed=3, options=other),
                sync.reset(seed=3, options=other),
            )
            _assert_v1(got, want, "reseed")
    # every kind of episode end was exercised
    assert {"end_stop_impact", "overpressure", "position_limit"} <= set(reasons)
    assert truncated >= 2
    vec.close()
    sync.close()


def test_v1_first_step_by_hand_from_step_batch():
    # Zero noise, nominal rig: the reset reads the filtered position, the first
    # step is hydraulics.step_batch of the initial state, the info its pressures.
    envs = gym.make_vec(
        "EHA-Physical-v1",
        num_envs=2,
        vectorization_mode="vector_entry_point",
        measurement_noise_std=0.0,
        **KWARGS,
    )
    obs, info = envs.reset(seed=0)
    p = HydraulicParams()
    x0 = hyd.initial_state(p, 0.075)
    np.testing.assert_array_equal(info["position"], [0.075, 0.075])
    np.testing.assert_array_equal(info["measured_position"], [0.075, 0.075])
    pa0, pb0 = hyd.chamber_pressures(p, x0)
    assert info["pressure_a"][0] == pa0 and info["pressure_b"][1] == pb0
    u = np.array([[0.3], [-0.2]], np.float32)
    obs, reward, term, trunc, info = envs.step(u)
    x1 = hyd.step_batch(p, np.stack([x0, x0]), u[:, 0].astype(np.float64) * 10.0)
    np.testing.assert_array_equal(info["position"], x1[:, 0])
    np.testing.assert_array_equal(info["filtered_position"], x1[:, 6])
    np.testing.assert_array_equal(info["measured_position"], x1[:, 6])
    press = hyd.chamber_pressures(p, x1)
    np.testing.assert_array_equal(info["pressure_a"], press[:, 0])
    load = press[:, 0] - press[:, 1] * p.annulus_area / p.piston_area
    np.testing.assert_array_equal(info["load_pressure"], load)
    np.testing.assert_array_equal(obs[:, 1], x1[:, 6] * 10.0)
    assert not term.any() and not trunc.any()


def test_v1_ends_the_episodes_the_plant_fails_in():
    # Full voltage both ways: the rod hits a stop faster than 0.2 m/s in both
    # directions (the single plant raises PlantFailure there); the env that hits
    # first terminates, with the failure's reason and the stage cost of a NaN y.
    envs = gym.make_vec(
        "EHA-Physical-v1", num_envs=2, vectorization_mode="vector_entry_point"
    )
    envs.reset(seed=0)
    act = np.array([[1.0], [-1.0]], np.float32)
    ends = {}
    for t in range(40):
        *_, term, trunc, info = envs.step(act)
        for i in np.flatnonzero(term).tolist():
            ends.setdefault(i, (t, info["termination_reason"][i], info["position"][i]))
        if len(ends) == 2:
            break
    assert {i: e[1] for i, e in ends.items()} == {
        0: "end_stop_impact",
        1: "end_stop_impact",
    }
    assert ends[0][2] > 0.149 and ends[1][2] < 0.001  # at the top and bottom stops


def test_v1_registered_and_rejects_v0_and_other_plants():
    spec = gym.spec("EHA-Physical-v1")
    assert spec.vector_entry_point == "eha_gym.physical_vector_env:HydraulicVectorEnv"
    with pytest.raises(ValueError, match="plant='physical', got plant='arx'"):
        HydraulicVectorEnv(num_envs=2, plant="arx")


def test_v1_non_finite_plants_end_as_the_single_envs_do(monkeypatch):
    # A plant whose period diverges (here: forced, for the command of the action
    # 0.777) keeps its state and ends with "non_finite" (the single plant raises
    # FloatingPointError from its finite test); the others go on. The single
    # plants call hydraulic_physics.step, the vector env hydraulics.step_rows:
    # both patched to give a non-finite state for that command.
    poison = float(np.float32(0.777)) * 10.0
    real = physics.step

    def diverging(c, vl, state, u, n, h):
        out, *rest = real(c, vl, state, u, n, h)
        return ((math.nan,) * 4 + out[4:] if u == poison else out), *rest

    monkeypatch.setattr(physics, "step", diverging)
    real_rows = hyd.step_rows

    def diverging_rows(tab, key, x, u, n, h):
        x1, impact, peak, press = real_rows(tab, key, x, u, n, h)
        x1[u == poison, :4] = math.nan
        return x1, impact, peak, press

    monkeypatch.setattr(hyd, "step_rows", diverging_rows)
    kwargs = dict(duration=1.0, position_limit=0.1)
    vec, sync = _v1_pair(AutoresetMode.NEXT_STEP, **kwargs)
    _assert_v1(vec.reset(seed=0), sync.reset(seed=0), "reset")
    act = np.full((N + 1, 1), 0.05, np.float32)
    for t in range(6):
        a = act.copy()
        if t == 2:
            a[1] = 0.777
        got, want = vec.step(a), sync.step(a)
        for j, name in enumerate(("obs", "reward", "terminated", "truncated", "info")):
            _assert_v1(got[j], want[j], f"step {t} {name}")
        if t == 2:
            assert want[2].tolist() == [False, True, False, False]
            assert want[4]["termination_reason"][1] == "non_finite"
