"""Robustness: input validation, divergence, estimator numerics, faults, long runs.

(issue: Robustness.) Expected values are derived by hand: error messages name the bad
key and value; a fault's reading is checked against the fault-free reading the same
env reports; estimator bounds come from the update equations, not from the code's
output. Tests marked ``xfail(strict=True)`` pin a bug or a missing validation of an
existing module (see the reason); they pass once it is fixed.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import eha_gym  # noqa: F401
from baselines import (
    FixedPolePlacementController,
    OracleController,
    SelfTuningController,
    rollout,
)
from baselines.control.parts import RLS
from baselines.estimation.rls import RecursiveLeastSquares
from eha_gym import ARXModel, paper_models
from eha_gym.faults import (
    FAULTS,
    MeasurementOffset,
    SensorDropout,
    SensorSpikes,
    StuckSensor,
    ValveDeadZone,
    ValveLimit,
    make_faulty_env,
)

F32_MAX = float(np.finfo(np.float32).max)
NAN, INF = math.nan, math.inf


def _xfail(reason: str) -> pytest.MarkDecorator:
    return pytest.mark.xfail(strict=True, reason=reason)


# =============================================================== (a) input validation
# (keyword, bad value, exception, regex naming the key and the value)
BAD_KWARGS = [
    ("model_set", "typo", ValueError, r"model_set 'typo'"),
    ("model_set", 3, ValueError, r"model_set 3"),
    ("schedule", "sometimes", ValueError, r"schedule 'sometimes'"),
    ("schedule", 3.5, ValueError, r"schedule must be .*got 3\.5"),
    ("change_time", "a", TypeError, r"change_time must be a number, got str 'a'"),
    ("change_time", NAN, ValueError, r"change_time must be finite, got nan"),
    ("change_time", 0.0, ValueError, r"change time 0\.0 s lies outside"),
    ("change_time", 50.0, ValueError, r"change time 50\.0 s lies outside"),
    ("change_time", -1.0, ValueError, r"change time -1\.0 s lies outside"),
    ("reference", "sawtooth", ValueError, r"unknown reference 'sawtooth'"),
    ("reference", [0.01, NAN], ValueError, r"reference.*nan"),
    ("reference_kwargs", 3, TypeError, r"reference_kwargs must be a dict, got 3"),
    ("reference_kwargs", {"lo": 1}, ValueError, r"bad parameters \{'lo': 1\}"),
    ("measurement_noise_std", "a", TypeError, r"measurement_noise_std .*'a'"),
    ("measurement_noise_std", -1.0, ValueError, r"measurement_noise_std .*-1\.0"),
    ("measurement_noise_std", INF, ValueError, r"measurement_noise_std .*inf"),
    ("u_max", 0.0, ValueError, r"u_max must be positive, got 0\.0"),
    ("u_max", -1.0, ValueError, r"u_max must be positive, got -1\.0"),
    ("u_max", NAN, ValueError, r"u_max must be finite, got nan"),
    ("u_max", "10", TypeError, r"u_max must be a number, got str '10'"),
    ("u_max", True, TypeError, r"u_max must be a number, got bool True"),
    ("history_length", 0, ValueError, r"history_length must be >= 1, got 0"),
    ("history_length", 2.5, TypeError, r"history_length must be an integer.*2\.5"),
    ("history_length", "4", TypeError, r"history_length must be an integer.*'4'"),
    ("preview_length", -1, ValueError, r"preview_length must be >= 0, got -1"),
    ("preview_length", 1.0, TypeError, r"preview_length must be an integer.*1\.0"),
    ("reward_weights", 3, TypeError, r"reward_weights must be .*got 3"),
    ("reward_weights", {"error_weight": -1.0}, ValueError, r"error_weight .*-1\.0"),
    ("reward_weights", {"error_weight": NAN}, ValueError, r"error_weight .*nan"),
    ("reward_weights", {"error_weight": "a"}, ValueError, r"error_weight .*'a'"),
    ("reward_weights", {"error_scale": 0.0}, ValueError, r"error_scale .*0\.0"),
    ("reward_weights", {"foo": 1.0}, ValueError, r"unknown reward weight.*'foo'"),
    ("position_limit", 0.0, ValueError, r"position_limit must be positive, got 0\.0"),
    ("position_limit", -1.0, ValueError, r"position_limit must be positive.*-1\.0"),
    ("position_limit", INF, ValueError, r"position_limit must be finite, got inf"),
    ("position_limit", 1e200, ValueError, r"position_limit must be at most.*1e\+200"),
    ("position_limit", "a", TypeError, r"position_limit must be a number.*'a'"),
    ("duration", 0.0, ValueError, r"duration must be positive, got 0\.0"),
    ("duration", -1.0, ValueError, r"duration must be positive, got -1\.0"),
    ("duration", INF, ValueError, r"duration must be finite, got inf"),
    ("duration", "a", TypeError, r"duration must be a number, got str 'a'"),
    ("plant", "x", ValueError, r"unknown plant 'x'"),
    ("observation_dtype", "int32", ValueError, r"observation_dtype .*'int32'"),
    ("observation_dtype", "foo", ValueError, r"observation_dtype .*'foo'"),
    ("u_max", 1e300, ValueError, r"u_max must be at most 1e6 V, got 1e\+300"),
    ("render_mode", "x", ValueError, r"render_mode must be one of .*got 'x'"),
]


@pytest.mark.parametrize("key, value, exc, match", BAD_KWARGS)
def test_bad_make_keyword_raises_naming_key_and_value(key, value, exc, match):
    with pytest.raises(exc, match=match):
        gym.make("EHA-v0", **{key: value})


def test_unknown_make_keyword_raises_type_error_naming_it():
    with pytest.raises(TypeError, match="unexpected keyword argument 'chnage_time'"):
        gym.make("EHA-v0", chnage_time=10.0)


def test_reference_beyond_position_limit_is_rejected():
    with pytest.raises(ValueError, match=r"reference.*5\.0.*position_limit"):
        gym.make("EHA-v0", reference=5.0).reset(seed=0)


BAD_OPTIONS = [
    ("schedule", 3, ValueError, r"schedule must be .*got 3"),
    ("schedule", "x", ValueError, r"unknown schedule 'x'"),
    ("change_time", "a", TypeError, r"change_time must be a number, got str 'a'"),
    ("change_time", NAN, ValueError, r"change_time must be finite, got nan"),
    ("change_time", -1.0, ValueError, r"change time -1\.0 s lies outside"),
    ("change_time", 60.0, ValueError, r"change time 60\.0 s lies outside"),
    ("reference", "saw", ValueError, r"unknown reference 'saw'"),
    ("reference_kwargs", 3, TypeError, r"reference_kwargs must be a dict, got 3"),
    ("reference_kwargs", {"lo": 1}, ValueError, r"bad parameters \{'lo': 1\}"),
    ("chnage_time", 3.0, ValueError, r"unknown reset option\(s\) \['chnage_time'\]"),
]


@pytest.mark.parametrize("key, value, exc, match", BAD_OPTIONS)
def test_bad_reset_option_raises_naming_key_and_value(key, value, exc, match):
    env = gym.make("EHA-v0")
    with pytest.raises(exc, match=match):
        env.reset(seed=0, options={key: value})
    # The env is still usable (through env.unwrapped: gymnasium 1.4's passive checker
    # breaks on the first step after a failed first reset, see the report).
    env.unwrapped.reset(seed=0)
    env.unwrapped.step(np.zeros(1, np.float32))


def test_options_that_are_not_a_dict_raise_type_error():
    with pytest.raises(TypeError, match=r"options must be a dict, got \[1\]"):
        gym.make("EHA-v0").reset(options=[1])


@pytest.mark.parametrize(
    "action, match",
    [
        (np.array([NAN], np.float32), r"action must be finite, got nan"),
        (np.array([INF]), r"action must be finite, got inf"),
        (np.array([-INF], np.float32), r"action must be finite, got -inf"),
        (np.zeros(2, np.float32), r"shape \(1,\), got shape \(2,\)"),
        (np.zeros((1, 1), np.float32), r"shape \(1,\), got shape \(1, 1\)"),
        (np.float32(0.1), r"shape \(1,\), got shape \(\)"),
        (np.array(["a"]), r"real numbers .*dtype <U1"),
        (np.array([1 + 1j]), r"real numbers .*dtype complex128"),
        (np.array([True]), r"real numbers .*dtype bool"),
        (None, r"real numbers .*dtype object"),
    ],
)
def test_bad_actions_are_rejected(action, match):
    env = gym.make("EHA-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(action)


@pytest.mark.parametrize(
    "action, volts, saturated",
    [
        (np.array([1.5], np.float32), 10.0, True),
        (np.array([-7.0]), -10.0, True),
        (np.array([-3], np.int64), -10.0, True),
        (np.array([1.0], np.float32), 10.0, False),
        (np.array([0.25], np.float32), 2.5, False),
    ],
)
def test_out_of_range_actions_are_clipped_and_flagged(action, volts, saturated):
    env = gym.make("EHA-v0")
    env.reset(seed=0)
    obs, _, _, _, info = env.step(action)
    assert info["valve_voltage"] == pytest.approx(volts, abs=1e-12)
    assert info["saturated"] is saturated
    assert obs[env.unwrapped.observation_layout.action][0] == pytest.approx(volts / 10)


# =============================================================== (b) divergence
def _run_open_loop(env: gym.Env, a: float) -> tuple[list, list, bool, dict]:
    obs, info = env.reset(seed=0)
    observations, rewards = [obs], []
    while True:
        obs, r, term, trunc, info = env.step(np.array([a], np.float32))
        observations.append(obs)
        rewards.append(r)
        if term or trunc:
            return observations, rewards, term, info


@pytest.mark.parametrize("a", [1.0, -1.0])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("position_limit", [0.3, 1.0])
def test_unstable_plant_under_full_action_terminates_before_overflow(
    a, dtype, position_limit
):
    _, H2 = paper_models()
    assert np.abs(H2.poles()).max() > 1.0  # H' has a pole outside the unit circle
    env = gym.make(
        "EHA-v0",
        schedule=H2,
        observation_dtype=dtype,
        position_limit=position_limit,
        reward="cost",  # minus the documented cost, termination charge included
    )
    observations, rewards, term, info = _run_open_loop(env, a)
    assert term and info["termination_reason"] == "position_limit"
    assert abs(info["position"]) > position_limit
    for obs in observations:
        assert np.all(np.isfinite(obs)) and env.observation_space.contains(obs)
    for r in rewards:
        assert math.isfinite(r) and abs(r) < F32_MAX
        assert np.isfinite(np.float32(r))
    # Hand value of the terminal step: the error and the remaining steps at the bound.
    k = len(rewards)
    w = env.unwrapped.reward_weights
    e = (info["reference"] - info["position"]) / w.error_scale
    expected = (
        e * e
        + w.action_weight
        + (1000 - k) * (position_limit / w.error_scale) ** 2 * w.error_weight
    )
    assert -rewards[-1] == pytest.approx(expected, rel=1e-12)


def test_huge_u_max_gives_a_finite_reward():
    # The largest u_max accepted: the first step leaves the bound by 1e4 m; the
    # termination cost is computed at the bound, so it stays finite.
    env = gym.make("EHA-v0", u_max=1e6)
    _, rewards, term, info = _run_open_loop(env, 1.0)
    assert term and all(math.isfinite(r) for r in rewards)


# =============================================================== (c) estimator numerics
def _is_spd(P: np.ndarray) -> bool:
    try:
        np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        return False
    return True


def test_rls_without_excitation_keeps_P_bounded_symmetric_and_pd():
    rls = RecursiveLeastSquares(np.zeros(6), 10.0, forgetting=0.98)
    phi = np.array([-1.0, -1.0, -1.0, 0.5, 0.5, 0.5])  # constant: rank-one excitation
    bound = 6 * 10.0  # the trace guard's default: trace(P0)
    for _ in range(100_000):
        rls.update(phi, 0.3)
    P = rls.covariance
    assert np.all(np.isfinite(P)) and np.all(np.isfinite(rls.theta))
    assert np.trace(P) <= bound * (1 + 1e-12)
    np.testing.assert_array_equal(P, P.T)
    assert _is_spd(P)
    # The excited direction is learnt: phi' theta -> y. (Slowly, like 1/k: the trace
    # guard scales the excited direction's covariance down with the rest.)
    assert phi @ rls.theta == pytest.approx(0.3, abs=1e-6)


def test_rls_zero_regressors_change_nothing_but_keep_P_bounded():
    rls = RecursiveLeastSquares(np.arange(6.0), 10.0, forgetting=0.98)
    for y in (0.0, 1e6, -1e6):
        for _ in range(1000):
            eps = rls.update(np.zeros(6), y)
            assert eps == y  # eps = y - 0' theta
    np.testing.assert_array_equal(rls.theta, np.arange(6.0))
    assert np.trace(rls.covariance) <= 60.0 * (1 + 1e-12)
    assert _is_spd(rls.covariance)


def test_rls_error_clip_bounds_the_step_of_one_huge_outlier():
    rng = np.random.default_rng(0)
    theta_true = np.array([-1.8, 0.9, -0.09, 1.2, -1.5, 0.6])
    c = 0.05
    rls = RecursiveLeastSquares(np.zeros(6), 10.0, 0.99, error_clip=c)
    for _ in range(300):
        phi = rng.standard_normal(6)
        rls.update(phi, phi @ theta_true)
    phi = rng.standard_normal(6)
    P, lam = rls.covariance, rls.forgetting
    xi = phi @ P @ phi
    before = rls.theta
    eps = rls.update(phi, phi @ theta_true + 1e12)
    assert eps == pytest.approx(1e12)  # the returned error is never clipped
    step = rls.theta - before
    # Eq. 10 with the clipped normalised error: |dtheta| = |P phi| c sqrt(1+xi)/(lam+xi)
    bound = np.linalg.norm(P @ phi) * c * math.sqrt(1 + xi) / (lam + xi)
    assert np.all(np.isfinite(rls.theta))
    assert np.linalg.norm(step) == pytest.approx(bound, rel=1e-9)
    assert _is_spd(rls.covariance)


def test_self_tuning_long_quiet_episode_does_not_burst():
    n = 20_000  # 1000 s of a constant reference: no excitation once settled
    env = gym.make(
        "EHA-v0",
        reference=np.full(n + 1, 0.03),
        duration=1000.0,
        max_episode_steps=n,
    )
    ctrl = SelfTuningController(env=env)
    traj = rollout(env, ctrl, seed=0)
    assert traj.n_steps == n and not traj.terminated
    assert np.all(np.isfinite(traj.voltage)) and np.all(np.isfinite(traj.theta_hat))
    assert np.max(np.abs(traj.voltage)) <= 10.0
    assert max(ctrl.history.trace) <= ctrl.rls.max_trace * (1 + 1e-12)
    assert _is_spd(ctrl.rls.covariance)
    # Settled on the set-point: the last 100 s within 0.1 mm of 30 mm.
    assert np.max(np.abs(traj.position[-2000:] - 0.03)) < 1e-4


def _stc_after_spike(estimator, amplitude=1.0):
    env = SensorSpikes(
        gym.make("EHA-v0", change_time=None),
        probability=0.0,
        amplitude=amplitude,
        times=(20.0,),
    )
    ctrl = SelfTuningController(env=env, estimator=estimator)
    traj = rollout(env, ctrl, seed=0)
    th = traj.theta_hat
    k = 400  # the spike's sample; it is in phi for the next 3 samples
    jump = float(np.max(np.abs(th[k : k + 10] - th[k - 1])))
    return traj, jump


def test_self_tuning_with_error_clip_survives_a_huge_outlier():
    traj, jump = _stc_after_spike(RLS(error_clip=0.05))
    assert not traj.terminated and np.all(np.isfinite(traj.theta_hat))
    assert np.all(np.isfinite(traj.voltage))
    # 1 m spike (clipped to the observation's 1 m): the a-coefficients (~1) move by
    # less than 0.25 over the next 10 samples (measured 0.17 with error_clip=0.05 in
    # scaled units, 0.5 mm; 1.8 without error_clip).
    assert jump < 0.25


def test_self_tuning_default_bounds_the_change_of_a_huge_outlier():
    # The default clip (0.2, scaled) trades outlier rejection for re-convergence
    # speed: the jump is bounded well below the unclipped one (measured 0.70 vs 3.6).
    traj, jump = _stc_after_spike(RLS())
    _, unclipped = _stc_after_spike(RLS(error_clip=None))
    assert np.all(np.isfinite(traj.theta_hat))
    assert jump < 1.0 and unclipped > 3 * jump


def test_self_tuning_default_keeps_random_changes_stable():
    env = gym.make("EHA-Random-v0")
    for seed in (4, 7):  # the seeds a tighter clip (0.05) lost
        traj = rollout(env, SelfTuningController(env=env), seed=seed)
        assert not traj.terminated and traj.cost < 2000


def test_nearly_common_factor_keeps_the_last_design_and_records_an_event():
    ctrl = SelfTuningController.paper()
    good = ctrl.design
    # A has the root 0.5, B the root 0.5 + 1e-7: nearly not coprime.
    A = np.convolve([1.0, -0.5], [1.0, -1.2, 0.4])
    B = np.r_[0.0, np.convolve([1.0, -(0.5 + 1e-7)], [0.01, 0.004])]
    assert abs(np.roots(A) - 0.5).min() < 1e-12
    assert abs(np.roots(B[1:]) - 0.5).min() == pytest.approx(1e-7, rel=1e-3)
    ctrl.rls.reset(theta=ctrl._to_scaled(ARXModel(A, B).theta), covariance=1e-12)
    ctrl._k = 10
    obs = np.r_[0.3, 0.2, 0.2, 0.2, 0.2, 0.0, 0.0, 0.0, 0.0]
    a, _ = ctrl.predict(obs)
    assert np.all(np.isfinite(a))
    assert ctrl.design is good
    assert ctrl.design_events and ctrl.design_events[-1].k == 10
    assert "coprime" in ctrl.design_events[-1].reason
    # Held design: the action is the initial (H) design's RST law of this observation.
    F, G, Kf = good.control_law_coefficients()
    expected = Kf * 0.03 - sum(g * 0.02 for g in G)  # past commands are 0
    assert a[0] * 10.0 == pytest.approx(np.clip(expected, -10, 10), rel=1e-12)


# =============================================================== (d) faults
def _assert_consistent(env, obs, info):
    base = env.unwrapped
    lay = base.observation_layout
    assert env.observation_space.contains(obs)
    assert np.all(np.isfinite(obs))
    shown = obs[lay.position][0] * lay.position_scale
    ym = info["measured_position"]
    assert shown == pytest.approx(np.clip(ym, -1.0, 1.0), rel=1e-12, abs=1e-15)
    assert (
        obs[lay.action][0] * base.u_max
        == pytest.approx(info["valve_voltage"], abs=1e-12)
        or info["time"] == 0.0
    )


def _step_all(env, actions, seed=0):
    obs, info = env.reset(seed=seed)
    out = [(obs, info)]
    for a in actions:
        obs, r, term, trunc, info = env.step(np.array([a], np.float32))
        out.append((obs, info))
        if term or trunc:
            break
    return out


SMALL = [0.002 * math.sin(0.1 * k) for k in range(1000)]


def test_unknown_fault_raises_naming_it_and_listing_faults():
    with pytest.raises(ValueError, match=r"unknown fault 'wobble'; expected one of"):
        make_faulty_env("EHA-v0", "wobble")
    with pytest.raises(ValueError, match=r"\['dead_zone', 'dropout', 'offset', "):
        make_faulty_env("EHA-v0", ["offset", "wobble"])


def test_dropout_window_with_probability_one_holds_the_last_reading():
    env = SensorDropout(gym.make("EHA-v0"), windows=((1.0, 2.0),), probability=1.0)
    steps = _step_all(env, SMALL[:60])
    held = steps[19][1]["measured_position"]
    for k, (obs, info) in enumerate(steps):
        _assert_consistent(env, obs, info)
        if 20 <= k < 40:
            assert info["measured_position"] == held and info["dropout"]
            # The whole history block shows the held readings.
            assert obs[1 : 1 + min(k - 18, 4)] * 0.1 == pytest.approx(held)
        else:
            assert info["measured_position"] == info["clean_measured_position"]
    assert sum(info["dropout"] for _, info in steps) == 20


def test_dropout_probability_is_seeded_and_leaves_the_episode_alone():
    def pattern(seed):
        env = SensorDropout(gym.make("EHA-v0"), windows=None, probability=0.5)
        steps = _step_all(env, SMALL, seed=seed)
        return [i["dropout"] for _, i in steps], [i["position"] for _, i in steps]

    d0, y0 = pattern(0)
    assert d0 == pattern(0)[0]
    assert d0 != pattern(1)[0]
    assert abs(sum(d0) / len(d0) - 0.5) < 0.06  # binomial(1000, .5): sd 0.016
    clean = [i["position"] for _, i in _step_all(gym.make("EHA-v0"), SMALL, seed=0)]
    assert y0 == clean  # same plant, reference, noise: only the sensor differs


def test_stuck_sensor_freezes_from_its_time():
    env = StuckSensor(gym.make("EHA-v0"), time=1.0)
    steps = _step_all(env, [0.05] * 40)
    frozen = steps[20][1]["clean_measured_position"]
    for k, (obs, info) in enumerate(steps):
        _assert_consistent(env, obs, info)
        if k >= 20:
            assert info["measured_position"] == frozen
        else:
            assert info["measured_position"] == info["clean_measured_position"]
    assert steps[-1][1]["position"] > frozen + 0.01  # the rod moved on


def test_spikes_at_given_times_and_at_a_seeded_rate():
    env = SensorSpikes(gym.make("EHA-v0"), probability=0.0, amplitude=0.01, times=[1.0])
    steps = _step_all(env, SMALL[:40])
    for k, (obs, info) in enumerate(steps):
        _assert_consistent(env, obs, info)
        d = info["measured_position"] - info["clean_measured_position"]
        assert d == pytest.approx(0.01 if k == 20 else 0.0, abs=1e-15)
        assert info["spike"] == (0.01 if k == 20 else 0.0)  # the spike added [m]
    assert sum(info["spike"] != 0.0 for _, info in steps) == 1
    env = SensorSpikes(gym.make("EHA-v0"), probability=0.1, amplitude=0.01)
    steps = _step_all(env, SMALL)
    d = np.array(
        [i["measured_position"] - i["clean_measured_position"] for _, i in steps]
    )
    np.testing.assert_allclose([i["spike"] for _, i in steps], d, rtol=0, atol=1e-15)
    assert set(np.round(d / 0.01, 9)) <= {-1.0, 0.0, 1.0}
    assert 60 <= np.count_nonzero(d) <= 140  # binomial(1000, 0.1): sd 9.5
    assert np.count_nonzero(d > 0) > 20 and np.count_nonzero(d < 0) > 20


def test_offset_from_its_time():
    env = MeasurementOffset(gym.make("EHA-v0"), offset=0.002, time=1.0)
    for k, (obs, info) in enumerate(_step_all(env, SMALL[:40])):
        _assert_consistent(env, obs, info)
        d = info["measured_position"] - info["clean_measured_position"]
        assert d == pytest.approx(0.002 if k >= 20 else 0.0, abs=1e-15)


def test_dead_zone_really_reaches_the_plant():
    env = ValveDeadZone(gym.make("EHA-v0"), threshold=0.3)
    clean = gym.make("EHA-v0")
    env.reset(seed=0)
    clean.reset(seed=0)
    lay = env.unwrapped.observation_layout
    for a, applied in ((0.02, 0.0), (-0.029, 0.0), (0.05, 0.05), (-0.04, -0.04)):
        obs, r, _, _, info = env.step(np.array([a], np.float32))
        _, r_clean, _, _, info_clean = clean.step(np.array([applied], np.float32))
        assert info["valve_voltage"] == pytest.approx(applied * 10, abs=1e-6)
        assert obs[lay.action][0] == pytest.approx(applied, abs=1e-7)
        assert info["commanded_voltage"] == pytest.approx(a * 10, abs=1e-6)
        # The plant got the applied command: same position and reward as a clean env
        # that was sent it.
        assert info["position"] == pytest.approx(info_clean["position"], abs=1e-9)
        assert r == pytest.approx(r_clean, rel=1e-6)
        _assert_consistent(env, obs, info)
    assert env.unwrapped.episode_log()["valve_voltage"][:2].tolist() == [0.0, 0.0]


def test_valve_limit_clips_and_flags():
    env = ValveLimit(gym.make("EHA-v0"), limit=3.0)
    env.reset(seed=0)
    for a, volts, sat in ((0.5, 3.0, True), (-2.0, -3.0, True), (0.2, 2.0, False)):
        obs, _, _, _, info = env.step(np.array([a], np.float32))
        assert info["valve_voltage"] == pytest.approx(volts, abs=1e-6)
        assert info["saturated"] is sat
        assert obs[5] == pytest.approx(volts / 10, abs=1e-7)
    with pytest.raises(ValueError, match=r"limit must be in \(0, u_max=10\] V, got 11"):
        ValveLimit(gym.make("EHA-v0"), limit=11)
    with pytest.raises(ValueError, match="action must be finite"):
        env.step(np.array([np.nan], np.float32))


def test_faults_compose_and_keep_the_observation_consistent():
    env = make_faulty_env(
        "EHA-Random-v0", list(FAULTS), measurement_noise_std=5e-5, preview_length=3
    )
    rng = np.random.default_rng(0)
    steps = _step_all(env, rng.uniform(-0.05, 0.05, 1000))
    for obs, info in steps:
        _assert_consistent(env, obs, info)
    assert len(steps) > 100


#: Which (fault, controller) pairs lose stability; filled by the test below and
#: printed (pytest -s) so the figures are on record. Not asserted: see RELIABILITY.md.
FAULT_OUTCOMES: dict[tuple[str, str], bool] = {}
CONTROLLERS = {
    "fixed": FixedPolePlacementController,
    "self_tuning": SelfTuningController,
    "oracle": OracleController,
}


@pytest.mark.parametrize("controller", list(CONTROLLERS))
@pytest.mark.parametrize("fault", list(FAULTS))
def test_scripted_controllers_under_each_default_fault(fault, controller):
    env = make_faulty_env("EHA-v0", fault)
    ctrl = CONTROLLERS[controller](env=env)
    obs, info = env.reset(seed=0)
    ctrl.reset()
    terminated = truncated = False
    n = 0
    while not (terminated or truncated):
        a, _ = ctrl.predict(obs)
        assert np.all(np.isfinite(a))
        obs, r, terminated, truncated, info = env.step(a.astype(np.float32))
        assert math.isfinite(r)
        _assert_consistent(env, obs, info)
        n += 1
    assert truncated == (n == 1000)
    assert terminated == ("termination_reason" in info)
    FAULT_OUTCOMES[(fault, controller)] = terminated
    print(f"\n{fault:12s} {controller:12s} terminated={terminated} steps={n}")


# =============================================================== long runs
def _long_run(n_steps: int, n_episodes: int) -> None:
    """The long runs of scripts/reliability.py: no non-finite value anywhere."""
    from baselines.benchmark.reliability import long_run_figures

    res = long_run_figures(n_steps, n_episodes)
    print(f"\n{res}")
    for env_id in ("EHA-v0", "EHA-Random-v0"):
        run = res[f"random_actions_{env_id}"]
        assert run["non_finite"] == 0 and run["resets"] > 0
    assert res["self_tuning_EHA-Random-v0"]["non_finite"] == 0


def test_long_run_short_version():
    _long_run(20_000, 10)


@pytest.mark.slow
def test_long_run_one_million_steps_and_a_thousand_episodes():
    _long_run(1_000_000, 1000)
