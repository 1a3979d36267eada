"""The compiled ARX vector step (``compiled.arx_vector_kernel``) against numpy.

``EHAVectorEnv.step`` runs one compiled loop over the envs where numba is there
(``_fused_step``: the plant, the cost and reward, the measurement, the observation
row) and its numpy calls with ``EHA_GYM_NUMBA=0``. The reference is the numpy path
(itself held to ``SyncVectorEnv`` of single envs by tests/test_vector_env.py, which
runs on whichever path the environment selects): two envs built and seeded alike,
one stepped compiled and one in numpy, must return the same bits (tolerance 0) in
every array of every step, through terminations, truncations, autoresets, model
changes, noise and diverging plants.
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from _compare import assert_tree
from gymnasium.vector import AutoresetMode

import eha_gym
from eha_gym import RandomChangeSampler
from eha_gym.core import compiled
from eha_gym.physical_vector_env import HydraulicVectorEnv
from eha_gym.vector_env import EHAVectorEnv

pytest.importorskip("numba")  # in the test extra: CI runs these

N = 64
MODES = [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP]


def _same_bytes(g, w, where):
    assert g.dtype == w.dtype, (where, g.dtype, w.dtype)
    # bit for bit: the same bytes (a -0.0 for a 0.0 or two NaNs apart fail)
    assert g.tobytes() == w.tobytes(), (where, g, w)


def _equal(got, want, where):
    assert_tree(got, want, where, _same_bytes)


def _gentle_first(t, rng):
    """Envs 0..15 gentle (they reach their change), the others up to +-1.6."""
    a = rng.uniform(-1.6, 1.6, (N, 1))
    a[:16] *= 0.02
    return a.astype(np.float32)


def _run(
    monkeypatch,
    env_id,
    kwargs,
    mode,
    steps,
    bound=1.6,
    seed=3,
    actions=None,
    raw=None,
):
    """Step a compiled and a numpy env alike; returns (terminations, the fast env).

    ``raw``: a list to append each step's plant outputs as they came (row ``w``).
    """
    make = dict(num_envs=N, vectorization_mode="vector_entry_point")
    fast = gym.make_vec(env_id, autoreset_mode=mode, **make, **kwargs).unwrapped
    slow = gym.make_vec(env_id, autoreset_mode=mode, **make, **kwargs).unwrapped
    assert isinstance(fast, EHAVectorEnv) and fast._fusable
    calls = []  # per compiled step, the number of distinct coefficient columns
    fused = fast._fused_step

    def counted(w, *args):
        calls.append(np.unique(fast._coef, axis=1).shape[1])
        out = fused(w, *args)
        if raw is not None:  # (before a same-step autoreset zeroes them)
            raw.append(fast._plant_hist[w, 0].copy())
        return out

    fast._fused_step = counted  # type: ignore[method-assign]
    slow._fused_step = None  # type: ignore[assignment]  (never called)
    _equal(fast.reset(seed=seed), slow.reset(seed=seed), "reset")
    rng = np.random.default_rng(seed)
    ends = 0
    for t in range(steps):
        if actions is None:
            act = rng.uniform(-bound, bound, (N, 1)).astype(np.float32)
        else:
            act = actions(t, rng)
        monkeypatch.setenv(compiled.ENV_VAR, "1")
        got = fast.step(act)
        monkeypatch.setenv(compiled.ENV_VAR, "0")
        want = slow.step(act)
        _equal(got, want, f"step {t}")
        ends += int(np.count_nonzero(want[2]))
    assert len(calls) == steps
    fast.models_at_once = max(calls)
    return ends, fast


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("reward", ["scaled", "cost"])
def test_random_actions_with_autoresets_and_the_paper_change(monkeypatch, mode, reward):
    # EHA-v0's paper schedule (H -> H' at 1 s), 40-step episodes, a small bound:
    # ~half the envs terminate, the others truncate across the change.
    kwargs = dict(duration=2.0, change_time=1.0, position_limit=0.08, reward=reward)

    ends, env = _run(monkeypatch, "EHA-v0", kwargs, mode, 130, actions=_gentle_first)
    assert ends >= N  # terminations, autoresets
    assert env.models_at_once == 2  # H and H' in force at once: per-env coefficients
    assert not env._arx_coef  # (the compiled path never sets the numpy's)


@pytest.mark.parametrize("mode", MODES)
def test_random_change_sampler_noise_preview_float64(monkeypatch, mode):
    # Per-env coefficients (EHA-Random-v0's sampler), measurement noise read per
    # env out of lock step, a preview, float64 observations.
    kwargs = dict(
        duration=2.0,
        schedule=RandomChangeSampler(change_time_range=(0.3, 1.7), gain_range=(0.5, 3)),
        measurement_noise_std=1e-3,
        position_limit=0.06,
        preview_length=3,
        observation_dtype=np.float64,
    )
    ends, env = _run(
        monkeypatch, "EHA-Random-v0", kwargs, mode, 100, actions=_gentle_first
    )
    assert ends >= N and env.models_at_once >= 8  # several drawn models at once


def test_random_references_float32_noise_and_in_bound_actions(monkeypatch):
    kwargs = dict(
        duration=2.5,
        reference="random_steps",
        measurement_noise_std=5e-4,
        history_length=5,
        observation_dtype=np.float32,
    )
    _run(monkeypatch, "EHA-v0", kwargs, MODES[0], 120, bound=0.9)


@pytest.mark.parametrize("mode", MODES)
def test_diverging_plants_nan_inf_and_far_beyond_the_bound(monkeypatch, mode):
    # y(k+1) = 1e308 y(k) + u(k) - 1e308 u(k-1), summed left to right: from rest
    # y(1) = u(0); where 1.8 < |y(1)| < 3 (within the bound) y(2) = inf - inf =
    # NaN; where |y(1)| < 1.8 the terms cancel to ~0, and the next step's
    # -1e308 u is ~1e308 (far beyond cost_position's 30 m) or -+inf. Every value
    # is compared bit for bit.
    model = eha_gym.ARXModel([1.0, -1e308, 0.0, 0.0], [0.0, 1.0, -1e308, 0.0])
    kwargs = dict(schedule=model, position_limit=3.0, duration=1.0)
    raw: list[np.ndarray] = []
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow warning may escape
        ends, _ = _run(monkeypatch, "EHA-v0", kwargs, mode, 30, raw=raw)
    y = np.concatenate(raw)
    seen = {
        "nan": int(np.isnan(y).sum()),
        "inf": int(np.isinf(y).sum()),
        "far": int((np.abs(y[np.isfinite(y)]) > 30.0).sum()),
    }
    assert ends >= 5 * N
    assert all(v > 0 for v in seen.values()), seen


def test_huge_bound_overflows_the_observation_not_the_cost(monkeypatch):
    # a bound of 1e100: y = 1e308 * 10 overflows to inf inside the episode, and a
    # finite y of ~1e101 scaled into a float32 observation overflows (clipped)
    model = eha_gym.ARXModel([1.0, -1e200, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0])
    kwargs = dict(
        schedule=model,
        position_limit=1e100,
        duration=1.0,
        observation_dtype=np.float32,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ends, _ = _run(monkeypatch, "EHA-v0", kwargs, MODES[0], 20)
    assert ends >= N


def test_other_orders_and_subclasses_stay_on_numpy():
    low = eha_gym.ARXModel([1.0, -0.9], [0.0, 0.1])  # na = nb = 1
    env = gym.make_vec(
        "EHA-v0", num_envs=2, vectorization_mode="vector_entry_point", schedule=low
    ).unwrapped
    assert not env._fusable
    env.reset(seed=0)
    env.step(np.full((2, 1), 0.5, np.float32))  # the numpy path, whatever the flag
    assert not HydraulicVectorEnv(num_envs=2)._fusable


def test_bad_actions_still_raise_on_the_compiled_path(monkeypatch):
    monkeypatch.setenv(compiled.ENV_VAR, "1")
    env = gym.make_vec("EHA-v0", num_envs=3, vectorization_mode="vector_entry_point")
    env.reset(seed=0)
    bad = np.zeros((3, 1), np.float32)
    bad[1, 0] = np.nan
    with pytest.raises(ValueError, match=r"actions must be finite, got \[nan\]"):
        env.step(bad)
