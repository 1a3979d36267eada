"""Tests for baselines.design.pole_placement.

Every solution is checked by multiplying the polynomials out with np.convolve,
against the paper's numbers (docs/PAPER_NOTES.md), or against scipy's lfilter; never
against the solver's own output.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.signal import lfilter

from baselines.design.pole_placement import (
    NotCoprimeError,
    PolePlacementDesign,
    anti_windup_polynomial,
    design_pole_placement,
    desired_polynomial,
    feedforward_gain,
    rst_step,
    solve_diophantine,
)

B_PAPER = np.array([0.0, 0.01176, -0.01463, 0.00589])
A_H = np.array([1.0, -1.841, 0.9311, -0.08952])  # sign-consistent (Table 2)
A_HP = np.array([1.0, -1.952, 0.9821, -0.10952])  # sign-consistent H'
A_H_PRINTED = np.array([1.0, -1.841, 0.9311, 0.08952])  # Eq. 15 literally
A_HP_PRINTED = np.array([1.0, -1.952, 0.9821, 0.10952])  # Eq. 16 literally
T_PAPER = np.array([1.0, -0.8])


def identity_residual(A, B, F, G, T) -> tuple[np.ndarray, float]:
    """A F + B G - T (zero-padded) and the coefficient scale of the terms."""
    AF = np.convolve(A, F)
    BG = np.convolve(B, G)
    N = max(AF.size, BG.size, len(T))
    res = np.zeros(N)
    res[: AF.size] += AF
    res[: BG.size] += BG
    res[: len(T)] -= T
    scale = max(
        1.0,
        float(np.max(np.convolve(np.abs(A), np.abs(F)))),
        float(np.max(np.convolve(np.abs(B), np.abs(G)))),
    )
    return res, scale


def closed_loop(d, A=A_H, B=B_PAPER):
    """A F + B G of the design ``d`` on the plant (A, B), and its z-plane roots."""
    char, _ = identity_residual(A, B, d.F, d.G, [0.0])
    return char, np.roots(char)


# --- the paper's values ------------------------------------------------------


def test_paper_values_for_H() -> None:
    F, G = solve_diophantine(A_H, B_PAPER, T_PAPER)
    assert F.shape == (3,) and G.shape == (3,)
    assert F[0] == 1.0
    # docs/PAPER_NOTES.md: f = [-3.1728, 2.3199], g = [358.31, -327.38, 35.259], 4 s.f.
    np.testing.assert_allclose(F[1:], [-3.1728, 2.3199], rtol=5e-5)
    np.testing.assert_allclose(G, [358.31, -327.38, 35.259], rtol=5e-5)
    Kf = feedforward_gain(B_PAPER, T_PAPER)
    # by hand: T(1)/B(1) = 0.2 / 0.00302
    assert Kf == pytest.approx(0.2 / 0.00302, rel=1e-12)
    assert Kf == pytest.approx(66.225, abs=5e-4)


@pytest.mark.parametrize(
    "A", [A_H, A_HP, A_H_PRINTED, A_HP_PRINTED], ids=["H", "H'", "H_pr", "H'_pr"]
)
def test_identity_for_paper_models(A: np.ndarray) -> None:
    F, G = solve_diophantine(A, B_PAPER, T_PAPER)
    res, scale = identity_residual(A, B_PAPER, F, G, T_PAPER)
    assert np.max(np.abs(res)) <= 1e-9
    assert np.max(np.abs(res)) <= 1e-12 * scale


def test_closed_loop_poles_are_roots_of_T() -> None:
    d = design_pole_placement(A_H, B_PAPER)
    char, poles = closed_loop(d)
    # one pole at 0.8, the other four at the origin: compare coefficients,
    # not the (ill-conditioned) multiple root at 0
    np.testing.assert_allclose(char, [1, -0.8, 0, 0, 0, 0], atol=1e-9)
    assert poles.size == 5
    assert np.min(np.abs(poles - 0.8)) < 1e-6
    assert np.sort(np.abs(poles))[-2] < 1e-3  # the other four near the origin


def test_custom_poles_placed() -> None:
    T = np.poly([0.7, 0.5 + 0.2j, 0.5 - 0.2j]).real
    d = design_pole_placement(A_H, B_PAPER, T)
    np.testing.assert_allclose(
        np.sort_complex(closed_loop(d)[1]),
        np.sort_complex(np.array([0, 0, 0.7, 0.5 - 0.2j, 0.5 + 0.2j])),
        atol=1e-6,
    )
    B1 = B_PAPER.sum()
    gain = d.Kf * B1 / (A_H.sum() * d.F.sum() + B1 * d.G.sum())
    assert gain == pytest.approx(1.0, abs=1e-12)


# --- the misprinted Eq. 14 ------------------------------------------------------


def test_printed_eq14_matrix_does_not_give_T() -> None:
    a1, a2, a3 = A_H[1:]
    b1, b2, b3 = B_PAPER[1:]
    t1 = -0.8
    M_printed = np.array(
        [
            [1, 0, b1, 0, 0],
            [a1, 1, b2, b1, 0],
            [a2, a1, b3, b2, 0],  # as printed: 0 where b1 belongs
            [a3, a2, 0, b3, b2],
            [0, a3, 0, 0, b3],
        ]
    )
    x = np.linalg.solve(M_printed, [t1 - a1, -a2, -a3, 0, 0])
    F, G = np.r_[1.0, x[:2]], x[2:]
    res, _ = identity_residual(A_H, B_PAPER, F, G, T_PAPER)
    assert np.max(np.abs(res)) > 0.1  # A F + B G != T
    char = np.convolve(A_H, F) + np.convolve(B_PAPER, G)
    poles = np.roots(char)
    big = np.sort(np.abs(poles))[::-1][:3]
    # docs/PAPER_NOTES.md: closed-loop poles 0.653, 0.653, 0.366 instead of 0.8
    np.testing.assert_allclose(big, [0.653, 0.653, 0.366], atol=1e-3)
    assert np.min(np.abs(poles - 0.8)) > 0.1
    # and the corrected solver differs from it
    F_ok, G_ok = solve_diophantine(A_H, B_PAPER, T_PAPER)
    assert not np.allclose(G_ok, G, rtol=1e-3)


# --- random coprime pairs (hypothesis) ---------------------------------------


@st.composite
def _roots(draw: st.DrawFn, count: int, rmin: float, rmax: float) -> list[complex]:
    n_pairs = draw(st.integers(0, count // 2))
    out: list[complex] = []
    for _ in range(n_pairs):
        rad = draw(st.floats(rmin, rmax))
        ang = draw(st.floats(0.15, np.pi - 0.15))
        z = rad * np.exp(1j * ang)
        out += [z, np.conj(z)]
    for _ in range(count - 2 * n_pairs):
        mag = draw(st.floats(rmin, rmax))
        sign = draw(st.sampled_from([-1.0, 1.0]))
        out.append(complex(sign * mag))
    return out


@st.composite
def coprime_problem(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = draw(st.integers(1, 5))
    delay = draw(st.integers(1, 2))
    n_zeros = draw(st.integers(0, n))
    pa = draw(_roots(n, 0.1, 1.4))
    zb = draw(_roots(n_zeros, 0.1, 1.4))
    allr = pa + zb
    # keep every root apart from every other by > 0.05 (A and B then coprime)
    for i in range(len(allr)):
        for j in range(i + 1, len(allr)):
            assume(abs(allr[i] - allr[j]) > 0.05)
    gain = draw(st.floats(0.01, 10.0)) * draw(st.sampled_from([-1.0, 1.0]))
    A = np.poly(pa).real if pa else np.ones(1)
    B = np.r_[np.zeros(delay), gain * (np.poly(zb).real if zb else np.ones(1))]
    n_T = draw(st.integers(1, n + B.size - 2))  # deg T <= n + m - 1
    T = np.poly(draw(_roots(n_T, 0.0, 0.95))).real
    return A, B, T


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.filter_too_much]
)
@given(coprime_problem())
def test_identity_random_coprime(problem: tuple[np.ndarray, ...]) -> None:
    A, B, T = problem
    n, m = A.size - 1, B.size - 1
    F, G = solve_diophantine(A, B, T, cond_max=1e14)
    assert F.shape == (m,) and G.shape == (n,)
    assert F[0] == 1.0
    res, scale = identity_residual(A, B, F, G, T)
    assert np.max(np.abs(res)) <= 1e-9 * scale


@settings(max_examples=40, deadline=None)
@given(coprime_problem())
def test_integral_design_random(problem: tuple[np.ndarray, ...]) -> None:
    A, B, T = problem
    assume(abs(B.sum()) > 1e-3 and abs(np.polyval(B[::-1], 1.0)) > 1e-3)
    d = design_pole_placement(A, B, T, integral=True, cond_max=1e14)
    res, scale = identity_residual(A, B, d.F, d.G, T)
    assert np.max(np.abs(res)) <= 1e-9 * scale
    assert abs(d.F.sum()) <= 1e-9 * max(1.0, np.abs(d.F).sum())


# --- (nearly) not coprime ----------------------------------------------------------


def test_common_factor_raises_with_condition_number() -> None:
    A = np.poly([0.5, 0.9, 0.2])
    B = 0.01 * np.r_[0.0, np.poly([0.5, 0.3])]
    with pytest.raises(NotCoprimeError, match=r"cond\(Sylvester\) = .* exceeds 1e\+10"):
        solve_diophantine(A, B, T_PAPER)
    try:
        solve_diophantine(A, B, T_PAPER)
    except NotCoprimeError as e:
        assert e.condition_number > 1e10
        assert isinstance(e, ValueError)


def test_near_common_factor_raises() -> None:
    pole = float(np.max(np.roots(A_H).real))  # 0.9976
    B = 0.01176 * np.r_[0.0, np.poly([pole + 1e-7, 0.3])]
    with pytest.raises(NotCoprimeError, match=r"not coprime: cond"):
        solve_diophantine(A_H, B, T_PAPER)
    # same B with the zero moved well away from the pole is fine
    B_ok = 0.01176 * np.r_[0.0, np.poly([pole - 0.2, 0.3])]
    F, G = solve_diophantine(A_H, B_ok, T_PAPER)
    res, scale = identity_residual(A_H, B_ok, F, G, T_PAPER)
    assert np.max(np.abs(res)) <= 1e-9 * scale


def test_cond_max_is_applied() -> None:
    # cond for the paper's plant is ~1.4e4: a lower threshold must trip
    with pytest.raises(NotCoprimeError, match=r"exceeds 1e\+03") as info:
        solve_diophantine(A_H, B_PAPER, T_PAPER, cond_max=1e3)
    assert 1e4 < info.value.condition_number < 1e5


# --- integral action ---------------------------------------------------------------


def test_integral_action() -> None:
    d = design_pole_placement(A_H, B_PAPER, integral=True)
    assert d.integral
    assert d.F.size == 4 and d.G.size == 4  # F = (1 - z^-1) F1, deg F1 = 2; deg G = 3
    assert abs(d.F.sum()) < 1e-12  # F(1) = 0
    assert d.Kf == pytest.approx(d.G.sum(), rel=1e-10)  # Kf = G(1)
    assert d.Kf == pytest.approx(0.2 / 0.00302, rel=1e-12)
    res, _ = identity_residual(A_H, B_PAPER, d.F, d.G, T_PAPER)
    assert np.max(np.abs(res)) <= 1e-9
    # F really contains the factor (1 - z^-1): synthetic division leaves no remainder
    q, r = np.polydiv(d.F[::-1], [-1.0, 1.0])  # reversed: descending powers of z^-1
    np.testing.assert_allclose(r, 0.0, atol=1e-12)
    # static gain on a DIFFERENT plant, computed from the polynomials by hand
    B1 = B_PAPER.sum()
    gain_int = d.Kf * B1 / (A_HP.sum() * d.F.sum() + B1 * d.G.sum())
    assert gain_int == pytest.approx(1.0, abs=1e-10)
    d0 = design_pole_placement(A_H, B_PAPER)
    gain0 = d0.Kf * B1 / (A_HP.sum() * d0.F.sum() + B1 * d0.G.sum())
    assert abs(gain0 - 1.0) > 0.01
    assert d0.Kf * B1 / (A_H.sum() * d0.F.sum() + B1 * d0.G.sum()) == pytest.approx(
        1.0, abs=1e-10
    )


def test_integral_removes_steady_state_error_in_simulation() -> None:
    d = design_pole_placement(A_H, B_PAPER, integral=True)
    F, G, Kf = d.control_law_coefficients()
    y, u, v = simulate(A_HP, B_PAPER, F, G, Kf, np.full(400, 0.02))
    # H' under H's integral design: stable (checked by the poles) and y -> r
    assert np.max(np.abs(closed_loop(d, A_HP)[1])) < 1.0
    assert y[-1] == pytest.approx(0.02, rel=1e-6)


# --- fixed design on H applied to H' ---------------------------------------------


def test_fixed_design_on_H_prime() -> None:
    d = design_pole_placement(A_H, B_PAPER)
    char = np.convolve(A_HP, d.F) + np.convolve(B_PAPER, d.G)
    poles = np.roots(char)
    mods = np.sort(np.abs(poles))[::-1]
    # docs/PAPER_NOTES.md: 0.84, 0.647 +-, 0.363 +-
    np.testing.assert_allclose(mods, [0.84, 0.647, 0.647, 0.363, 0.363], atol=5e-3)
    real_pole = poles[np.abs(poles.imag) < 1e-9]
    assert real_pole.size == 1 and real_pole[0].real == pytest.approx(0.84, abs=5e-3)
    assert np.all(mods < 1.0)  # stays stable


# --- validation ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("A", "B", "T", "match"),
    [
        (
            [2.0, -1.841, 0.9311, -0.08952],
            B_PAPER,
            T_PAPER,
            r"A must be monic, got A\[0\]=2",
        ),
        (
            A_H,
            [0.01176, -0.01463, 0.00589],
            T_PAPER,
            r"B must carry at least one .*B\[0\]=0.01176",
        ),
        (A_H, B_PAPER, [2.0, -0.8], r"T must be monic, got T\[0\]=2"),
        (A_H, B_PAPER, np.r_[1.0, np.full(6, 0.1)], r"deg T = 6 is too high.* 5"),
        (A_H, [0.0, np.nan, 0.0, 0.0], T_PAPER, r"B must have finite coefficients"),
        ([1.0, np.nan, 0.9, 0.1], B_PAPER, T_PAPER, r"A must have finite coefficients"),
        (A_H, B_PAPER, [1.0, np.inf], r"T must have finite coefficients"),
        ([1.0], B_PAPER, T_PAPER, r"A must have degree >= 1"),
        (A_H, [0.0, 0.0], T_PAPER, r"B must not be identically zero"),
    ],
)
def test_bad_inputs(A: object, B: object, T: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        solve_diophantine(A, B, T)  # type: ignore[arg-type]


def test_trailing_zeros_in_T_do_not_count_as_degree() -> None:
    F, G = solve_diophantine(A_H, B_PAPER, [1.0, -0.8, 0, 0, 0, 0, 0])
    F0, G0 = solve_diophantine(A_H, B_PAPER, T_PAPER)
    np.testing.assert_allclose(F, F0, rtol=1e-12)
    np.testing.assert_allclose(G, G0, rtol=1e-12)


def test_feedforward_gain_rejects_zero_dc_gain() -> None:
    with pytest.raises(ValueError, match=r"B\(1\) = 0.0 is too close to zero"):
        feedforward_gain([0.0, 1.0, -1.0], T_PAPER)


def test_integral_design_with_zero_dc_gain_is_not_coprime() -> None:
    # B(1) = 0 means B shares the root z = 1 with A (1 - z^-1)
    with pytest.raises(NotCoprimeError, match=r"cond"):
        design_pole_placement(A_H, [0.0, 0.01, -0.01], integral=True)


def test_desired_polynomial() -> None:
    np.testing.assert_array_equal(desired_polynomial(), [1.0, -0.8])
    np.testing.assert_array_equal(desired_polynomial(-0.5), [1.0, -0.5])
    with pytest.raises(ValueError, match=r"\|t1\| < 1.*got 1.2"):
        desired_polynomial(1.2)


def test_design_is_frozen_and_readonly() -> None:
    d = design_pole_placement(A_H, B_PAPER)
    assert isinstance(d, PolePlacementDesign)
    with pytest.raises(AttributeError):
        d.Kf = 1.0  # type: ignore[misc]
    with pytest.raises(ValueError, match=r"read-only"):
        d.F[1] = 0.0
    assert 1e4 < d.condition_number < 1e5


# --- rst_step -----------------------------------------------------------------------


def simulate(
    A: np.ndarray,
    B: np.ndarray,
    F: tuple[float, ...],
    G: tuple[float, ...],
    Kf: float,
    r: np.ndarray,
    *,
    u_max: float | None = None,
    A_aw: tuple[float, ...] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closed loop of an ARX plant and rst_step, plain arithmetic, zero start."""
    N = r.size
    nA, nB = A.size - 1, B.size - 1
    H = max(nA, nB, len(F), len(G)) + 1
    y = np.zeros(N + H)
    u = np.zeros(N + H)
    v = np.zeros(N + H)
    for k in range(N):
        kk = k + H
        y[kk] = -sum(A[i] * y[kk - i] for i in range(1, nA + 1)) + sum(
            B[i] * u[kk - i] for i in range(1, nB + 1)
        )
        y_hist = [y[kk - j] for j in range(len(G))]
        u_hist = [u[kk - i] for i in range(1, len(F))]
        v_hist = [v[kk - i] for i in range(1, len(F))]
        u[kk], v[kk] = rst_step(
            F, G, Kf, r[k], y_hist, u_hist, v_hist, u_max=u_max, A_aw=A_aw
        )
    return y[H:], u[H:], v[H:]


def test_rst_step_plain_equals_difference_equation() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        F = np.r_[1.0, rng.normal(size=2)]
        G = rng.normal(size=3)
        Kf, r = float(rng.normal()), float(rng.normal())
        y_hist, v_hist = rng.normal(size=3), rng.normal(size=2)
        u, v = rst_step(
            tuple(F), tuple(G), Kf, r, list(y_hist), [9.0, 9.0], list(v_hist)
        )
        expected = Kf * r - G @ y_hist - F[1:] @ v_hist
        assert v == pytest.approx(expected, rel=1e-12, abs=1e-12)
        assert u == v
    # saturation: u clipped, v not
    u, v = rst_step((1.0,), (1.0,), 10.0, 1.0, [0.0], [], [], u_max=2.0)
    assert (u, v) == (2.0, 10.0)
    u, v = rst_step((1.0,), (1.0,), 10.0, -1.0, [0.0], [], [], u_max=2.0)
    assert (u, v) == (-2.0, -10.0)


def test_rst_step_anti_windup_equals_difference_equation() -> None:
    F, G, Kf, r = (1.0, -3.0, 2.0), (300.0, -250.0, 30.0), 66.0, 0.01
    A_aw = (1.0, -0.5, 0.06)
    y_hist, u_hist, v_hist = [0.01, 0.009, 0.008], [1.0, 0.7], [1.4, 0.7]
    _, v = rst_step(F, G, Kf, r, y_hist, u_hist, v_hist, A_aw=A_aw)
    expected = (
        Kf * r
        - (300 * 0.01 - 250 * 0.009 + 30 * 0.008)
        + (-0.5 + 3.0) * 1.0
        + (0.06 - 2.0) * 0.7
        - (-0.5 * 1.4 + 0.06 * 0.7)
    )
    assert v == pytest.approx(expected, rel=1e-13)


def square_wave(N: int, amp: float, period: int) -> np.ndarray:
    k = np.arange(N)
    return np.where((k // (period // 2)) % 2 == 0, amp, -amp)


@pytest.mark.parametrize("A_aw", [None, (1.0, -0.5, 0.06), (1.0, -1.6, 0.64)])
def test_closed_loop_follows_reference_model_without_saturation(
    A_aw: tuple[float, ...] | None,
) -> None:
    d = design_pole_placement(A_H, B_PAPER)
    F, G, Kf = d.control_law_coefficients()
    if A_aw is None:
        A_aw = tuple(anti_windup_polynomial(d))
    else:
        anti_windup_polynomial(d, A_aw)  # validates
    r = square_wave(300, 0.05, 100)
    y_p, u_p, v_p = simulate(A_H, B_PAPER, F, G, Kf, r)
    y_a, u_a, v_a = simulate(A_H, B_PAPER, F, G, Kf, r, A_aw=A_aw)
    np.testing.assert_allclose(u_a, u_p, rtol=1e-9, atol=1e-9 * np.max(np.abs(u_p)))
    np.testing.assert_allclose(y_a, y_p, rtol=1e-9, atol=1e-12)
    # independent: the designed closed loop is y = (Kf B / T) r
    y_m = lfilter(Kf * B_PAPER, T_PAPER, r)
    np.testing.assert_allclose(y_p, y_m, atol=1e-9)


def test_anti_windup_bounds_v_under_saturation() -> None:
    d = design_pole_placement(A_H, B_PAPER)
    F, G, Kf = d.control_law_coefficients()
    r = square_wave(600, 0.05, 200)
    u_max = 1.0
    y_p, u_p, v_p = simulate(A_H, B_PAPER, F, G, Kf, r, u_max=u_max)
    A_aw = tuple(anti_windup_polynomial(d))
    y_a, u_a, v_a = simulate(A_H, B_PAPER, F, G, Kf, r, u_max=u_max, A_aw=A_aw)
    assert np.any(np.abs(u_a) >= u_max)  # saturation does occur
    assert np.max(np.abs(u_a)) <= u_max and np.max(np.abs(u_p)) <= u_max
    # plain law winds up (F is unstable: roots 2.03, 1.14) ...
    assert np.max(np.abs(v_p)) > 1e3
    assert np.max(np.abs(y_p)) > 1.0
    # ... the anti-windup law keeps v bounded and y near the reference
    assert np.max(np.abs(v_a)) < 100.0
    assert np.max(np.abs(y_a)) < 1.1 * 0.05
    assert np.sqrt(np.mean((r - y_a) ** 2)) < 0.03


def test_anti_windup_polynomial_validation() -> None:
    d = design_pole_placement(A_H, B_PAPER)
    np.testing.assert_array_equal(anti_windup_polynomial(d), [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(anti_windup_polynomial(d, [1, -0.5, 0]), [1, -0.5, 0])
    with pytest.raises(ValueError, match=r"A_aw must be monic, got A_aw\[0\]=2"):
        anti_windup_polynomial(d, [2.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"F's degree 2 \(length 3\), got length 2"):
        anti_windup_polynomial(d, [1.0, -0.5])
    with pytest.raises(ValueError, match=r"A_aw must be stable"):
        anti_windup_polynomial(d, [1.0, -2.5, 1.0])  # roots 2 and 0.5
    di = design_pole_placement(A_H, B_PAPER, integral=True)
    assert anti_windup_polynomial(di).size == 4
