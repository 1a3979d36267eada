"""ARX and IV fits against independent references.

References used: explicit-loop regressors solved by np.linalg.lstsq / np.linalg.solve,
and the true parameters of simulated plants (noise-free: exact; with measurement
noise: LS is biased, IV is not).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from baselines.identification import METHODS, fit_arx, fit_iv, fit_model
from baselines.identification.instrumental import stable_denominator
from eha_gym.core.arx_fit import arx_least_squares, fit_arx3
from tests._signals import prbs

# A second-order plant with a resonance (poles 0.75 +- 0.37j) and its theta.
A2 = np.array([1.0, -1.5, 0.7])
B2 = np.array([0.0, 1.0, 0.5])
THETA2 = np.array([-1.5, 0.7, 1.0, 0.5])


def loop_regressor(y, u, na, nb, nk, start, intercept=False):
    """phi(k) built element by element (no slicing shared with the code)."""
    rows = []
    for k in range(start, len(y)):
        row = [-y[k - i] for i in range(1, na + 1)]
        row += [u[k - nk - j] for j in range(nb)]
        if intercept:
            row.append(1.0)
        rows.append(row)
    return np.array(rows)


def random_stable_system(rng, n):
    """Monic A with n real poles in (-0.6, 0.95) and B = [0, b_1..b_n]."""
    A = np.real(np.poly(rng.uniform(-0.6, 0.95, size=n)))
    B = np.concatenate(([0.0], rng.uniform(-1.0, 1.0, size=n)))
    return A, B


def noisy_record(seed, n=20000, std=1.0, colour=0.0):
    """PRBS through (A2, B2) plus measurement noise (AR(1) coloured if colour > 0)."""
    rng = np.random.default_rng(seed)
    u = prbs(n, rng)
    x = signal.lfilter(B2, A2, u)
    v = signal.lfilter([1.0], [1.0, -colour], std * rng.standard_normal(n))
    return x + v, u


# ----------------------------------------------------------- the one LS kernel


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fit_arx_equals_independent_batch_least_squares(seed):
    rng = np.random.default_rng(seed)
    A, B = random_stable_system(rng, 3)
    u = rng.standard_normal(600)
    y = signal.lfilter(B, A, u) + 0.05 * rng.standard_normal(600)
    fit = fit_arx(y, u, 3, 3, 1)
    Phi = loop_regressor(y, u, 3, 3, 1, 3)
    ref = np.linalg.lstsq(Phi, y[3:], rcond=None)[0]
    np.testing.assert_allclose(fit.theta, ref, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(fit.residuals, y[3:] - Phi @ ref, rtol=0, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1])
def test_fit_arx3_equals_independent_least_squares_with_intercept(seed):
    rng = np.random.default_rng(seed)
    A, B = random_stable_system(rng, 3)
    u = rng.standard_normal(400)
    y = 0.07 + signal.lfilter(B, A, u) + 0.01 * rng.standard_normal(400)
    Phi = loop_regressor(y, u, 3, 3, 1, 3, intercept=True)
    ref = np.linalg.lstsq(Phi, y[3:], rcond=None)[0][:6]
    np.testing.assert_allclose(fit_arx3(u, y), ref, rtol=1e-12, atol=1e-14)


def test_kernel_scaled_and_unscaled_agree_and_zero_column_is_named():
    rng = np.random.default_rng(4)
    u = rng.standard_normal(300)
    y = signal.lfilter(B2, A2, u) + 0.1 * rng.standard_normal(300)
    a = arx_least_squares(y, u, 2, 2, 1, 2).theta
    b = arx_least_squares(y, u, 2, 2, 1, 2, column_scaling=False).theta
    np.testing.assert_allclose(a, b, rtol=1e-10)
    with pytest.raises(ValueError, match="column 2 is identically zero"):
        arx_least_squares(y, np.zeros(300), 2, 2, 1, 2)


# ------------------------------------------------------------ noise-free data


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_noise_free_data_give_the_true_parameters(method, seed):
    rng = np.random.default_rng(10 + seed)
    A, B = random_stable_system(rng, 3)
    u = prbs(800, rng)
    y = signal.lfilter(B, A, u)
    fit = fit_model(y, u, 3, 3, 1, method=method)
    np.testing.assert_allclose(fit.theta, np.concatenate((A[1:], B[1:])), atol=1e-8)
    assert fit.method == method


# --------------------------------------------- measurement noise: LS is biased

TOL = 0.05  # on every parameter; LS misses it by 4 to 10 times (see below)


@pytest.mark.parametrize("colour", [0.0, 0.8])
def test_iv_is_consistent_where_least_squares_is_biased(colour):
    y, u = noisy_record(seed=3, colour=colour)
    err = {
        m: np.abs(fit_model(y, u, 2, 2, 1, method=m).theta - THETA2) for m in METHODS
    }
    # Measured max errors, white / AR(1) noise: LS 0.478 / 0.204, IV 0.015 / 0.009.
    assert err["arx"].max() > 4 * TOL, err["arx"]
    assert err["iv"].max() < TOL, err["iv"]


def test_least_squares_bias_matches_its_asymptotic_value():
    # With y = x + v, v white (variance s2) and independent of x and u, the LS
    # limit is E[phi phi']^-1 E[phi y]: the noise adds s2 to the diagonal of the
    # y-lag block of E[phi phi'] and nothing to E[phi y] (E[v(k) v(k-i)] = 0).
    n, s2 = 200000, 1.0
    y, u = noisy_record(seed=5, n=n, std=np.sqrt(s2))
    x = signal.lfilter(B2, A2, u)
    Phi_x = loop_regressor(x, u, 2, 2, 1, 2)
    R = Phi_x.T @ Phi_x / Phi_x.shape[0]
    r = Phi_x.T @ x[2:] / Phi_x.shape[0]
    R[0, 0] += s2
    R[1, 1] += s2
    limit = np.linalg.solve(R, r)
    np.testing.assert_allclose(fit_arx(y, u, 2, 2).theta, limit, atol=0.01)
    assert np.abs(limit - THETA2).max() > 0.4


# ------------------------------------------------------- independent references


def test_one_iv_step_equals_explicit_instrumental_solve():
    y, u = noisy_record(seed=6, n=3000)
    ls = np.linalg.lstsq(loop_regressor(y, u, 2, 2, 1, 2), y[2:], rcond=None)[0]
    x = signal.lfilter(np.r_[0.0, ls[2:]], np.r_[1.0, ls[:2]], u)
    Z = loop_regressor(x, u, 2, 2, 1, 2)
    Phi = loop_regressor(y, u, 2, 2, 1, 2)
    ref = np.linalg.solve(Z.T @ Phi, Z.T @ y[2:])
    np.testing.assert_allclose(fit_iv(y, u, 2, 2, iterations=1).theta, ref, rtol=1e-9)


def test_stable_denominator_reflects_only_unstable_roots():
    A = np.real(np.poly([1.25, 0.5]))
    np.testing.assert_allclose(np.sort(np.roots(stable_denominator(A))), [0.5, 0.8])
    stable = np.real(np.poly([0.9, -0.3]))
    assert stable_denominator(stable) is stable


def test_fit_model_rejects_an_unknown_method():
    y, u = noisy_record(seed=9, n=300)
    with pytest.raises(ValueError, match="method must be one of"):
        fit_model(y, u, 2, 2, method="ls")  # type: ignore[arg-type]


def test_fits_share_one_public_signature():
    import inspect

    from baselines.identification import fit_arx, fit_iv

    shared = ["y", "u", "na", "nb", "nk", "start"]
    assert list(inspect.signature(fit_arx).parameters) == shared
    assert list(inspect.signature(fit_iv).parameters) == [*shared, "iterations"]
    assert "data" not in fit_iv.__annotations__  # the kernel's is not shown
    assert fit_iv.__annotations__["iterations"] == "int"
    with pytest.raises(TypeError, match="iterationz"):
        fit_iv(np.zeros(50), np.ones(50), 1, 1, iterationz=2)
