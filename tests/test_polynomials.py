"""Tests for baselines.design.polynomials, against numpy.polynomial and hand values."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.design import polynomials as poly

A_H = np.array([1.0, -1.841, 0.9311, -0.08952])
B_H = np.array([0.0, 0.01176, -0.01463, 0.00589])


# --- as_poly -----------------------------------------------------------------


def test_as_poly_returns_float64_copy() -> None:
    src = np.array([1, 2, 3], dtype=np.int64)
    out = poly.as_poly(src)
    assert out.dtype == np.float64
    out[0] = 99.0
    assert src[0] == 1


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        ([1.0, np.nan], r"A must have finite coefficients"),
        ([1.0, np.inf], r"A must have finite coefficients"),
        ([], r"A must have at least one coefficient"),
        ([[1.0, 2.0]], r"A must be 1-D, got shape \(1, 2\)"),
        ([1.0, 1j], r"A must have real coefficients"),
        (["x"], r"A must be a 1-D array of floats"),
        ([[1.0], [1.0, 2.0]], r"A must be a 1-D array of floats"),
    ],
)
def test_as_poly_rejects(bad: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        poly.as_poly(bad, name="A")  # type: ignore[arg-type]


# --- arithmetic ----------------------------------------------------------------


def test_trim_trailing() -> None:
    np.testing.assert_array_equal(poly.trim_trailing([1, -0.8, 0, 0]), [1, -0.8])
    np.testing.assert_array_equal(
        poly.trim_trailing([1, -0.8, 1e-14]), [1, -0.8, 1e-14]
    )
    # leading zeros (a delay) are kept
    np.testing.assert_array_equal(poly.trim_trailing([0, 0.5, 0]), [0, 0.5])
    np.testing.assert_array_equal(poly.trim_trailing([0, 0]), [0.0])


# --- Sylvester matrix --------------------------------------------------------


def test_sylvester_matrix_of_paper_plant_literal() -> None:
    a1, a2, a3 = A_H[1:]
    b1, b2, b3 = B_H[1:]
    expected = np.array(
        [
            [1, 0, b1, 0, 0],
            [a1, 1, b2, b1, 0],
            [a2, a1, b3, b2, b1],  # Eq. 14 with the b1 the paper drops
            [a3, a2, 0, b3, b2],
            [0, a3, 0, 0, b3],
        ]
    )
    M = poly.sylvester_matrix(A_H, B_H, 2, 2)
    assert M.shape == (5, 5)
    np.testing.assert_array_equal(M, expected)
    np.testing.assert_array_equal(M[2], [a2, a1, b3, b2, b1])


@pytest.mark.parametrize(
    ("n", "m", "dF", "dG"), [(3, 3, 2, 2), (2, 4, 3, 1), (4, 2, 1, 3), (3, 3, 4, 1)]
)
def test_sylvester_matrix_maps_unknowns_to_product(
    n: int, m: int, dF: int, dG: int
) -> None:
    rng = np.random.default_rng(n * 100 + m * 10 + dF)
    A = np.r_[1.0, rng.normal(size=n)]
    B = np.r_[0.0, rng.normal(size=m)]
    f = rng.normal(size=dF)
    G = rng.normal(size=dG + 1)
    F = np.r_[1.0, f]
    M = poly.sylvester_matrix(A, B, dF, dG)
    N = max(n + dF, m + dG)
    assert M.shape == (N, dF + dG + 1)
    prod = np.zeros(N + 1)
    prod[: n + dF + 1] += np.convolve(A, F)
    prod[: m + dG + 1] += np.convolve(B, G)
    prod[: n + 1] -= A
    np.testing.assert_allclose(M @ np.r_[f, G], prod[1:], atol=1e-12)
    assert prod[0] == 0.0


@pytest.mark.parametrize("bad", [-1, 1.5, True])
def test_sylvester_matrix_rejects_bad_degrees(bad: object) -> None:
    with pytest.raises(ValueError, match=r"deg_F must be a non-negative integer"):
        poly.sylvester_matrix(A_H, B_H, bad, 2)  # type: ignore[arg-type]
