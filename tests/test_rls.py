"""Tests of baselines.estimation.rls against independent references (batch least squares, closed
forms, scipy simulation), never against the estimator's own output."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from baselines.estimation.batched_rls import BatchedRecursiveLeastSquares
from baselines.estimation.rls import RecursiveLeastSquares

# Paper model H (sign-consistent, project default).
A_H = np.array([1.0, -1.841, 0.9311, -0.08952])
B_H = np.array([0.0, 0.01176, -0.01463, 0.00589])
THETA_H = np.concatenate([A_H[1:], B_H[1:]])


def random_spd(rng: np.random.Generator, p: int, scale: float = 10.0) -> np.ndarray:
    M = rng.standard_normal((p, p))
    return scale * (M @ M.T / p + np.eye(p))


def arx_regressors(y: np.ndarray, u: np.ndarray) -> np.ndarray:
    """phi(k) = [-y(k-1), -y(k-2), -y(k-3), u(k-1), u(k-2), u(k-3)] for k = 3..N-1."""
    N = y.size
    cols = [-y[3 - i : N - i] for i in (1, 2, 3)] + [
        u[3 - i : N - i] for i in (1, 2, 3)
    ]
    return np.column_stack(cols)


def prbs(rng: np.random.Generator, n: int, hold: int = 3) -> np.ndarray:
    levels = rng.choice([-1.0, 1.0], size=n // hold + 1)
    return np.repeat(levels, hold)[:n]


# ---------------------------------------------------------------------------------
# Equivalence with batch (regularised, weighted) least squares
# ---------------------------------------------------------------------------------


@pytest.mark.parametrize("guard", ["none", "trace"])
def test_lambda_one_equals_regularised_batch_solution(guard: str) -> None:
    rng = np.random.default_rng(1)
    p, N = 6, 80
    theta0 = rng.standard_normal(p)
    P0 = random_spd(rng, p)
    Phi = rng.standard_normal((N, p))
    Y = Phi @ rng.standard_normal(p) + 0.1 * rng.standard_normal(N)

    rls = RecursiveLeastSquares(theta0, P0, 1.0, windup_guard=guard)
    for phi, y in zip(Phi, Y, strict=True):
        rls.update(phi, y)

    R0 = np.linalg.inv(P0)
    R = Phi.T @ Phi + R0
    theta_ref = np.linalg.solve(R, Phi.T @ Y + R0 @ theta0)
    P_ref = np.linalg.inv(R)
    np.testing.assert_allclose(rls.theta, theta_ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(rls.covariance, P_ref, rtol=1e-9, atol=1e-13)
    assert rls.n_updates == N


@pytest.mark.parametrize("lam", [0.9, 0.98])
def test_forgetting_equals_weighted_regularised_minimiser(lam: float) -> None:
    rng = np.random.default_rng(2)
    p, N = 6, 120
    theta0 = rng.standard_normal(p)
    P0 = random_spd(rng, p, scale=5.0)
    Phi = rng.standard_normal((N, p))
    Y = Phi @ rng.standard_normal(p) + 0.3 * rng.standard_normal(N)

    rls = RecursiveLeastSquares(theta0, P0, lam, windup_guard="none")
    for phi, y in zip(Phi, Y, strict=True):
        rls.update(phi, y)

    # Minimiser of sum_k lam^(N-k) e_k^2 + lam^N (theta-theta0)' P0^-1 (theta-theta0):
    # the weighted normal equations, solved directly.
    w = lam ** (N - 1 - np.arange(N))  # sample k = 0..N-1 has weight lam^(N-1-k)
    R0 = np.linalg.inv(P0)
    R = (Phi * w[:, None]).T @ Phi + lam**N * R0
    rhs = (Phi * w[:, None]).T @ Y + lam**N * R0 @ theta0
    theta_ref = np.linalg.solve(R, rhs)
    np.testing.assert_allclose(rls.theta, theta_ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(rls.covariance, np.linalg.inv(R), rtol=1e-9, atol=1e-13)
    # ... and it really is the minimiser: the gradient of the cost vanishes there.
    grad = -2 * (Phi * w[:, None]).T @ (Y - Phi @ rls.theta) + 2 * lam**N * R0 @ (
        rls.theta - theta0
    )
    assert np.linalg.norm(grad) < 1e-8


def test_default_guard_is_inactive_on_excited_data() -> None:
    rng = np.random.default_rng(3)
    Phi = rng.standard_normal((200, 6))
    Y = Phi @ THETA_H
    a = RecursiveLeastSquares(np.zeros(6), 100.0, 0.98)
    b = RecursiveLeastSquares(np.zeros(6), 100.0, 0.98, windup_guard="none")
    for phi, y in zip(Phi, Y, strict=True):
        a.update(phi, y)
        b.update(phi, y)
    np.testing.assert_array_equal(a.theta, b.theta)
    np.testing.assert_array_equal(a.covariance, b.covariance)
    assert a.max_trace == pytest.approx(600.0)


# ---------------------------------------------------------------------------------
# The paper's plant; numerical health
# ---------------------------------------------------------------------------------


# With lam = 1 the prior's bias is ~ |theta| / (P0 lambda_min(Phi'Phi)), and
# lambda_min ~ 4e-3 here (the lagged outputs are nearly collinear): hence P0 = 1e10.
@pytest.mark.parametrize(("lam", "P0"), [(1.0, 1e10), (0.98, 1e3)])
def test_recovers_arx_h_from_noise_free_data(lam: float, P0: float) -> None:
    rng = np.random.default_rng(4)
    u = prbs(rng, 1500)
    y = lfilter(B_H, A_H, u)  # independent simulation of A y = B u
    Phi = arx_regressors(y, u)
    Y = y[3:]
    np.testing.assert_allclose(Phi @ THETA_H, Y, atol=1e-9)  # regressor convention

    rls = RecursiveLeastSquares(np.zeros(6), P0, lam)
    for phi, yk in zip(Phi, Y, strict=True):
        rls.update(phi, yk)
    np.testing.assert_allclose(rls.theta, THETA_H, atol=1e-6)


@pytest.mark.parametrize("guard", ["none", "trace"])
def test_covariance_stays_exactly_symmetric_and_pd(guard: str) -> None:
    rng = np.random.default_rng(5)
    rls = RecursiveLeastSquares(np.zeros(6), 100.0, 0.98, windup_guard=guard)
    Phi = rng.standard_normal((10_000, 6)) * rng.uniform(0.0, 2.0, (10_000, 1))
    Y = Phi @ THETA_H + 0.01 * rng.standard_normal(10_000)
    for k in range(10_000):
        rls.update(Phi[k], Y[k])
        if k % 500 == 0 or k == 9_999:
            P = rls.covariance
            assert np.array_equal(P, P.T)
            assert np.all(np.isfinite(P))
            assert np.linalg.eigvalsh(P)[0] > 0.0
    np.testing.assert_allclose(rls.theta, THETA_H, atol=1e-2)


# ---------------------------------------------------------------------------------
# Windup guards
# ---------------------------------------------------------------------------------


def test_windup_without_guard_follows_closed_form() -> None:
    P0 = np.diag([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    rls = RecursiveLeastSquares(np.zeros(6), P0, 0.98, windup_guard="none")
    for _ in range(500):
        rls.update(np.zeros(6), 0.0)
    # Notes: trace 21 -> 21 * 0.98^-500 ~ 5.2e5 in 25 s.
    np.testing.assert_allclose(rls.covariance, P0 * 0.98**-500, rtol=1e-12)
    for _ in range(4500):
        rls.update(np.zeros(6), 0.0)
    np.testing.assert_allclose(rls.covariance, P0 * 0.98**-5000, rtol=1e-10)
    assert np.trace(rls.covariance) > 1e44


def test_trace_guard_bounds_windup_for_zero_and_constant_regressors() -> None:
    for phi in (np.zeros(6), np.full(6, 0.7)):
        rls = RecursiveLeastSquares(np.zeros(6), 10.0, 0.98, windup_guard="trace")
        assert rls.max_trace == pytest.approx(60.0)
        for _ in range(5000):
            rls.update(phi, 0.3)
            assert np.trace(rls.covariance) <= 60.0 * (1 + 1e-12)
        P = rls.covariance
        assert np.array_equal(P, P.T)
        assert np.linalg.eigvalsh(P)[0] > 0.0
    # A custom bound.
    rls = RecursiveLeastSquares(np.zeros(6), 10.0, 0.9, max_trace=100.0)
    for _ in range(200):
        rls.update(np.zeros(6), 0.0)
    assert np.trace(rls.covariance) == pytest.approx(100.0, rel=1e-12)


def test_constant_regressor_winds_up_without_guard() -> None:
    phi = np.full(6, 0.7)
    plain = RecursiveLeastSquares(np.zeros(6), 10.0, 0.98, windup_guard="none")
    for _ in range(500):
        plain.update(phi, 0.3)
    # P0 = 10 I is isotropic, so the 5 directions orthogonal to phi evolve alone:
    # each grows like 10 * 0.98^-t; the excited one converges to (1-lam)/|phi|^2.
    trace_ref = 50.0 * 0.98**-500 + 0.02 / (6 * 0.49)
    assert np.trace(plain.covariance) == pytest.approx(trace_ref, rel=1e-6)
    # Left alone, the wound-up P loses positive definiteness in floating point: the
    # estimator says so instead of returning garbage.
    with pytest.raises(ValueError, match="no longer positive definite.*windup"):
        for _ in range(4500):
            plain.update(phi, 0.3)


def test_guard_errors() -> None:
    with pytest.raises(ValueError, match="windup_guard must be one of .* got 'clip'"):
        RecursiveLeastSquares(np.zeros(2), 1.0, windup_guard="clip")


# ---------------------------------------------------------------------------------
# Dead zone, robust update
# ---------------------------------------------------------------------------------


def _converged(**kwargs: object) -> tuple[RecursiveLeastSquares, np.random.Generator]:
    rng = np.random.default_rng(7)
    rls = RecursiveLeastSquares(np.zeros(6), 100.0, 0.98, **kwargs)  # type: ignore[arg-type]
    for _ in range(300):
        phi = rng.standard_normal(6)
        rls.update(phi, phi @ THETA_H)
    return rls, rng


def test_error_clip_bounds_the_effect_of_one_outlier() -> None:
    plain, rng = _converged()
    robust, _ = _converged(error_clip=3.0)
    np.testing.assert_allclose(robust.theta, plain.theta, atol=1e-12)
    phi = rng.standard_normal(6)
    P = robust.covariance
    xi = phi @ P @ phi
    bound = np.linalg.norm(P @ phi) / (0.98 + xi) * 3.0 * np.sqrt(1 + xi)

    before = plain.theta
    eps = plain.update(phi, 1e6)
    jump_plain = np.linalg.norm(plain.theta - before)
    before = robust.theta
    eps_r = robust.update(phi, 1e6)
    jump_robust = np.linalg.norm(robust.theta - before)

    assert eps == eps_r == pytest.approx(1e6 - phi @ THETA_H, rel=1e-12)  # raw error
    assert jump_robust <= bound * (1 + 1e-9)
    assert jump_plain > 1e3 * bound
    assert jump_plain == pytest.approx(
        np.linalg.norm(P @ phi) / (0.98 + xi) * abs(eps), rel=1e-9
    )
    # The covariance step is the same with and without clipping.
    np.testing.assert_allclose(robust.covariance, plain.covariance, rtol=1e-12)


# ---------------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------------


def test_non_finite_inputs_raise_and_leave_state_unchanged() -> None:
    rls, rng = _converged()
    theta, P, n = rls.theta, rls.covariance, rls.n_updates
    phi = rng.standard_normal(6)
    bad = phi.copy()
    bad[2] = np.nan
    with pytest.raises(ValueError, match="phi must be finite"):
        rls.update(bad, 0.0)
    bad[2] = -np.inf
    with pytest.raises(ValueError, match="phi must be finite"):
        rls.update(bad, 0.0)
    with pytest.raises(ValueError, match="y must be finite, got inf"):
        rls.update(phi, np.inf)
    with pytest.raises(ValueError, match="y must be finite, got nan"):
        rls.update(phi, float("nan"))
    with pytest.raises(
        ValueError, match=r"phi must have shape \(6,\), got shape \(5,\)"
    ):
        rls.update(phi[:5], 0.0)
    np.testing.assert_array_equal(rls.theta, theta)
    np.testing.assert_array_equal(rls.covariance, P)
    assert rls.n_updates == n


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"forgetting": 1.5}, r"forgetting must be in \(0, 1\], got 1.5"),
        ({"forgetting": 0.0}, r"forgetting must be in \(0, 1\], got 0.0"),
        ({"covariance": -1.0}, "covariance must be a positive finite scalar, got -1.0"),
        (
            {"covariance": np.eye(3)},
            r"covariance must be a scalar or a \(2, 2\) matrix",
        ),
        ({"covariance": [[1.0, 0.5], [0.4, 1.0]]}, "covariance must be symmetric"),
        ({"covariance": [[1.0, 2.0], [2.0, 1.0]]}, "covariance must be positive def"),
        ({"covariance": [[1.0, np.nan], [np.nan, 1.0]]}, "covariance must be finite"),
        ({"theta0": [0.0, np.inf]}, "theta0 must be finite"),
        ({"error_clip": 0.0}, "error_clip must be finite and > 0, got 0.0"),
    ],
)
def test_constructor_validation(kwargs: dict[str, object], match: str) -> None:
    args: dict[str, object] = {"theta0": np.zeros(2), "covariance": 1.0}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        RecursiveLeastSquares(**args)  # type: ignore[arg-type]


# ---------------------------------------------------------------------------------
# Reset, predict
# ---------------------------------------------------------------------------------


def test_reset_restores_covariance_and_keeps_theta() -> None:
    rls, rng = _converged()
    theta = rls.theta
    rls.reset()
    np.testing.assert_array_equal(rls.covariance, 100.0 * np.eye(6))
    np.testing.assert_array_equal(rls.theta, theta)
    assert rls.n_updates == 300
    P1 = random_spd(rng, 6)
    rls.reset(theta=np.arange(6.0), covariance=P1)
    np.testing.assert_array_equal(rls.theta, np.arange(6.0))
    np.testing.assert_allclose(rls.covariance, P1, rtol=1e-15)
    with pytest.raises(ValueError, match="covariance must be positive definite"):
        rls.reset(covariance=-np.eye(6))
    with pytest.raises(ValueError, match=r"theta must have shape \(6,\)"):
        rls.reset(theta=np.zeros(5))
    np.testing.assert_array_equal(rls.theta, np.arange(6.0))  # unchanged by failures


def test_properties_are_copies() -> None:
    rls = RecursiveLeastSquares([1.0, 2.0], 1.0)
    rls.theta[0] = 99.0
    rls.covariance[0, 0] = 99.0
    assert rls.theta[0] == 1.0 and rls.covariance[0, 0] == 1.0
    assert rls.update([3.0, -1.0], 4.0) == 3.0  # eps = y - phi' theta (Eq. 8)


# ---------------------------------------------------------------------------------
# Batched estimator
# ---------------------------------------------------------------------------------


BATCH_CONFIGS = [
    {"windup_guard": "none"},
    {"windup_guard": "trace", "max_trace": 30.0},
    {"error_clip": 1.0},
]


@pytest.mark.parametrize("lam", [0.95, 1.0])
@pytest.mark.parametrize("config", BATCH_CONFIGS)
def test_batched_equals_separate_estimators(
    config: dict[str, object], lam: float
) -> None:
    rng = np.random.default_rng(8)
    N, p, T = 5, 6, 400
    theta0 = rng.standard_normal(p)
    P0 = random_spd(rng, p, 2.0)
    batch = BatchedRecursiveLeastSquares(theta0, P0, lam, n_envs=N, **config)  # type: ignore[arg-type]
    singles = [
        RecursiveLeastSquares(theta0, P0, lam, **config)  # type: ignore[arg-type]
        for n in range(N)
    ]
    # Quiet stretches (phi = 0 or tiny) in some rows exercise the guards and skips.
    quiet = rng.random((T, N)) < 0.3
    Phi = rng.standard_normal((T, N, p)) * np.where(quiet, 1e-4, 1.0)[:, :, None]
    Phi[:, 1][quiet[:, 1]] = 0.0
    Y = np.einsum("tni,i->tn", Phi, THETA_H) + 0.05 * rng.standard_normal((T, N))
    Y[T // 3, 2] = 1e3  # an outlier
    mask = np.array([True, False, True, False, False])
    new_theta = rng.standard_normal(p)
    for t in range(T):
        if t == T // 2:
            batch.reset(mask=mask, theta=new_theta)
            for i in np.flatnonzero(mask):
                singles[i].reset(theta=new_theta)
        eps = batch.update(Phi[t], Y[t])
        eps_ref = [s.update(Phi[t, n], Y[t, n]) for n, s in enumerate(singles)]
        np.testing.assert_allclose(eps, eps_ref, rtol=1e-12, atol=1e-12)
    for n, s in enumerate(singles):
        np.testing.assert_allclose(batch.theta[n], s.theta, rtol=1e-12, atol=1e-12)
        scale = np.abs(s.covariance).max()
        np.testing.assert_allclose(
            batch.covariance[n], s.covariance, rtol=1e-12, atol=1e-12 * scale
        )
        assert batch.forgetting[n] == pytest.approx(s.forgetting, rel=1e-14)
    assert batch.n_updates == T


def test_batched_reset_subset_and_validation() -> None:
    batch = BatchedRecursiveLeastSquares(np.zeros(2), 3.0, 0.9, n_envs=3)
    batch.update(np.ones((3, 2)), np.array([1.0, 2.0, 3.0]))
    P_after = batch.covariance
    batch.reset(mask=np.array([False, True, False]), covariance=np.diag([1.0, 2.0]))
    P = batch.covariance
    np.testing.assert_array_equal(P[1], np.diag([1.0, 2.0]))
    np.testing.assert_array_equal(P[[0, 2]], P_after[[0, 2]])
    with pytest.raises(
        ValueError, match=r"mask must be a boolean array of shape \(3,\)"
    ):
        batch.reset(mask=np.array([0, 1, 0]))
    with pytest.raises(ValueError, match=r"y must be finite; rows \[1\]"):
        batch.update(np.ones((3, 2)), np.array([0.0, np.nan, 0.0]))
    with pytest.raises(ValueError, match=r"phi must be finite; rows \[0\]"):
        batch.update(np.array([[np.inf, 0], [0, 0], [0, 0]]), np.zeros(3))
    with pytest.raises(ValueError, match=r"phi must have shape \(3, 2\)"):
        batch.update(np.ones((2, 2)), np.zeros(3))
    np.testing.assert_array_equal(batch.covariance, P)
    with pytest.raises(ValueError, match=r"forgetting must be in \(0, 1\]"):
        BatchedRecursiveLeastSquares(np.zeros(2), 1.0, 1.1, n_envs=2)
    with pytest.raises(ValueError, match="covariance must be positive definite"):
        BatchedRecursiveLeastSquares(np.zeros(2), -np.eye(2), n_envs=2)


def test_batched_reports_a_wound_up_row() -> None:
    batch = BatchedRecursiveLeastSquares(np.zeros(6), 10.0, 0.98, n_envs=2,
                                         windup_guard="none")  # fmt: skip
    phi = np.stack([np.full(6, 0.7), np.random.default_rng(9).standard_normal(6)])
    with pytest.raises(ValueError, match=r"phi' P phi < 0 in rows \[0\].*windup"):
        for _ in range(5000):
            batch.update(phi, np.array([0.3, 0.3]))
    guarded = BatchedRecursiveLeastSquares(np.zeros(6), 10.0, 0.98, n_envs=2)
    for _ in range(5000):
        guarded.update(phi, np.array([0.3, 0.3]))
    assert np.all(np.trace(guarded.covariance, axis1=1, axis2=2) <= 60.0 * (1 + 1e-12))
