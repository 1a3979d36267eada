"""The paper's controllers on EHA-v0 (issue: self-tuning controller)."""

from __future__ import annotations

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
from baselines.evaluation import param_error, reconvergence_time, window_metrics
from eha_gym import ARXModel, paper_models


@pytest.fixture(scope="module")
def paper_runs():
    env = gym.make("EHA-v0")
    out = {}
    for name, ctrl in (
        ("fixed", FixedPolePlacementController(env=env)),
        ("stc", SelfTuningController(env=env)),
        ("oracle", OracleController(env=env)),
    ):
        out[name] = (rollout(env, ctrl, seed=0), ctrl)
    return out


def test_nothing_is_nan_and_no_early_end(paper_runs):
    for traj, _ in paper_runs.values():
        assert traj.n_steps == 1000 and not traj.terminated
        for arr in (traj.position, traj.voltage, traj.reward, traj.y_m):
            assert np.all(np.isfinite(arr))
    assert np.all(np.isfinite(paper_runs["stc"][0].theta_hat))


def test_self_tuning_reconverges_within_10s_without_being_told(paper_runs):
    traj, ctrl = paper_runs["stc"]
    pe = param_error(traj)
    t = traj.time
    after = t >= 35.0 - 1e-9
    assert np.all(pe[after] < 0.05)
    (rec,) = reconvergence_time(traj)
    assert rec is not None and rec <= 10.0
    # It detected the change itself, close to when it happened.
    resets = [e.time for e in ctrl.reset_events]
    assert resets and min(abs(r - 25.0) for r in resets) <= 0.5
    # And before the change it estimated H (it started there, on a noise-free plant).
    assert np.all(pe[(t > 1.0) & (t < 25.0)] < 0.01)


def test_self_tuning_model_following_beats_fixed(paper_runs):
    mf = {k: window_metrics(v[0], 35.0)["mf_rmse"] for k, v in paper_runs.items()}
    assert mf["stc"] <= mf["fixed"] / 3
    assert mf["oracle"] < 1e-9


def test_self_tuning_cost_after_change_between_oracle_and_fixed(paper_runs):
    cost = {k: window_metrics(v[0], 25.0)["cost"] for k, v in paper_runs.items()}
    assert cost["stc"] < cost["fixed"]
    assert cost["stc"] <= 1.2 * cost["oracle"]


def test_oracle_tracks_the_reference_model_before_and_after():
    """y follows (K_f B / T) r: compare with scipy's lfilter on the true B."""
    from scipy.signal import lfilter

    env = gym.make("EHA-v0")
    traj = rollout(env, OracleController(env=env), seed=0)
    H, _ = paper_models()
    Kf = 0.2 / H.B.sum()
    ym = lfilter(Kf * H.B, [1.0, -0.8], traj.reference)
    # Away from the transient of the switch: the mismatch at the switch decays with
    # T's pole, 0.8^k, below 1e-14 after 5 s.
    keep = (traj.time < 25.0) | (traj.time >= 30.0)
    np.testing.assert_allclose(traj.position[keep], ym[keep], atol=1e-12)


def test_fixed_static_gain_on_H_prime_matches_polynomials():
    H, H2 = paper_models()
    ctrl = FixedPolePlacementController()
    d = ctrl.design
    F1, G1, B1, A1 = d.F.sum(), d.G.sum(), H2.B.sum(), H2.A.sum()
    predicted = d.Kf * B1 / (A1 * F1 + B1 * G1)
    r = 0.04
    env = gym.make(
        "EHA-v0",
        schedule=H2,
        reference=np.full(4001, r),
        duration=200.0,
        max_episode_steps=4000,
    )
    ctrl = FixedPolePlacementController(env=env)
    traj = rollout(env, ctrl, seed=0)
    measured = traj.position[-1] / r
    assert abs(predicted - 1.0) > 0.01  # the gain really is off
    assert measured == pytest.approx(predicted, rel=1e-6)


def test_sb3_evaluate_policy_scores_controllers_like_rollout():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy

    # reward="cost": the episode return is minus the documented cost.
    venv = make_vec_env("EHA-v0", n_envs=1, seed=0, env_kwargs={"reward": "cost"})
    ctrl = SelfTuningController(env=venv.envs[0])
    rewards, lengths = evaluate_policy(
        ctrl, venv, n_eval_episodes=1, return_episode_rewards=True
    )
    env = gym.make("EHA-v0")
    traj = rollout(env, SelfTuningController(env=env), seed=0)
    assert lengths == [1000]
    assert -rewards[0] == pytest.approx(traj.cost, rel=1e-9)


def test_predict_protocol_shapes_and_bad_observations():
    ctrl = FixedPolePlacementController()
    obs = np.zeros(9)
    a, state = ctrl.predict(obs)
    assert a.shape == (1,) and state is None
    a, _ = ctrl.predict(obs[None, :], episode_start=np.array([True]))
    assert a.shape == (1, 1)
    with pytest.raises(ValueError, match=r"shape \(9,\)"):
        ctrl.predict(np.zeros(7))
    with pytest.raises(ValueError, match="finite"):
        ctrl.predict(np.full(9, np.nan))
    with pytest.raises(ValueError, match="history_length >= 4"):
        SelfTuningController(env=gym.make("EHA-v0", history_length=2))


def test_actions_are_the_rst_law_of_the_observation():
    """The fixed law is linear in the observation: check one step by hand."""
    ctrl = FixedPolePlacementController()
    f1, f2 = ctrl.design.F[1:]
    g0, g1, g2 = ctrl.design.G
    Kf = ctrl.design.Kf
    rng = np.random.default_rng(0)
    obs = np.r_[rng.uniform(0, 0.5, 5), rng.uniform(-0.05, 0.05, 4)]
    r, y = obs[0] * 0.1, obs[1:5] * 0.1
    u = obs[5:9] * 10.0
    expected = Kf * r - g0 * y[0] - g1 * y[1] - g2 * y[2] - f1 * u[0] - f2 * u[1]
    a, _ = ctrl.predict(obs)
    assert a[0] * 10.0 == pytest.approx(np.clip(expected, -10, 10), rel=1e-12)


def test_failed_redesign_keeps_last_good_design_and_never_emits_nan():
    ctrl = SelfTuningController.paper()
    good = ctrl.design
    # An estimate whose A and B share the root 0.5: the Sylvester matrix is singular.
    A = np.convolve([1.0, -0.5], [1.0, -1.2, 0.4])
    B = np.r_[0.0, np.convolve([1.0, -0.5], [0.01, 0.004])]
    common = ARXModel(A, B).theta
    ctrl.rls.reset(theta=ctrl._to_scaled(common), covariance=1e-12)
    ctrl._k = 10
    obs = np.r_[0.3, 0.2, 0.2, 0.2, 0.2, 0.0, 0.0, 0.0, 0.0]
    a, _ = ctrl.predict(obs)
    assert np.isfinite(a).all()
    assert ctrl.design is good
    assert ctrl.design_events and "coprime" in ctrl.design_events[-1].reason


def test_self_tuning_with_measurement_noise_stays_stable():
    env = gym.make("EHA-v0", measurement_noise_std=5e-5)
    ctrl = SelfTuningController(env=env)
    traj = rollout(env, ctrl, seed=1)
    assert not traj.terminated and np.all(np.isfinite(traj.voltage))
    assert window_metrics(traj, 35.0)["rmse"] < 0.02


@pytest.mark.parametrize(
    ("cls", "env_id"),
    [
        (SelfTuningController, "EHA-Random-v0"),
        (FixedPolePlacementController, "EHA-Random-v0"),
        (OracleController, "EHA-v0"),
    ],
)
def test_sb3_evaluate_policy_on_a_vec_env_equals_single_env_rollouts(cls, env_id):
    """A batch of 4 observations: per-row state, reset by episode_start.

    SB3's make_vec_env seeds env i with seed + i at the first reset; later episodes
    continue that env's generator. The same episodes, one single env per row with
    a fresh single controller, give the same (length, return) pairs.
    """
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy

    seed, n_envs, per_env = 3, 4, 2
    venv = make_vec_env(env_id, n_envs=n_envs, seed=seed, env_kwargs={"reward": "cost"})
    ctrl = cls(env=venv)
    rewards, lengths = evaluate_policy(
        ctrl, venv, n_eval_episodes=n_envs * per_env, return_episode_rewards=True
    )
    expected = []
    for i in range(n_envs):
        env = gym.make(env_id)
        for j in range(per_env):
            traj = rollout(env, cls(env=env), seed=seed + i if j == 0 else None)
            expected.append((len(traj.reward), round(-traj.cost, 6)))
    got = sorted(zip(lengths, rewards, strict=True))
    expected.sort()
    assert [n for n, _ in got] == [n for n, _ in expected]
    # Monitor rounds episode returns to 6 decimals.
    np.testing.assert_allclose(
        [r for _, r in got], [r for _, r in expected], rtol=0, atol=2e-6
    )
    assert len({r for _, r in got}) > 1 or env_id == "EHA-v0"  # distinct episodes


def test_self_tuning_docstring_lists_exactly_the_constructor_parameters():
    """``min_design_samples`` was documented but never accepted: docs and code agree."""
    import inspect
    import re

    doc = SelfTuningController.__doc__ or ""
    section = doc.split("Parameters\n    ----------\n")[1].split("\n    Attributes")[0]
    listed = set()
    for m in re.finditer(
        r"^    (\*\*)?([A-Za-z_]\w*(?:, [A-Za-z_]\w*)*)(?: :|$)", section, re.M
    ):
        listed.update(m.group(2).split(", "))
    params = set(inspect.signature(SelfTuningController.__init__).parameters)
    assert listed == params - {"self"}
    assert len(params - {"self"}) <= 12
    with pytest.raises(TypeError, match="min_design_samples"):
        SelfTuningController(min_design_samples=5)


@pytest.mark.parametrize("delay", [1, 3])
def test_delayed_oracle_switches_d_samples_after_the_change(delay):
    """OracleController(delay=d) on the paper's episode (change at sample 500).

    u(k) first acts on y(k+1): the oracle uses H' from k = 499, the delayed one
    from k = 499 + d, and the law before that is H's (the fixed design's).
    """
    env = gym.make("EHA-v0")
    fixed_law = FixedPolePlacementController(env=env).law
    oracle = OracleController(env=env)
    late = OracleController(env=env, delay=delay)
    obs, _ = env.reset(seed=0)
    oracle.reset()
    late.reset()
    laws = []
    for _ in range(520):
        oracle.predict(obs)
        late.predict(obs)
        laws.append((oracle.law, late.law))
        obs, *_ = env.step(np.zeros(1, dtype=np.float32))  # (any action)
    h_prime_law = laws[499][0]
    assert h_prime_law != fixed_law
    for k, (o, d) in enumerate(laws):
        assert o == (fixed_law if k < 499 else h_prime_law), k
        assert d == (fixed_law if k < 499 + delay else h_prime_law), k


def test_delayed_oracle_refuses_bad_delays():
    with pytest.raises(ValueError, match="delay must be an integer >= 0, got -1"):
        OracleController(delay=-1)
    with pytest.raises(ValueError, match="delay must be an integer >= 0, got 1.5"):
        OracleController(delay=1.5)
    with pytest.raises(ValueError, match="delay must be an integer >= 0, got -2"):
        OracleController()._make_batched(4).__class__(4, delay=-2)
