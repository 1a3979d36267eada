"""Tests of EHA-v0 and the env machinery (issue: EHA-v0)."""

from __future__ import annotations

import copy
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from scipy import signal

import eha_gym
from eha_gym import ARXModel, ModelSchedule, paper_models
from eha_gym.env import EHAEnv

REGISTERED = [i for i in eha_gym.ENV_IDS]


@pytest.mark.parametrize("env_id", REGISTERED)
def test_gymnasium_checker_no_warnings(env_id):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("env_id", REGISTERED)
def test_sb3_checker_no_warnings(env_id):
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_checker.check_env(env, warn=True)
    env.close()


def _episode_length(env) -> tuple[int, dict]:
    env.reset(seed=0)
    n = 0
    truncated = terminated = False
    while not (truncated or terminated):
        _, _, terminated, truncated, info = env.step(np.zeros(1, np.float32))
        n += 1
        assert n <= 10_000
    assert truncated and not terminated
    return n, info


def test_module_prefix_make_and_time_limit():
    env = gym.make("eha_gym:EHA-v0")
    # The env truncates itself; gym.make adds no TimeLimit that could disagree.
    assert env.spec.max_episode_steps is None
    assert not any(isinstance(w, gym.wrappers.TimeLimit) for w in _wrappers(env))
    n, info = _episode_length(env)
    assert n == 1000 and info["time"] == pytest.approx(50.0)


def _wrappers(env):
    while isinstance(env, gym.Wrapper):
        yield env
        env = env.env


@pytest.mark.parametrize("duration, steps", [(100.0, 2000), (30.0, 600)])
def test_duration_sets_the_episode_length_through_make(duration, steps):
    # With a registered TimeLimit of 1000, a 100 s episode was cut at 50 s.
    n, info = _episode_length(gym.make("EHA-v0", duration=duration))
    assert n == steps and info["time"] == pytest.approx(duration)
    # An explicit time limit still applies on top.
    n, _ = _episode_length(gym.make("EHA-v0", duration=duration, max_episode_steps=7))
    assert n == 7


def test_trajectory_matches_scipy_lfilter_piecewise():
    """Position under random saturating actions equals lfilter with H, then H'."""
    # H' is open-loop unstable: lift the safety bound so the episode runs to its end.
    env = gym.make("EHA-v0", position_limit=1e100)
    env.reset(seed=3)
    rng = np.random.default_rng(11)
    actions = rng.uniform(-1.3, 1.3, size=1000).astype(np.float32)
    pos, volts = [0.0], []
    for a in actions:
        _, _, term, trunc, info = env.step(np.array([a]))
        pos.append(info["position"])
        volts.append(info["valve_voltage"])
        assert info["saturated"] == (abs(float(a)) > 1.0)
        if term:
            break
    n = len(volts)
    u = np.clip(actions[:n].astype(np.float64), -1, 1) * 10.0
    np.testing.assert_allclose(volts, u, rtol=0, atol=1e-12)
    H, H2 = paper_models("sign-consistent")
    # B = [0, b1, b2, b3] carries the delay: lfilter(B, A, u)[k] is y(k).
    x = np.r_[u, 0.0]
    k0 = 500
    y1 = signal.lfilter(H.B, H.A, x[:k0])
    zi = signal.lfiltic(H2.B, H2.A, y=y1[::-1][:3], x=x[:k0][::-1][:3])
    y2, _ = signal.lfilter(H2.B, H2.A, x[k0:], zi=zi)
    expected = np.r_[y1, y2][: n + 1]
    assert n == 1000
    np.testing.assert_allclose(pos, expected, rtol=1e-10, atol=1e-15)


def test_termination_when_leaving_safety_bound():
    env = gym.make("EHA-v0")
    env.reset(seed=0)
    for _ in range(1000):
        _, reward, term, trunc, info = env.step(np.ones(1, np.float32))
        if term:
            break
    assert term and not trunc
    assert info["termination_reason"] == "position_limit"
    assert abs(info["position"]) > 0.3
    # The documented cost charges sitting at the bound for the steps left; the
    # scaled reward caps the step at 100 and charges 100 per step left, at most
    # 100 steps, all over 10.
    k = round(info["time"] / 0.05)
    assert info["cost"] >= (1000 - k) * (0.3 / 0.01) ** 2
    assert reward == pytest.approx(-(100.0 + 100.0 * min(1000 - k, 100)) / 10.0)


def test_reward_cost_mode_is_minus_the_documented_cost():
    scaled, raw = gym.make("EHA-v0"), gym.make("EHA-v0", reward="cost")
    scaled.reset(seed=1)
    raw.reset(seed=1)
    for k in range(1000):
        a = np.array([0.3 * np.sin(0.05 * k) + 0.9], np.float32)
        _, r_s, term, _, i_s = scaled.step(a)
        _, r_c, term_c, _, i_c = raw.step(a)
        assert r_c == -i_c["cost"] and i_c["cost"] == i_s["cost"]
        c = i_s["cost"]
        if not term:  # a 10 mm error is -0.1; the cap is a 100 mm error
            assert r_s == pytest.approx(-min(c, 100.0) / 10.0, rel=1e-15)
        if term or term_c:
            assert term and term_c
            break
    assert term, "the rod should reach the bound under a 0.9 offset command"


def test_bad_reward_mode_is_named():
    with pytest.raises(ValueError, match="'raw'.*'scaled', 'cost'"):
        gym.make("EHA-v0", reward="raw")


def test_paper_poles_both_readings():
    expected = {
        ("sign-consistent", 0): [0.9976, 0.7185, 0.1249],
        ("sign-consistent", 1): [1.2213, 0.5747, 0.1560],
    }
    for (model_set, i), poles in expected.items():
        p = np.sort(paper_models(model_set)[i].poles().real)[::-1]
        np.testing.assert_allclose(p, poles, atol=6e-4)
    H, H2 = paper_models("printed")
    for model, pair, real in (
        (H, 0.9616 + 0.4056j, -0.0822),
        (H2, 1.0227 + 0.3566j, -0.0934),
    ):
        p = model.poles()
        cpx = p[np.argmax(p.imag)]
        assert cpx == pytest.approx(pair, abs=6e-4)
        assert p[np.argmin(np.abs(p.imag))].real == pytest.approx(real, abs=6e-4)
    assert abs(paper_models("printed")[0].poles()).max() == pytest.approx(
        1.044, abs=1e-3
    )
    # B's zeros: a complex pair of modulus 0.708 (minimum phase).
    np.testing.assert_allclose(np.abs(np.roots(H.B[1:])), [0.708, 0.708], atol=1e-3)


def _run(env, seed, actions):
    obs, info = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append(np.r_[obs, r, info["measured_position"]])
        if term or trunc:
            break
    return np.array(out[1:])


def test_same_seed_same_trajectory_and_noise_differs_by_seed():
    actions = [
        np.array([v], np.float32)
        for v in np.random.default_rng(0).uniform(-0.2, 0.2, 200)
    ]
    env = gym.make("EHA-v0", measurement_noise_std=1e-4)
    a = _run(env, 5, actions)
    b = _run(env, 5, actions)
    c = _run(env, 6, actions)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a[:, -1], c[:, -1])
    # Without noise the seed does not matter for the paper scenario.
    quiet = gym.make("EHA-v0")
    np.testing.assert_array_equal(_run(quiet, 1, actions), _run(quiet, 2, actions))


def test_noise_statistics_match_requested_std():
    env = gym.make("EHA-v0", measurement_noise_std=2e-4)
    env.reset(seed=1)
    d = []
    for _ in range(1000):
        _, _, _, _, info = env.step(np.zeros(1, np.float32))
        d.append(info["measured_position"] - info["position"])
    assert np.std(d) == pytest.approx(2e-4, rel=0.1)
    assert abs(np.mean(d)) < 4 * 2e-4 / np.sqrt(1000)


@pytest.mark.parametrize("how", ["pickle", "deepcopy"])
def test_pickle_and_deepcopy_mid_episode_continue_identically(how):
    env = gym.make("EHA-Random-v0", measurement_noise_std=1e-4)
    env.reset(seed=9)
    rng = np.random.default_rng(1)
    for _ in range(300):
        env.step(rng.uniform(-0.1, 0.1, 1).astype(np.float32))
    clone = pickle.loads(pickle.dumps(env)) if how == "pickle" else copy.deepcopy(env)
    acts = rng.uniform(-0.1, 0.1, (200, 1)).astype(np.float32)
    for a in acts:
        o1, r1, t1, u1, i1 = env.step(a)
        o2, r2, t2, u2, i2 = clone.step(a)
        np.testing.assert_array_equal(o1, o2)
        assert (r1, t1, u1) == (r2, t2, u2)
        np.testing.assert_array_equal(i1["theta"], i2["theta"])
    # And the next episode (seeded from the pickled generator) is the same too.
    np.testing.assert_array_equal(env.reset()[0], clone.reset()[0])
    assert env.unwrapped.schedule == clone.unwrapped.schedule


def test_observation_layout_and_info_units():
    env = gym.make("EHA-v0", history_length=5, preview_length=3)
    obs, info = env.reset(seed=0)
    lay = env.unwrapped.observation_layout
    assert obs.shape == (1 + 10 + 3,) == (lay.size,)
    assert obs[lay.reference] == pytest.approx(0.05 / 0.1)
    np.testing.assert_allclose(
        obs[lay.preview], env.unwrapped.reference_array[1:4] / 0.1
    )
    actions = [0.3, -0.2, 0.5]
    for a in actions:
        obs, _, _, _, info = env.step(np.array([a], np.float32))
    np.testing.assert_allclose(obs[lay.action][:3], actions[::-1], atol=1e-7)
    assert obs[lay.position][0] == pytest.approx(
        info["measured_position"] / 0.1, rel=1e-6
    )
    assert info["valve_voltage"] == pytest.approx(5.0, rel=1e-6)
    for key in ("time", "reference", "position", "measured_position", "valve_voltage"):
        assert isinstance(info[key], float)
    assert info["theta"].dtype == np.float64 and info["theta"].shape == (6,)


def test_theta_switches_at_change_time_and_custom_schedules():
    H, H2 = paper_models()
    env = gym.make("EHA-v0", change_time=10.0)
    env.reset(seed=0)
    thetas = [env.step(np.zeros(1, np.float32))[-1]["theta"] for _ in range(300)]
    np.testing.assert_array_equal(thetas[198], H.theta)  # y(199), t = 9.95 s
    np.testing.assert_array_equal(thetas[199], H2.theta)  # y(200), t = 10 s
    # Several changes, given through reset options for one episode only.
    sched = [(0.0, H), (5.0, H2), (7.5, H)]
    env.reset(seed=0, options={"schedule": sched})
    assert env.unwrapped.change_times == (5.0, 7.5)
    env.reset(seed=0)
    assert env.unwrapped.change_times == (10.0,)
    env.reset(options={"change_time": None})
    assert env.unwrapped.change_times == ()


def test_reward_is_quadratic_cost_of_documented_weights():
    w = {
        "error_scale": 0.02,
        "error_weight": 2.0,
        "action_weight": 0.5,
        "action_rate_weight": 3.0,
    }
    env = gym.make("EHA-v0", reward_weights=w)
    env.reset(seed=0)
    a_prev = 0.0
    for a in (0.2, -0.4, 0.1):
        _, rew, _, _, info = env.step(np.array([a], np.float32))
        a32 = float(np.float32(a))
        e = (info["reference"] - info["position"]) / 0.02
        expected = 2.0 * e**2 + 0.5 * a32**2 + 3.0 * (a32 - a_prev) ** 2
        assert info["cost"] == pytest.approx(expected, rel=1e-12)
        assert -10.0 * rew == pytest.approx(min(expected, 100.0), rel=1e-12)
        a_prev = a32


def test_random_scenario_draws_different_changes_per_episode():
    env = gym.make("EHA-Random-v0")
    seen = set()
    for s in range(5):
        env.reset(seed=s)
        sched = env.unwrapped.schedule
        (t,) = sched.change_times
        assert 10.0 <= t <= 40.0
        seen.add(round(t, 2))
    assert len(seen) > 1


def test_render_rgb_array():
    pytest.importorskip("matplotlib")
    env = gym.make("EHA-v0", render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(50):
        env.step(np.array([0.05], np.float32))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 0  # something was drawn
    env.close()


# ---------------------------------------------------------------- bad input
# (bad actions: tests/test_robustness.py::test_bad_actions_are_rejected)
@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"model_set": "typo"}, "unknown model_set 'typo'"),
        ({"reference": "sawtooth"}, "unknown reference 'sawtooth'"),
        ({"change_time": 60.0}, r"change time 60.0 s lies outside"),
        ({"change_time": -1.0}, r"change time -1.0 s lies outside"),
        ({"u_max": 0.0}, "u_max must be positive, got 0.0"),
        ({"measurement_noise_std": -1.0}, "measurement_noise_std must be >= 0"),
        ({"reward_weights": {"error_wieght": 1.0}}, "unknown reward weight"),
        ({"schedule": "sometimes"}, "unknown schedule 'sometimes'"),
    ],
)
def test_bad_constructor_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        EHAEnv(**kwargs)


def test_bad_models_and_schedules():
    H, H2 = paper_models()
    with pytest.raises(ValueError, match="sampling time dt must be positive.*-0.05"):
        ARXModel(H.A, H.B, dt=-0.05)
    with pytest.raises(ValueError, match="sampling time dt must be positive.*0"):
        ARXModel(H.A, H.B, dt=0)
    with pytest.raises(ValueError, match=r"A must be monic.*A\[0\]=2.0"):
        ARXModel([2.0, -1.0], [0.0, 1.0])
    with pytest.raises(ValueError, match=r"B must carry its delay.*B\[0\]=0.5"):
        ARXModel([1.0, -0.5], [0.5, 1.0])
    with pytest.raises(ValueError, match=r"increase strictly, got \[0.0, 20.0, 10.0\]"):
        ModelSchedule(((0.0, H), (20.0, H2), (10.0, H)))
    with pytest.raises(ValueError, match="start at time 0.0, got first time 5.0"):
        ModelSchedule(((5.0, H),))
    env = EHAEnv()
    with pytest.raises(
        ValueError, match=r"unknown reset option\(s\) \['chnage_time'\]"
    ):
        env.reset(options={"chnage_time": 3.0})
    with pytest.raises(ValueError, match="change time 51.0 s lies outside"):
        env.reset(options={"change_time": 51.0})


@pytest.mark.parametrize("env_id", REGISTERED)
def test_order_is_enforced_by_the_env_itself_through_make(env_id):
    # Registered without OrderEnforcing: EHAEnv raises the same error itself.
    env = gym.make(env_id, render_mode="rgb_array")
    assert not any(isinstance(w, gym.wrappers.OrderEnforcing) for w in _wrappers(env))
    with pytest.raises(gym.error.ResetNeeded, match="reset"):
        env.step(np.zeros(1, np.float32))
    with pytest.raises(gym.error.ResetNeeded, match="reset"):
        env.render()
    env.reset(seed=0)
    env.step(np.zeros(1, np.float32))
    assert env.render().ndim == 3
    env.close()


def test_step_before_reset_and_after_the_end_raises():
    with pytest.raises(gym.error.ResetNeeded):
        EHAEnv().step(np.zeros(1, np.float32))
    env = EHAEnv(duration=0.1, change_time=None)
    env.reset(seed=0)
    env.step(np.zeros(1, np.float32))
    assert env.step(np.zeros(1, np.float32))[3]  # truncated after 2 steps
    with pytest.raises(gym.error.ResetNeeded, match="ended at step 2 .truncated."):
        env.step(np.zeros(1, np.float32))


# ---------------------------------------------------------------- physical plant
def test_physical_env_determinism_pickling_and_info():
    acts = [
        np.array([v], np.float32)
        for v in np.random.default_rng(3).uniform(-0.05, 0.05, 60)
    ]
    env = gym.make("EHA-Physical-v1")
    a = _run(env, 4, acts)
    b = _run(env, 4, acts)
    np.testing.assert_array_equal(a, b)
    env.reset(seed=4)
    for act in acts[:30]:
        env.step(act)
    clone = pickle.loads(pickle.dumps(env))
    for act in acts[30:]:
        o1, r1, *_, i1 = env.step(act)
        o2, r2, *_, i2 = clone.step(act)
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2 and i1["pressure_a"] == i2["pressure_a"]
    assert 0.0 <= i1["position"] <= 0.15
    assert {"pressure_a", "pressure_b", "velocity", "spool_position"} <= set(i1)
    assert env.unwrapped.change_times == (25.0,)
    with pytest.raises(NotImplementedError, match="no exact ARX polynomials"):
        env.unwrapped.plant_polynomials()


def test_physical_env_rest_history_and_change_time_option():
    env = gym.make("EHA-Physical-v1", measurement_noise_std=0.0, change_time=None)
    obs, info = env.reset(seed=0)
    lay = env.unwrapped.observation_layout
    # The rod rests at mid-stroke before the episode: the history says so.
    np.testing.assert_allclose(obs[lay.position], info["position"] / 0.1)
    assert env.unwrapped.change_times == ()
    env.reset(options={"change_time": 10.0})
    assert env.unwrapped.change_times == (10.0,)
    with pytest.raises(ValueError, match="not HydraulicParams"):
        EHAEnv(plant="physical", schedule=[(0.0, "steel")])


def test_two_changes_within_one_sample_both_apply():
    H, H2 = paper_models()
    env = gym.make("EHA-v0", schedule=[(0.0, H), (10.01, H2), (10.02, H)])
    env.reset(seed=0)
    for _ in range(205):
        *_, info = env.step(np.zeros(1))
    # Both changes fall on sample 201: H' is skipped, H is in force (info and plant).
    np.testing.assert_array_equal(info["theta"], H.theta)
    np.testing.assert_array_equal(env.unwrapped._plant.theta, H.theta)


@pytest.mark.parametrize(
    "history, preview, duration",
    [(4, 0, 50.0), (5, 3, 50.0), (1, 0, 50.0), (2, 1, 50.0), (4, 2, 2600.0)],
)
def test_observation_rebuilt_from_info_every_step(history, preview, duration):
    """Every observation equals the documented layout, built from ``info`` alone.

    Noise on, random actions beyond the bounds (saturation) and a safety bound of 2 m
    so that positions beyond 1 m exercise the clipping of the entries to [-10, 10].
    The 2600 s episode (52,000 samples) takes the per-step index path.
    """
    env = gym.make(
        "EHA-v0",
        history_length=history,
        preview_length=preview,
        duration=duration,
        measurement_noise_std=1e-3,
        position_limit=2.0,
    )
    obs, info = env.reset(seed=5)
    ref = env.unwrapped.reference_array
    rng = np.random.default_rng(2)
    ym, acts = [info["measured_position"]], []
    clipped = 0
    for k in range(1, 401):
        obs, _, terminated, truncated, info = env.step(
            rng.uniform(-1.5, 1.5, 1).astype(np.float32)
        )
        ym.append(info["measured_position"])
        acts.append(info["valve_voltage"] / 10.0)
        y_hist = [ym[k - j] if k - j >= 0 else 0.0 for j in range(history)]
        a_hist = [acts[k - 1 - j] if k - 1 - j >= 0 else 0.0 for j in range(history)]
        expected = np.clip(
            np.r_[
                ref[k] / 0.1,
                np.divide(y_hist, 0.1),
                a_hist,
                ref[k + 1 :][:preview] / 0.1,
            ],
            -10.0,
            10.0,
        )
        np.testing.assert_allclose(obs, expected, rtol=1e-14, atol=0)
        clipped += int(np.any(np.abs(obs) == 10.0))
        if terminated or truncated:
            break
    assert clipped > 0, "the clipping was not exercised"
    # A pickled copy continues identically.
    clone = pickle.loads(pickle.dumps(env))
    a = np.array([0.2], np.float32)
    np.testing.assert_array_equal(env.step(a)[0], clone.step(a)[0])


def test_episode_log_records_what_each_step_returned():
    """episode_log()'s columns are the values step() and reset() returned, aligned
    by sample (a step's command, reward and cost at the sample it starts from),
    through a termination."""
    env = gym.make("EHA-v0", measurement_noise_std=1e-4)  # (ym is not y)
    _, info = env.reset(seed=4)
    rng = np.random.default_rng(4)
    rows = [info]
    rewards = []
    terminated = truncated = False
    while not (terminated or truncated):
        _, rew, terminated, truncated, info = env.step(
            rng.uniform(-0.3, 0.3, 1).astype(np.float32)
        )
        rows.append(info)
        rewards.append(rew)
    assert terminated and len(rows) > 10, len(rows)
    log = env.unwrapped.episode_log()
    n = len(rows)
    np.testing.assert_array_equal(log["time"], [i["time"] for i in rows])
    np.testing.assert_array_equal(log["position"], [i["position"] for i in rows])
    np.testing.assert_array_equal(
        log["measured_position"], [i["measured_position"] for i in rows]
    )
    steps = rows[1:]
    np.testing.assert_array_equal(
        log["valve_voltage"][: n - 1], [i["valve_voltage"] for i in steps]
    )
    np.testing.assert_array_equal(log["reward"][: n - 1], rewards)
    np.testing.assert_array_equal(log["cost"][: n - 1], [i["cost"] for i in steps])
    for key in ("valve_voltage", "reward", "cost"):
        assert log[key].shape == (n,) and np.isnan(log[key][-1])
