"""Property-based tests (hypothesis): env invariants, Diophantine identity, RLS.

(issue: Robustness.) Random third-order ARX models are built from random roots (A:
stable or with one unstable real pole; B: a gain and two roots kept away from A's, so
A and B are coprime), random schedules of 1-3 sample-aligned changes, random
references from :mod:`eha_gym.core.references`, random seeds and actions. The expected
values are independent of the code under test: the model in force is looked up from
the schedule by hand, the Diophantine identity is checked with numpy's convolution.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import eha_gym  # noqa: F401
from baselines.design.pole_placement import solve_diophantine
from baselines.estimation.rls import RecursiveLeastSquares
from eha_gym import ARXModel, ModelSchedule
from eha_gym.core.references import REFERENCES

DT = 0.05
N_STEPS = 80  # 4 s episodes keep the file fast
SETTINGS = settings(
    max_examples=100,
    deadline=None,
    # The same examples on every run (CI included): a failure is reproducible.
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.large_base_example],
)


def _poly(roots: list[complex]) -> np.ndarray:
    return np.real_if_close(np.poly(roots)).astype(np.float64)


@st.composite
def a_roots(draw: st.DrawFn, unstable: bool) -> list[complex]:
    """Three roots: a real pair and a real or complex third one."""
    if draw(st.booleans()):
        r = draw(st.floats(0.1, 0.95))
        phi = draw(st.floats(0.1, 2.5))
        roots = [r * np.exp(1j * phi), r * np.exp(-1j * phi)]
    else:
        roots = [draw(st.floats(-0.9, 0.95)), draw(st.floats(-0.9, 0.95))]
    if unstable:
        roots.append(draw(st.floats(1.01, 1.1)))
    else:
        roots.append(draw(st.floats(-0.9, 0.99)))
    return roots


@st.composite
def arx_models(draw: st.DrawFn, stable: bool | None = None) -> ARXModel:
    """A random coprime third-order ARX model."""
    unstable = draw(st.booleans()) if stable is None else not stable
    ra = draw(a_roots(unstable))
    A = _poly(ra)
    rb: list[float] = []
    for _ in range(2):
        z = draw(st.floats(-1.5, 1.5))
        # Step away from A's roots (and the other zero): at most 5 steps of 0.11.
        while min(abs(z - r) for r in ra) <= 0.05 or any(abs(z - w) < 1e-3 for w in rb):
            z += 0.11
        rb.append(z)
    gain = draw(st.floats(0.002, 0.05)) * draw(st.sampled_from([1.0, -1.0]))
    B = np.r_[0.0, gain * _poly(rb)]
    return ARXModel(A, B, dt=DT)


@st.composite
def schedules(draw: st.DrawFn) -> ModelSchedule:
    """1-3 changes at distinct sample-aligned times inside the episode."""
    n_changes = draw(st.integers(1, 3))
    ks = sorted(
        draw(
            st.lists(
                st.integers(1, N_STEPS - 1),
                min_size=n_changes,
                max_size=n_changes,
                unique=True,
            )
        )
    )
    models = [draw(arx_models()) for _ in range(n_changes + 1)]
    times = [0.0] + [k * DT for k in ks]
    return ModelSchedule(tuple(zip(times, models, strict=True)))


def _model_index(schedule: ModelSchedule, k: int) -> int:
    # Independent of ModelSchedule.index_at_samples: entry i is in force from its
    # time on (times are sample-aligned up to rounding).
    idx = 0
    for i, (t, _) in enumerate(schedule.entries):
        if k * DT >= t - 1e-9:
            idx = i
    return idx


@SETTINGS
@given(
    schedule=schedules(),
    reference=st.sampled_from(sorted(REFERENCES)),
    seed=st.integers(0, 2**31 - 1),
    noise=st.sampled_from([0.0, 5e-5]),
    actions=st.lists(st.floats(-1.5, 1.5), min_size=N_STEPS, max_size=N_STEPS),
)
def test_env_invariants_on_random_models_schedules_and_actions(
    schedule, reference, seed, noise, actions
):
    env = gym.make(
        "EHA-v0",
        schedule=schedule,
        reference=reference,
        duration=N_STEPS * DT,
        measurement_noise_std=noise,
        max_episode_steps=None,
    )
    base = env.unwrapped
    lay = base.observation_layout
    obs, info = env.reset(seed=seed)
    k = 0
    truncated = terminated = False
    while True:
        assert env.observation_space.contains(obs) and np.all(np.isfinite(obs))
        # Measured position, scaled by 0.1 m (clipped at 1 m in the observation).
        shown = np.clip(info["measured_position"] / 0.1, -10, 10)
        assert obs[lay.position][0] == pytest.approx(shown, rel=1e-14, abs=1e-300)
        assert math.isfinite(info["position"])
        entry = _model_index(schedule, k)
        np.testing.assert_array_equal(info["theta"], schedule.models[entry].theta)
        assert info["time"] == k * base.dt
        if terminated or truncated:
            break
        a = actions[k]
        obs, reward, terminated, truncated, info = env.step(np.array([a], np.float32))
        k += 1
        assert math.isfinite(reward) and reward <= 0.0
        assert info["saturated"] == (abs(np.float32(a)) > 1.0)
    if terminated:
        assert k <= N_STEPS and info["termination_reason"] in ("position_limit",)
        assert abs(info["position"]) > base.position_limit
    else:
        assert truncated and k == N_STEPS  # exactly at max_steps
        assert "termination_reason" not in info


@SETTINGS
@given(model=arx_models(), t_roots=st.lists(st.floats(-0.9, 0.9), max_size=5))
def test_diophantine_identity_on_random_coprime_models(model, t_roots):
    T = _poly(t_roots) if t_roots else np.array([1.0])
    F, G = solve_diophantine(model.A, model.B, T)
    AF, BG = np.convolve(model.A, F), np.convolve(model.B, G)
    n = max(AF.size, BG.size, T.size)
    lhs = np.pad(AF, (0, n - AF.size)) + np.pad(BG, (0, n - BG.size))
    T_pad = np.pad(T, (0, n - T.size))
    assert F[0] == 1.0
    np.testing.assert_allclose(lhs, T_pad, atol=1e-8 * max(1.0, np.abs(T).max()))


@SETTINGS
@given(
    seed=st.integers(0, 2**31 - 1),
    p=st.integers(1, 6),
    n=st.integers(1, 400),
    forgetting=st.floats(0.9, 1.0),
    guard=st.sampled_from(["trace", "none"]),
    scale=st.sampled_from([1e-3, 1.0, 1e3]),
    rank=st.sampled_from(["full", "one", "zero-tail"]),
)
def test_rls_stays_symmetric_positive_definite_on_random_data(
    seed, p, n, forgetting, guard, scale, rank
):
    rng = np.random.default_rng(seed)
    if guard == "none" and forgetting < 1.0 and rank != "full":
        # Documented limit: with no guard P winds up under poor excitation.
        forgetting = 1.0
    rls = RecursiveLeastSquares(
        rng.standard_normal(p), 10.0, forgetting, windup_guard=guard
    )
    theta = rng.standard_normal(p)
    direction = rng.standard_normal(p)
    for k in range(n):
        if rank == "full":
            phi = scale * rng.standard_normal(p)
        elif rank == "one":
            phi = scale * rng.standard_normal() * direction
        else:
            phi = scale * rng.standard_normal(p) * (k < n // 2)
        rls.update(phi, phi @ theta + 0.01 * rng.standard_normal())
    P = rls.covariance
    assert np.all(np.isfinite(P)) and np.all(np.isfinite(rls.theta))
    np.testing.assert_array_equal(P, P.T)
    np.linalg.cholesky(P)  # raises if not positive definite
    if guard == "trace":
        assert np.trace(P) <= rls.max_trace * (1 + 1e-12)


#: The references that draw nothing (the vector env draws the others from its own
#: generator: tests/test_vector_draws.py replays those).
DETERMINISTIC_REFERENCES = sorted(n for n, c in REFERENCES.items() if not c().random)


@settings(SETTINGS, max_examples=30)
@given(
    schedule=schedules(),
    reference=st.sampled_from(DETERMINISTIC_REFERENCES),
    seed=st.integers(0, 2**31 - 1),
    preview=st.integers(0, 2),
    bound=st.sampled_from([0.5, 1.0, 1.5]),
)
def test_vector_env_equals_single_envs_on_random_scenarios(
    schedule, reference, seed, preview, bound
):
    """The native vector env (3 envs) against SyncVectorEnv of single envs, bit for
    bit, through autoresets: random models and 1-3 changes, every reference that
    draws nothing, previews and actions in and beyond the bounds."""
    from gymnasium.vector import SyncVectorEnv

    kwargs = dict(
        schedule=schedule,
        reference=reference,
        duration=N_STEPS * DT,
        preview_length=preview,
    )
    n = 3
    vec = gym.make_vec(
        "EHA-v0", num_envs=n, vectorization_mode="vector_entry_point", **kwargs
    )
    sync = SyncVectorEnv(
        [lambda: gym.make("EHA-v0", disable_env_checker=True, **kwargs)] * n
    )
    o_v, _ = vec.reset(seed=seed)
    o_s, _ = sync.reset(seed=seed)
    np.testing.assert_array_equal(o_v, o_s)
    rng = np.random.default_rng(seed)
    for t in range(N_STEPS + 15):  # past the first autoreset
        act = rng.uniform(-bound, bound, (n, 1)).astype(np.float32)
        got, want = vec.step(act), sync.step(act)
        for j in range(4):
            np.testing.assert_array_equal(got[j], want[j], err_msg=f"{j} at {t}")
        for key in ("time", "reference", "position", "measured_position", "theta"):
            np.testing.assert_array_equal(got[4][key], want[4][key], err_msg=key)
