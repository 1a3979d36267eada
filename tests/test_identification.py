"""Tests of baselines.identification against independent references.

References used: the hand-computed criteria of ESTIMATION_NOTES.md, scipy.signal.lfilter
and explicit Python recursions for simulation, an explicit-loop regressor with
np.linalg.inv for the covariance, Monte-Carlo spreads for the standard errors, and
the fit's definition.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from baselines.identification import ARXFit, fit_arx, fit_percent, fpe
from tests._signals import prbs

# The paper's H, sign-consistent reading (a3 negative), see docs/PAPER_NOTES.md.
A_H = np.array([1.0, -1.841, 0.9311, -0.08952])
B_H = np.array([0.0, 0.01176, -0.01463, 0.00589])


def _random_stable_second_order(seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.3, 0.9)
    w = rng.uniform(0.2, 1.5)
    A = np.real(np.poly([r * np.exp(1j * w), r * np.exp(-1j * w)]))
    B = np.concatenate(([0.0], rng.uniform(-1.0, 1.0, size=2)))
    return A, B


def _loop_simulate(A, B, u, y_init=None):
    """Explicit recursion A y = B u with optional given first outputs."""
    y = np.zeros(len(u))
    m = 0 if y_init is None else len(y_init)
    if m:
        y[:m] = y_init
    for k in range(m, len(u)):
        acc = 0.0
        for i in range(1, len(A)):
            if k - i >= 0:
                acc -= A[i] * y[k - i]
        for j in range(len(B)):
            if k - j >= 0:
                acc += B[j] * u[k - j]
        y[k] = acc
    return y


def _loop_regressor(y, u, na, nb, nk, start):
    rows = []
    for k in range(start, len(y)):
        rows.append(
            [-y[k - i] for i in range(1, na + 1)] + [u[k - nk - j] for j in range(nb)]
        )
    return np.array(rows)


# ---------------------------------------------------------------------------
# Criteria
# ---------------------------------------------------------------------------


def test_criteria_match_hand_computed_check_values():
    V, d, N = 1.6575, 6, 300
    assert round(fpe(V, d, N), 4) == 1.7252


def test_fit_properties_equal_free_functions():
    rng = np.random.default_rng(3)
    u = prbs(400, rng)
    y = signal.lfilter([0, 1.0], [1, -0.5], u) + 0.1 * rng.standard_normal(400)
    f = fit_arx(y, u, 1, 1)
    assert f.N == 399 and f.d == 2
    assert f.loss == pytest.approx(np.mean(f.residuals**2), rel=1e-14)
    assert f.fpe == fpe(f.loss, 2, 399)


@pytest.mark.parametrize(
    ("func", "args", "match"),
    [
        (fpe, (0.0, 6, 300), r"V \(loss\) must be a finite real number > 0, got 0.0"),
        (fpe, (-1.0, 6, 300), r"V \(loss\).*got -1.0"),
        (fpe, (math.nan, 6, 300), r"V \(loss\).*got nan"),
        (
            fpe,
            (1.0, 6, 6),
            r"N \(number of samples\) must exceed d \+ 0 = 6, got N = 6",
        ),
        (fpe, (1.0, -1, 300), r"d \(number of parameters\) must be an integer >= 0"),
        (fpe, (1.0, 2.5, 300), r"d \(number of parameters\).*got 2.5"),
    ],
)
def test_criteria_reject_bad_arguments(func, args, match):
    with pytest.raises(ValueError, match=match):
        func(*args)


def test_fit_percent_values():
    y = np.array([1.0, 2.0, 3.0, 4.0])
    assert fit_percent(y, y) == 100.0
    # ||y - yhat|| = 1, ||y - mean|| = sqrt(5).
    assert fit_percent(y, [1.0, 2.0, 3.0, 5.0]) == pytest.approx(
        100 * (1 - 1 / math.sqrt(5))
    )
    assert fit_percent(y, np.full(4, 2.5)) == pytest.approx(0.0, abs=1e-12)
    assert fit_percent(y, -y + 5.0) == pytest.approx(-100.0)
    with pytest.raises(ValueError, match="y must not be constant"):
        fit_percent(np.ones(4), y)
    with pytest.raises(ValueError, match="same length, got 4 and 3"):
        fit_percent(y, y[:3])
    with pytest.raises(ValueError, match="yhat must be finite, got nan at index 1"):
        fit_percent(y, [1.0, np.nan, 3.0, 4.0])


# ---------------------------------------------------------------------------
# fit_arx
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("model", ["H", "random"])
def test_fit_arx_recovers_noise_free_model_exactly(model):
    if model == "H":
        A, B = A_H, B_H
    else:
        A, B = _random_stable_second_order(11)
    na, nb = len(A) - 1, len(B) - 1
    u = prbs(1000, np.random.default_rng(0))
    y = signal.lfilter(B, A, u)
    f = fit_arx(y, u, na, nb)
    np.testing.assert_allclose(f.A, A, rtol=0, atol=1e-9)
    np.testing.assert_allclose(f.B, B, rtol=0, atol=1e-9)
    np.testing.assert_allclose(f.theta, np.concatenate((A[1:], B[1:])), atol=1e-9)
    assert f.A.shape == (na + 1,) and f.B.shape == (nb + 1,)
    assert f.B[0] == 0.0 and f.A[0] == 1.0
    assert f.N == 1000 - max(na, nb) and f.start == max(na, nb)
    assert np.max(np.abs(f.residuals)) < 1e-9 * np.max(np.abs(y))
    assert f.fit_percent(y, u) == pytest.approx(100.0, abs=1e-6)


@pytest.mark.parametrize("nk", [0, 2, 3])
def test_fit_arx_delay_convention(nk):
    A = np.array([1.0, -0.7, 0.1])
    B = np.concatenate((np.zeros(nk), [0.8, -0.3]))
    u = prbs(600, np.random.default_rng(1))
    y = signal.lfilter(B, A, u)
    f = fit_arx(y, u, 2, 2, nk)
    assert f.B.shape == (nk + 2,)
    np.testing.assert_allclose(f.B, B, atol=1e-10)
    np.testing.assert_allclose(f.A, A, atol=1e-10)
    assert f.start == max(2, 2 + nk - 1)


def test_fit_arx_matches_explicit_least_squares_and_covariance():
    rng = np.random.default_rng(5)
    A, B = A_H, B_H
    u = prbs(800, rng)
    y = signal.lfilter(B, A, u) + signal.lfilter(
        [1.0], A, 1e-3 * rng.standard_normal(800)
    )
    f = fit_arx(y, u, 3, 3)
    Phi = _loop_regressor(y, u, 3, 3, 1, 3)
    Y = y[3:]
    G = np.linalg.inv(Phi.T @ Phi)
    theta = G @ Phi.T @ Y
    eps = Y - Phi @ theta
    N, d = len(Y), 6
    np.testing.assert_allclose(f.theta, theta, rtol=1e-7)
    np.testing.assert_allclose(f.residuals, eps, rtol=1e-6, atol=1e-12)
    s2 = np.sum(eps**2) / (N - d)
    assert f.noise_variance == pytest.approx(s2, rel=1e-8)
    np.testing.assert_allclose(f.covariance, s2 * G, rtol=1e-6)
    np.testing.assert_allclose(f.standard_errors, np.sqrt(np.diag(s2 * G)), rtol=1e-6)


def _noisy_data(seed, A, B, N, sigma):
    rng = np.random.default_rng(seed)
    u = prbs(N, rng)
    e = sigma * rng.standard_normal(N)
    y = signal.lfilter(B, A, u) + signal.lfilter([1.0], A, e)
    return y, u


def test_fit_arx_noisy_estimates_within_standard_errors_and_se_matches_monte_carlo():
    A = np.array([1.0, -1.5, 0.7])
    B = np.array([0.0, 1.0, 0.5])
    truth = np.array([-1.5, 0.7, 1.0, 0.5])
    sigma, N = 0.5, 5000
    y, u = _noisy_data(2024, A, B, N, sigma)
    f = fit_arx(y, u, 2, 2)
    z = np.abs(f.theta - truth) / f.standard_errors
    assert np.all(z < 4.0), z
    assert f.noise_variance == pytest.approx(sigma**2, rel=0.05)
    thetas, ses = [], []
    for seed in range(100):
        fs = fit_arx(*_noisy_data(seed, A, B, N, sigma), 2, 2)
        thetas.append(fs.theta)
        ses.append(fs.standard_errors)
    spread = np.std(np.array(thetas), axis=0, ddof=1)
    mean_se = np.mean(np.array(ses), axis=0)
    ratio = mean_se / spread
    assert np.all((ratio > 0.7) & (ratio < 1.3)), ratio
    # The estimator is consistent for equation-error noise: mean error << spread.
    bias = np.abs(np.mean(np.array(thetas), axis=0) - truth)
    assert np.all(bias < 4 * spread / math.sqrt(100)), bias


def test_simulate_against_explicit_recursions():
    A, B = A_H, B_H
    rng = np.random.default_rng(9)
    u = prbs(300, rng)
    f = fit_arx(signal.lfilter(B, A, u), u, 3, 3)
    # Zero initial conditions.
    np.testing.assert_allclose(f.simulate(u), _loop_simulate(f.A, f.B, u), atol=1e-10)
    # Data that start from non-zero initial outputs.
    y_true = _loop_simulate(A, B, u, y_init=[0.3, -0.2, 0.1])
    np.testing.assert_allclose(f.simulate(u, y0=y_true[:3]), y_true, atol=1e-8)
    assert np.max(np.abs(f.simulate(u) - y_true)) > 0.1
    assert f.fit_percent(y_true, u) == pytest.approx(100.0, abs=1e-6)
    with pytest.raises(ValueError, match="y0 must not be longer than u"):
        f.simulate(u[:2], y0=u[:3])


def test_fit_is_read_only():
    u = prbs(500, np.random.default_rng(0))
    f = fit_arx(signal.lfilter(B_H, A_H, u), u, 3, 3)
    assert isinstance(f, ARXFit)
    with pytest.raises(ValueError, match="read-only"):
        f.theta[0] = 1.0


@pytest.mark.parametrize(
    ("y", "u", "orders", "match"),
    [
        (np.ones(10), np.ones(9), (1, 1, 1), "same length, got 10 and 9"),
        (np.r_[np.ones(9), np.inf], np.ones(10), (1, 1, 1), "y must be finite"),
        (np.ones(10), np.ones(10), (-1, 1, 1), "na must be an integer >= 0, got -1"),
        (np.ones(10), np.ones(10), (1, 0, 1), "nb must be an integer >= 1, got 0"),
        (np.ones(10), np.ones(10), (1, 1, -2), "nk must be an integer >= 0, got -2"),
        (
            np.ones(9),
            np.ones(9),
            (3, 3, 1),
            r"not enough data.*N = 6.*d = na \+ nb = 6",
        ),
        (
            np.ones((2, 5)),
            np.ones((2, 5)),
            (1, 1, 1),
            r"y must be 1-D, got shape \(2, 5\)",
        ),
    ],
)
def test_fit_arx_rejects_bad_input(y, u, orders, match):
    with pytest.raises(ValueError, match=match):
        fit_arx(y, u, *orders)


def test_fit_arx_rejects_unidentifiable_data():
    rng = np.random.default_rng(0)
    y = rng.standard_normal(100)
    with pytest.raises(ValueError, match="column 2 is identically zero"):
        fit_arx(y, np.zeros(100), 2, 2)
    # A constant input is persistently exciting of order 1 only.
    with pytest.raises(ValueError, match=r"rank deficient \(rank 2 < d = 4\)"):
        fit_arx(signal.lfilter([0, 1], [1, -0.5], np.ones(100)), np.ones(100), 2, 2)
    with pytest.raises(ValueError, match="start must be >= max"):
        fit_arx(y, y, 2, 2, start=1)
