"""Tests of EHAVectorEnv."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import eha_gym  # noqa: F401  (registers the ids)
from eha_gym import paper_models
from eha_gym.vector_env import EHAVectorEnv

N = 5


def _multi_change_schedule():
    H, H2 = paper_models()
    H3 = eha_gym.ARXModel(H.A, H.B * 1.5, dt=H.dt, name="H with 1.5 B")
    # Two changes on sample 10 (0.46 s and 0.5 s), a third at 1.2 s.
    return [(0.0, H), (0.46, H2), (0.5, H3), (1.2, H)]


#: Configurations that draw nothing: the vector env is SyncVectorEnv bit for bit.
CONFIGS = {
    # Terminations through the small safety bound, truncations at 40 steps.
    "paper-short": ("EHA-v0", dict(duration=2.0, change_time=1.0, position_limit=0.06)),
    # EHA-Random-v0's id with a fixed schedule of three changes, a deterministic
    # reference of its own, a preview, float32 observations, a longer history.
    "fixed-sine-float32": (
        "EHA-Random-v0",
        dict(
            duration=2.5,
            schedule=_multi_change_schedule(),
            reference="sine",
            position_limit=0.08,
            history_length=5,
            preview_length=3,
            observation_dtype=np.float32,
        ),
    ),
}


def _assert_info_equal(got: dict, want: dict, where: str) -> None:
    assert set(got) == set(want), (where, set(got) ^ set(want))
    for key, w in want.items():
        g = got[key]
        if isinstance(w, dict):
            _assert_info_equal(g, w, f"{where}/{key}")
            continue
        g, w = np.asarray(g), np.asarray(w)
        if w.dtype == object:
            assert g.shape == w.shape, (where, key)
            for gi, wi in zip(g, w, strict=True):
                if isinstance(wi, np.ndarray):
                    np.testing.assert_array_equal(gi, wi, err_msg=f"{where}/{key}")
                else:
                    assert gi == wi, (where, key, gi, wi)
        else:
            assert g.dtype == w.dtype and g.shape == w.shape, (
                where,
                key,
                g.dtype,
                w.dtype,
            )
            np.testing.assert_array_equal(g, w, err_msg=f"{where}/{key}")


def _compare_with_sync(
    env_id, kwargs, mode, steps, seed=11, action_bound=1.6, reset_options=None
):
    vec = gym.make_vec(
        env_id,
        num_envs=N,
        vectorization_mode="vector_entry_point",
        autoreset_mode=mode,
        **kwargs,
    )
    sync = SyncVectorEnv(
        [
            lambda: gym.make(env_id, disable_env_checker=True, **kwargs)
            for _ in range(N)
        ],
        autoreset_mode=mode,
    )
    o_v, i_v = vec.reset(seed=seed, options=reset_options)
    o_s, i_s = sync.reset(seed=seed, options=reset_options)
    np.testing.assert_array_equal(o_v, o_s)
    assert o_v.dtype == o_s.dtype
    _assert_info_equal(i_v, i_s, "reset")
    rng = np.random.default_rng(seed)
    ends = 0
    for t in range(steps):
        # Saturating actions included by default: |a| up to 1.6.
        act = rng.uniform(-action_bound, action_bound, (N, 1)).astype(np.float32)
        out_v, out_s = vec.step(act), sync.step(act)
        for j, name in enumerate(("obs", "reward", "terminated", "truncated")):
            np.testing.assert_array_equal(
                out_v[j], out_s[j], err_msg=f"{name} step {t}"
            )
            assert out_v[j].dtype == out_s[j].dtype, (name, out_v[j].dtype)
        _assert_info_equal(out_v[4], out_s[4], f"step {t}")
        ends += int(np.sum(out_v[2] | out_v[3]))
    return ends, vec, sync


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_next_step_matches_sync_vector_env_of_single_envs(name):
    env_id, kwargs = CONFIGS[name]
    ends, vec, _ = _compare_with_sync(env_id, kwargs, AutoresetMode.NEXT_STEP, 220)
    assert isinstance(vec, EHAVectorEnv)
    assert ends >= 2 * N  # several autoresets per env were exercised


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP])
def test_long_episodes_and_in_bound_actions_match_sync_vector_env(mode):
    """Episodes of 150 steps (the history streams wrap every 64) and actions within
    the bounds (the vector env's no-clip path), with a preview."""
    kwargs = dict(
        duration=7.5,
        change_time=4.0,
        position_limit=0.12,
        preview_length=2,
    )
    ends, _, _ = _compare_with_sync("EHA-v0", kwargs, mode, steps=400, action_bound=1.0)
    assert ends >= N  # every env ended at least once (truncated at 150 steps)


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP])
def test_several_changes_per_episode_match_sync_vector_env(mode):
    """Three changes per episode, two on one sample. Actions within +-0.2 and a
    0.1 m bound give both truncations (episodes that reach the third change) and
    terminations (which desynchronise the envs, so that changes fall due at
    different steps and filed changes of reset envs go stale)."""
    kwargs = dict(duration=2.0, schedule=_multi_change_schedule(), position_limit=0.1)
    ends, vec, _ = _compare_with_sync(
        "EHA-v0", kwargs, mode, steps=400, action_bound=0.2
    )
    assert ends >= 2 * N


def test_manual_single_envs_terminations_truncations_and_rewards():
    """N plain single envs, auto-reset by hand, give the vector env's numbers."""
    kwargs = dict(duration=2.0, change_time=None, position_limit=0.05)
    vec = EHAVectorEnv(num_envs=N, **kwargs)
    singles = [gym.make("EHA-v0", disable_env_checker=True, **kwargs) for _ in range(N)]
    obs_v, _ = vec.reset(seed=3)
    obs_s = [e.reset(seed=3 + i)[0] for i, e in enumerate(singles)]
    np.testing.assert_array_equal(obs_v, np.array(obs_s))
    done = [False] * N
    rng = np.random.default_rng(0)
    seen_term = seen_trunc = 0
    for _ in range(130):
        act = rng.choice([-1.3, -0.4, 0.0, 0.5, 1.2], size=(N, 1)).astype(np.float32)
        act[0] = 0.0  # env 0 runs to its time limit
        obs_v, rew_v, term_v, trunc_v, info_v = vec.step(act)
        for i, env in enumerate(singles):
            if done[i]:
                o, info = env.reset()
                r, te, tr = 0.0, False, False
            else:
                o, r, te, tr, info = env.step(act[i])
            done[i] = te or tr
            seen_term += te
            seen_trunc += tr
            np.testing.assert_array_equal(obs_v[i], o)
            assert rew_v[i] == r and term_v[i] == te and trunc_v[i] == tr
            assert info_v["position"][i] == info["position"]
            assert info_v["saturated"][i] == info["saturated"]
            np.testing.assert_array_equal(info_v["theta"][i], info["theta"])
            if te:
                assert info_v["termination_reason"][i] == info["termination_reason"]
                assert info_v["_termination_reason"][i]
    assert seen_term > 0 and seen_trunc > 0


def test_first_step_by_hand_and_termination_penalty():
    """y(1) = b1 u(0) (plant at rest); a termination pays the remaining steps."""
    vec = EHAVectorEnv(num_envs=3, position_limit=0.05)
    vec.reset(seed=0)
    act = np.array([[0.1], [-2.0], [1.0]], np.float32)
    _, reward, terminated, _, info = vec.step(act)
    a = np.array([np.float32(0.1), -1.0, 1.0])
    np.testing.assert_allclose(info["position"], 0.01176 * 10.0 * a, rtol=1e-12)
    np.testing.assert_array_equal(info["saturated"], [False, True, False])
    np.testing.assert_array_equal(info["valve_voltage"], 10.0 * a)
    # |y| = 0.1176 m > 0.05 m -> terminated with 999 steps left at the bound.
    assert terminated.tolist() == [False, True, True]
    e = (0.05 - 0.1176) / 0.01
    stage = e * e + 0.01 * 1.0 + 0.01 * 1.0
    want = stage + 999 * (0.05 / 0.01) ** 2
    assert info["cost"][2] == pytest.approx(want, rel=1e-12)
    # The scaled reward: the stage cost (under the cap of 100) and 100 per step
    # left, at most 100 steps, over 10.
    assert reward[2] == pytest.approx(-(stage + 100 * 100) / 10, rel=1e-12)
    assert info["termination_reason"][1:].tolist() == ["position_limit"] * 2
    assert info["_termination_reason"].tolist() == [False, True, True]
    # Next step: env 2 is back at rest, reward 0, and reports no cost.
    _, reward, terminated, _, info = vec.step(np.zeros((3, 1), np.float32))
    assert reward[2] == 0.0 and not terminated[2] and info["time"][2] == 0.0
    assert info["_cost"].tolist() == [True, False, False]


def test_make_vec_spaces_and_data():
    envs = gym.make_vec(
        "EHA-Random-v0", num_envs=4, vectorization_mode="vector_entry_point"
    )
    assert isinstance(envs, EHAVectorEnv)
    assert envs.max_episode_steps is None and envs.max_steps == 1000
    single = gym.make("EHA-Random-v0")
    assert envs.single_observation_space == single.observation_space
    assert envs.single_action_space == single.action_space
    assert envs.observation_space.shape == (4, 9)
    assert envs.action_space.shape == (4, 1)
    assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    obs, info = envs.reset(seed=0)
    assert obs.shape == (4, 9) and obs.dtype == np.float64
    assert envs.observation_space.contains(obs)
    assert info["theta"].shape == (4, 6) and info["_theta"].all()
    envs.action_space.seed(0)
    for _ in range(30):
        obs2, reward, terminated, truncated, info2 = envs.step(
            envs.action_space.sample()
        )
        assert envs.observation_space.contains(obs2)
        assert reward.shape == (4,) and reward.dtype == np.float64
        assert terminated.dtype == np.bool_ and truncated.dtype == np.bool_
        assert not np.shares_memory(obs, obs2)
        assert not np.shares_memory(info["position"], info2["position"])
        obs, info = obs2, info2
    envs.close()


def test_bad_actions_and_arguments_raise():
    envs = EHAVectorEnv(num_envs=2)
    with pytest.raises(gym.error.ResetNeeded, match="reset"):
        envs.step(np.zeros((2, 1), np.float32))
    envs.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2, 1\), got shape \(2,\)"):
        envs.step(np.zeros(2, np.float32))
    with pytest.raises(ValueError, match=r"finite, got \[nan\] for env\(s\) \[1\]"):
        envs.step(np.array([[0.0], [np.nan]], np.float32))
    with pytest.raises(ValueError, match="num_envs must be an integer >= 1, got 0"):
        EHAVectorEnv(num_envs=0)
    with pytest.raises(ValueError, match="autoreset_mode"):
        EHAVectorEnv(num_envs=2, autoreset_mode="sometimes")
    with pytest.raises(ValueError, match="vectorization_mode='sync'"):
        EHAVectorEnv(num_envs=2, autoreset_mode=AutoresetMode.SAME_STEP)
    with pytest.raises(ValueError, match="u_max must be positive"):
        EHAVectorEnv(num_envs=2, u_max=-1.0)
    with pytest.raises(ValueError, match="ARX plants only, got plant='physical'"):
        EHAVectorEnv(num_envs=2, plant="physical")
    with pytest.raises(ValueError, match="unknown reset option"):
        envs.reset(options={"colour": 1})
    with pytest.raises(
        ValueError, match=r"seed must be an integer >= 0 or None.*\[1, 2\]"
    ):
        envs.reset(seed=[1, 2])
    with pytest.raises(ValueError, match="seed must be an integer >= 0 or None.*-1"):
        envs.reset(seed=-1)


def test_package_registers_vector_entry_point():
    for env_id in ("EHA-v0", "EHA-Random-v0"):
        assert gym.spec(env_id).vector_entry_point == "eha_gym.vector_env:EHAVectorEnv"


def test_theta_is_read_only_and_kept_infos_stay_right_across_the_change():
    """info["theta"] is shared between steps until a change, so it is read-only;
    the array returned before the change still holds H after it."""
    H, H2 = paper_models()
    envs = gym.make_vec(
        "EHA-v0", num_envs=3, vectorization_mode="vector_entry_point", change_time=1.0
    )
    _, info = envs.reset(seed=0)
    before = info["theta"]
    with pytest.raises(ValueError, match="read-only"):
        before[0, 0] = 1.0
    for _ in range(20):  # through the change at sample 20
        *_, info = envs.step(np.zeros((3, 1), np.float32))
    want_h = np.r_[H.A[1:], H.B[1:]]
    want_h2 = np.r_[H2.A[1:], H2.B[1:]]
    np.testing.assert_array_equal(before, np.tile(want_h, (3, 1)))
    np.testing.assert_array_equal(info["theta"], np.tile(want_h2, (3, 1)))


def test_batched_arx_output_equals_the_float_path_bit_for_bit():
    from eha_gym.core.dynamics import arx_output

    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(3, 50)), rng.normal(size=(3, 50))
    y, u = rng.normal(size=(3, 50)), rng.normal(size=(3, 50))
    got = arx_output(a, b, y, u)
    want = [
        arx_output(
            tuple(a[:, i].tolist()),
            tuple(b[:, i].tolist()),
            y[:, i].tolist(),
            u[:, i].tolist(),
        )
        for i in range(50)
    ]
    # The generic loops, as a third reading of the same equation.
    loops = [
        (
            0.0
            - a[0, i] * y[0, i]
            - a[1, i] * y[1, i]
            - a[2, i] * y[2, i]
            + b[0, i] * u[0, i]
            + b[1, i] * u[1, i]
            + b[2, i] * u[2, i]
        )
        for i in range(50)
    ]
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(got, loops)


@pytest.mark.parametrize("na, nb", [(1, 1), (2, 4), (4, 2)])
def test_batched_arx_output_at_other_orders_equals_a_float_loop(na, nb):
    from eha_gym.core.dynamics import arx_output

    rng = np.random.default_rng(na * 10 + nb)
    a, b = rng.normal(size=(na, 20)), rng.normal(size=(nb, 20))
    y, u = rng.normal(size=(na + 1, 20)), rng.normal(size=(nb, 20))  # y longer
    got = arx_output(a, b, y, u)
    for i in range(20):
        want = 0.0
        for j in range(na):
            want = want - float(a[j, i]) * float(y[j, i])
        for j in range(nb):
            want = want + float(b[j, i]) * float(u[j, i])
        assert got[i] == want, (i, got[i], want)


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP])
def test_non_finite_outputs_terminate_like_the_single_env(mode):
    """A plant that overflows to infinity in one sample (a1 = -1e308) ends the
    episode with reason "non_finite", a finite reward and finite observations, the
    same in both envs."""
    model = eha_gym.ARXModel([1.0, -1e308, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0])
    kwargs = dict(schedule=model, position_limit=1e100, duration=1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow warning may escape
        ends, vec, _ = _compare_with_sync("EHA-v0", kwargs, mode, steps=30)
    assert ends >= 2 * N
    # From a fresh reset, full command: y(1) = 10 m (beyond the bound? no: 1e100),
    # y(2) = 1e308 * 10 = inf -> "non_finite", with a finite reward.
    vec.reset(seed=0)
    vec.step(np.ones((N, 1), np.float32))
    obs, reward, terminated, _, info = vec.step(np.ones((N, 1), np.float32))
    assert terminated.all() and list(info["termination_reason"]) == ["non_finite"] * N
    assert np.isfinite(reward).all() and np.isfinite(obs).all()


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP])
def test_diverging_plants_nan_inf_and_far_beyond_the_bound_match_sync(mode):
    """y(k+1) = 1e308 y(k) + u(k) - 1e308 u(k-1), summed left to right: NaN (inf -
    inf), +-inf and finite outputs far beyond cost_position's 30 m, all within 30
    steps, compared with SyncVectorEnv bit for bit; no warning escapes."""
    model = eha_gym.ARXModel([1.0, -1e308, 0.0, 0.0], [0.0, 1.0, -1e308, 0.0])
    kwargs = dict(schedule=model, position_limit=3.0, duration=1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ends, _, _ = _compare_with_sync("EHA-v0", kwargs, mode, steps=30)
    assert ends >= 2 * N


def test_huge_bound_overflows_the_float32_observation_not_the_cost():
    """A bound of 1e100: y overflows to inf inside the episode, and a finite y of
    ~1e101 scaled into a float32 observation overflows (clipped), as in the single
    env."""
    model = eha_gym.ARXModel([1.0, -1e200, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0])
    kwargs = dict(
        schedule=model,
        position_limit=1e100,
        duration=1.0,
        observation_dtype=np.float32,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ends, _, _ = _compare_with_sync(
            "EHA-v0", kwargs, AutoresetMode.NEXT_STEP, steps=20
        )
    assert ends >= N


def test_theta_kept_across_autoresets_that_change_no_parameters():
    """An autoreset before the change leaves info["theta"] the same array (nothing
    moved); the change, and the reset of an env past it, give a new one with H."""
    H, H2 = paper_models()
    want_h, want_h2 = np.r_[H.A[1:], H.B[1:]], np.r_[H2.A[1:], H2.B[1:]]
    envs = EHAVectorEnv(num_envs=2, duration=2.0, change_time=1.0)
    _, info = envs.reset(seed=0)
    first = info["theta"]
    push = np.array([[1.0], [0.0]], np.float32)  # env 0 runs into the bound
    for _ in range(12):
        *_, info = envs.step(push)
    assert envs.steps[0] < envs.steps[1] == 12  # env 0 was reset (before sample 20)
    assert info["theta"] is first
    still = np.zeros((2, 1), np.float32)
    for _ in range(8):  # env 1 reaches its change at sample 20, env 0 does not
        *_, info = envs.step(still)
    np.testing.assert_array_equal(info["theta"], np.stack([want_h, want_h2]))
    for _ in range(22):  # env 1 truncates at 40 and starts again on H
        *_, info = envs.step(still)
    assert envs.steps[1] == 1
    np.testing.assert_array_equal(info["theta"][1], want_h)


def test_termination_reasons_exact_fresh_writable_and_kept_as_returned():
    """info["termination_reason"] is "position_limit" exactly where an env
    terminated and None elsewhere, at every step; every step's array is a new,
    writable one, and one the caller keeps (and writes) is never written again."""
    N = 64
    envs = gym.make_vec(
        "EHA-v0", num_envs=N, vectorization_mode="vector_entry_point",
        position_limit=0.05,
    )  # fmt: skip
    envs.reset(seed=1)
    rng = np.random.default_rng(1)
    kept, ended = [], 0
    for t in range(150):
        _, _, terminated, _, info = envs.step(
            rng.uniform(-1, 1, (N, 1)).astype(np.float32)
        )
        reason = info.get("termination_reason")
        if reason is None:
            assert not terminated.any()
            continue
        ended += int(terminated.sum())
        want = [("position_limit" if t_ else None) for t_ in terminated.tolist()]
        assert reason.tolist() == want, t
        assert all(reason is not r for r, _ in kept), t
        reason[~terminated] = "mine"  # the caller's to write
        kept.append((reason, reason.tolist()))
    assert ended > 3 * N and len(kept) > 30
    for arr, values in kept:
        assert arr.tolist() == values
