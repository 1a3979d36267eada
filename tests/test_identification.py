"""Tests of baselines.identification against independent references.

References used: the hand-computed criteria of ESTIMATION_NOTES.md, scipy.signal.lfilter
and explicit Python recursions for simulation, an explicit-loop regressor with
np.linalg.inv for the covariance, Monte-Carlo spreads for the standard errors, and
the known m-sequence autocorrelation (-1/P off-peak).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from baselines.identification import (
    ARXFit,
    aic,
    aic_raw,
    aicc,
    bic,
    fit_arx,
    fit_percent,
    format_table,
    fpe,
    mdl,
    plot_residual_analysis,
    prbs,
    residual_analysis,
    select_order,
)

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
    assert round(aic(V, d, N), 4) == 0.5453
    assert round(aic_raw(V, d, N), 1) == 1015.0
    assert round(aicc(V, d, N), 1) == 1015.2
    assert round(bic(V, d, N), 1) == 1037.2
    # MDL from its definition, evaluated by hand: 1.6575 (1 + 6 ln 300 / 300).
    assert mdl(V, d, N) == pytest.approx(1.6575 * (1 + 6 * 5.703782474656201 / 300))


def test_fit_properties_equal_free_functions():
    rng = np.random.default_rng(3)
    u = prbs(400, rng)
    y = signal.lfilter([0, 1.0], [1, -0.5], u) + 0.1 * rng.standard_normal(400)
    f = fit_arx(y, u, 1, 1)
    assert f.N == 399 and f.d == 2
    assert f.loss == pytest.approx(np.mean(f.residuals**2), rel=1e-14)
    assert f.fpe == fpe(f.loss, 2, 399)
    assert f.aic == aic(f.loss, 2, 399)
    assert f.aic_raw == aic_raw(f.loss, 2, 399)
    assert f.aicc == aicc(f.loss, 2, 399)
    assert f.bic == bic(f.loss, 2, 399)
    assert f.mdl == mdl(f.loss, 2, 399)


@pytest.mark.parametrize(
    ("func", "args", "match"),
    [
        (fpe, (0.0, 6, 300), r"V \(loss\) must be a finite real number > 0, got 0.0"),
        (aic, (-1.0, 6, 300), r"V \(loss\).*got -1.0"),
        (bic, (math.nan, 6, 300), r"V \(loss\).*got nan"),
        (
            fpe,
            (1.0, 6, 6),
            r"N \(number of samples\) must exceed d \+ 0 = 6, got N = 6",
        ),
        (aicc, (1.0, 6, 7), r"must exceed d \+ 1 = 7, got N = 7"),
        (mdl, (1.0, -1, 300), r"d \(number of parameters\) must be an integer >= 0"),
        (aic_raw, (1.0, 2.5, 300), r"d \(number of parameters\).*got 2.5"),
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
    assert f.fit_percent(y, u, kind="prediction") == pytest.approx(100.0, abs=1e-6)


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


def test_simulate_and_predict_against_explicit_recursions():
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
    assert f.fit_percent(y_true, u, initial="zero") < 99.0
    # One-step prediction equals phi(k)' theta from the loop regressor.
    yn = y_true + 0.01 * rng.standard_normal(300)
    pred = f.predict(yn, u)
    np.testing.assert_allclose(
        pred[3:], _loop_regressor(yn, u, 3, 3, 1, 3) @ f.theta, atol=1e-12
    )
    with pytest.raises(ValueError, match="y0 must not be longer than u"):
        f.simulate(u[:2], y0=u[:3])
    with pytest.raises(ValueError, match="kind must be 'simulation' or 'prediction'"):
        f.fit_percent(yn, u, kind="sim")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="initial must be 'data' or 'zero'"):
        f.fit_percent(yn, u, initial="est")  # type: ignore[arg-type]


def test_poles_and_zeros_of_H():
    u = prbs(500, np.random.default_rng(0))
    f = fit_arx(signal.lfilter(B_H, A_H, u), u, 3, 3)
    # Values from docs/PAPER_NOTES.md (sign-consistent H).
    np.testing.assert_allclose(
        np.sort(f.poles().real), [0.1249, 0.7185, 0.9976], atol=1e-4
    )
    np.testing.assert_allclose(np.abs(f.poles().imag), 0.0, atol=1e-6)
    z = f.zeros()
    assert z.shape == (2,)
    np.testing.assert_allclose(np.abs(z), 0.708, atol=1e-3)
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


# ---------------------------------------------------------------------------
# Order selection
# ---------------------------------------------------------------------------


def test_select_order_on_third_order_data():
    A = np.real(np.poly([0.9, 0.6 + 0.3j, 0.6 - 0.3j]))
    B = np.array([0.0, 1.0, -0.6, 0.4])
    y, u = _noisy_data(7, A, B, 2000, 0.05)
    yv, uv = _noisy_data(8, A, B, 1000, 0.05)
    table = select_order(y, u, (2, 3, 4, 5), y_val=yv, u_val=uv)
    assert [r.order for r in table] == [2, 3, 4, 5]
    losses = np.array([r.loss for r in table])
    # Nested models on the same rows: the loss cannot increase (guaranteed).
    assert np.all(np.diff(losses) <= 1e-12 * losses[0])
    assert len({r.fit.N for r in table}) == 1
    # Robust checks: a large drop at the true order, then flat.
    assert losses[0] / losses[1] > 2.0
    assert losses[3] / losses[1] > 0.99
    assert table.best_by("mdl").order == 3
    assert table.best_by("bic").order == 3
    assert table.best_by("fpe").order >= 3
    assert table.best_by("aic").order >= 3
    assert table.best_by("loss").order == 5
    fits = {r.order: r.fit_percent for r in table}
    assert fits[3] > fits[2] + 10.0
    assert fits[3] > max(fits.values()) - 1.0
    assert table.best_by("fit").fit_percent == max(fits.values())
    assert table[1].fpe == fpe(table[1].loss, 6, table[1].fit.N)
    with pytest.raises(ValueError, match="criterion must be one of"):
        table.best_by("rmse")


def test_select_order_errors():
    y = np.random.default_rng(0).standard_normal(100)
    with pytest.raises(ValueError, match="give both y_val and u_val"):
        select_order(y, y, y_val=y)
    with pytest.raises(ValueError, match="orders must not be empty"):
        select_order(y, y, orders=())
    with pytest.raises(ValueError, match=r"orders must be distinct, got \[2, 2\]"):
        select_order(y, y, orders=(2, 2))
    with pytest.raises(ValueError, match="order must be an integer >= 1, got 0"):
        select_order(y, y, orders=(0, 1))


def test_format_table_layout():
    A = np.array([1.0, -0.5])
    y, u = _noisy_data(1, A, np.array([0.0, 1.0]), 300, 0.1)
    table = select_order(y, u, (1, 2, 3))
    text = format_table(table)
    lines = text.splitlines()
    assert lines[0] == "| Model order | 1st order | 2nd order | 3rd order |"
    assert lines[1] == "|---|---:|---:|---:|"
    assert [ln.split("|")[1].strip() for ln in lines[2:]] == [
        "Loss function",
        "% of fit",
        "FPE",
        "AIC (normalised)",
        "MDL",
    ]
    assert f"{table[0].loss:.4e}" in lines[2]
    assert f"{table[1].fit_percent:.2f}" in lines[3]
    assert table.to_markdown() == text
    with pytest.raises(ValueError, match="rows must not be empty"):
        format_table([])


# ---------------------------------------------------------------------------
# Residual analysis
# ---------------------------------------------------------------------------


def test_correlations_match_explicit_sums():
    rng = np.random.default_rng(0)
    N, M = 200, 5
    eps = rng.standard_normal(N)
    u = rng.standard_normal(N) + 0.3
    ra = residual_analysis(eps, u, max_lag=M)
    e0, u0 = eps - eps.mean(), u - u.mean()

    def R(x, z, tau):
        return sum(x[t] * z[t - tau] for t in range(N) if 0 <= t - tau < N) / N

    for i, tau in enumerate(range(-M, M + 1)):
        assert ra.autocorrelation[i] == pytest.approx(R(e0, e0, tau) / R(e0, e0, 0))
        assert ra.cross_correlation[i] == pytest.approx(
            R(e0, u0, tau) / math.sqrt(R(e0, e0, 0) * R(u0, u0, 0))
        )
    np.testing.assert_array_equal(ra.lags, np.arange(-M, M + 1))
    assert ra.auto_band == pytest.approx(2.5758293 / math.sqrt(N))
    ru = np.array([R(u0, u0, k) / R(u0, u0, 0) for k in range(-M, M + 1)])
    P = float(np.dot(ra.autocorrelation, ru))
    assert ra.P == pytest.approx(P)
    assert ra.cross_band == pytest.approx(2.5758293 * math.sqrt(P / N))
    pos = ra.autocorrelation[M + 1 :]
    assert ra.portmanteau == pytest.approx(N * np.sum(pos**2))
    assert ra.ljung_box == pytest.approx(
        N * (N + 2) * sum(pos[k - 1] ** 2 / (N - k) for k in range(1, M + 1))
    )


def test_residual_analysis_passes_white_residuals():
    rng = np.random.default_rng(12345)
    ra = residual_analysis(rng.standard_normal(1000), rng.standard_normal(1000))
    assert ra.whiteness_passed and ra.independence_passed and ra.passed
    assert ra.allowed_auto == 2 and ra.allowed_cross == 3
    assert ra.portmanteau_pvalue > 0.01 and ra.cross_pvalue > 0.01
    assert ra.cross_dof == 51


def test_residual_analysis_false_alarm_rate_is_small():
    fails_w = fails_i = 0
    for seed in range(100):
        rng = np.random.default_rng(seed)
        ra = residual_analysis(rng.standard_normal(1000), prbs(1000, rng))
        fails_w += not ra.whiteness_passed
        fails_i += not ra.independence_passed
    # Designed for about 1-3 %; 6 of 100 is far in the binomial tail.
    assert fails_w <= 6 and fails_i <= 6


def test_residual_analysis_fails_coloured_residuals():
    rng = np.random.default_rng(1)
    e = rng.standard_normal(1000)
    eps = signal.lfilter([1.0], [1.0, -0.5], e)
    ra = residual_analysis(eps, rng.standard_normal(1000))
    assert not ra.whiteness_passed and not ra.passed
    assert ra.autocorrelation[26] == pytest.approx(0.5, abs=0.1)
    assert ra.portmanteau_pvalue < 1e-10


def test_residual_analysis_fails_on_unmodelled_input_dynamics():
    rng = np.random.default_rng(2)
    u = prbs(1002, rng)
    e = rng.standard_normal(1000)
    eps = e + 0.5 * u[:1000]  # eps(k) = e(k) + 0.5 u(k - 2) for u_al = u[2:]
    u_al = u[2:]
    ra = residual_analysis(eps, u_al)
    assert ra.whiteness_passed  # still white: the defect is only in the cross test
    assert not ra.independence_passed
    assert ra.lags[np.argmax(np.abs(ra.cross_correlation))] == 2
    assert ra.cross_correlation[25 + 2] == pytest.approx(0.5 / math.sqrt(1.25), abs=0.1)


def test_residual_analysis_detects_feedback_at_negative_lags():
    rng = np.random.default_rng(3)
    eps = rng.standard_normal(1003)
    u = 0.8 * eps[:1000] + rng.standard_normal(1000)  # u(k) depends on eps(k - 3)
    ra = residual_analysis(eps[3:], u)
    assert not ra.independence_passed
    assert ra.lags[np.argmax(np.abs(ra.cross_correlation))] == -3


def test_residual_analysis_with_coloured_input_keeps_nominal_level():
    # Low-pass input: P and the correlated cross-correlations are accounted for.
    fails = 0
    for seed in range(40):
        rng = np.random.default_rng(100 + seed)
        u = signal.lfilter([1.0], [1.0, -0.9], rng.standard_normal(1000))
        eps = signal.lfilter([1.0], [1.0, -0.6], rng.standard_normal(1000))
        fails += not residual_analysis(eps, u).independence_passed
    assert fails <= 4


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"max_lag": 0}, "max_lag must be an integer >= 1, got 0"),
        (
            {"max_lag": 40},
            r"need N > 3 max_lag = 120 samples for max_lag = 40, got N = 100",
        ),
        ({"confidence": 1.0}, r"confidence must be in \(0, 1\), got 1.0"),
    ],
)
def test_residual_analysis_rejects_bad_arguments(kwargs, match):
    x = np.random.default_rng(0).standard_normal(100)
    with pytest.raises(ValueError, match=match):
        residual_analysis(x, x[::-1], **kwargs)


def test_residual_analysis_rejects_constant_signals():
    x = np.random.default_rng(0).standard_normal(100)
    with pytest.raises(ValueError, match="residuals have zero variance"):
        residual_analysis(np.ones(100), x)
    with pytest.raises(ValueError, match="u has zero variance"):
        residual_analysis(x, np.ones(100))


def test_plot_residual_analysis(tmp_path):
    pytest.importorskip("matplotlib")
    rng = np.random.default_rng(0)
    ra = residual_analysis(rng.standard_normal(500), rng.standard_normal(500))
    path = tmp_path / "resid.png"
    fig = plot_residual_analysis(ra, path=str(path))
    assert len(fig.axes) == 2
    assert path.stat().st_size > 1000
    fig2 = plot_residual_analysis(ra, axes=fig.axes)
    assert fig2 is fig
    with pytest.raises(ValueError, match="axes must hold two Axes, got 1"):
        plot_residual_analysis(ra, axes=fig.axes[:1])


# ---------------------------------------------------------------------------
# Excitation signals
# ---------------------------------------------------------------------------


def test_prbs_is_an_m_sequence():
    P = 127
    u = prbs(P, np.random.default_rng(4), amplitude=2.0, register_length=7)
    assert set(np.unique(u)) == {-2.0, 2.0}
    assert u.mean() == pytest.approx(2.0 / P)  # 64 highs, 63 lows
    circ = np.array([np.dot(u, np.roll(u, k)) / P for k in range(P)])
    assert circ[0] == pytest.approx(4.0)
    np.testing.assert_allclose(circ[1:], -4.0 / P, atol=1e-12)
    # Periodic with period 2^m - 1.
    v = prbs(3 * P, np.random.default_rng(4), register_length=7)
    np.testing.assert_array_equal(v[:P], v[P : 2 * P])
    assert not np.array_equal(v[:P], np.roll(v[:P], 1))
    # Persistently exciting: the 20 x 20 covariance matrix is well conditioned.
    R = np.array([[circ[abs(i - j)] for j in range(20)] for i in range(20)]) / 4.0
    assert np.linalg.eigvalsh(R).min() > 0.8


def test_prbs_defaults_hold_and_seeding():
    u = prbs(1000, np.random.default_rng(0))
    assert u.shape == (1000,) and u.dtype == np.float64
    assert set(np.unique(u)) == {-1.0, 1.0}
    assert abs(u.mean()) < 0.1
    np.testing.assert_array_equal(u, prbs(1000, np.random.default_rng(0)))
    assert not np.array_equal(u, prbs(1000, np.random.default_rng(1)))
    np.testing.assert_array_equal(prbs(50), prbs(50))  # rng=None is deterministic
    h = prbs(1000, np.random.default_rng(0), min_hold=4)
    blocks = h.reshape(250, 4)
    assert np.all(blocks == blocks[:, :1])
    # Default register: smallest period covering the record (1023 >= 1000).
    w = prbs(2046, np.random.default_rng(0), register_length=10)
    np.testing.assert_array_equal(w[:1023], w[1023:])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n": 0}, "n must be an integer >= 1, got 0"),
        ({"n": 10, "amplitude": -1.0}, "amplitude must be a finite real number > 0"),
        ({"n": 10, "min_hold": 0}, "min_hold must be an integer >= 1, got 0"),
        ({"n": 10, "register_length": 1}, "register_length must be an integer >= 2"),
        (
            {"n": 10, "register_length": 33},
            r"register_length must be in 2\.\.32, got 33",
        ),
        ({"n": 10, "rng": "seed"}, "rng must be a numpy Generator"),
    ],
)
def test_prbs_rejects_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        prbs(**kwargs)
