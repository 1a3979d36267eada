"""Polynomial helpers for polynomials in the backward shift operator z^-1.

Convention (project-wide): a polynomial is a 1-D float64 array ``p`` whose entry
``p[i]`` is the coefficient of ``z^-i``, so ``p(z^-1) = p[0] + p[1] z^-1 + ...``.
``A = [1, a1, a2, a3]`` is monic; ``B = [0, b1, b2, b3]`` carries the plant's
one-sample delay. Products are convolutions (``np.convolve``), the value at z = 1 is
the coefficient sum.

Nothing here depends on anything but numpy.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["as_poly", "sylvester_matrix", "trim_trailing"]

PolyLike = npt.ArrayLike
FloatArray = npt.NDArray[np.float64]


def _real_array(p: PolyLike, name: str) -> FloatArray:
    """``p`` as a float64 array; ValueError if ragged, not numbers or complex."""
    try:
        arr = np.asarray(p)
        if not np.iscomplexobj(arr):
            return np.array(arr, dtype=np.float64)
    except (TypeError, ValueError) as e:  # ragged input, or not numbers
        raise ValueError(f"{name} must be a 1-D array of floats, got {p!r}") from e
    raise ValueError(f"{name} must have real coefficients, got {arr!r}")


def as_poly(p: PolyLike, name: str = "p") -> FloatArray:
    """Validate and convert a polynomial in z^-1 to a 1-D float64 array.

    Parameters
    ----------
    p : array_like, shape (n + 1,)
        Coefficients in ascending powers of z^-1 (``p[i]`` multiplies z^-i).
    name : str, default "p"
        Name used in error messages.

    Returns
    -------
    numpy.ndarray of float64, shape (n + 1,)
        A new array (never a view of the input).

    Raises
    ------
    ValueError
        If ``p`` is not 1-D, is empty, is complex, cannot be converted to float,
        or holds a NaN or an infinity.

    Examples
    --------
    >>> as_poly([1, -0.8])
    array([ 1. , -0.8])
    """
    arr = _real_array(p, name)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {arr.shape}")
    if arr.size == 0:
        raise ValueError(f"{name} must have at least one coefficient, got []")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must have finite coefficients, got {arr.tolist()}")
    return arr


def trim_trailing(p: PolyLike) -> FloatArray:
    """Drop trailing zero coefficients (highest powers of z^-1).

    Parameters
    ----------
    p : array_like, shape (n + 1,)
        Coefficients in ascending powers of z^-1.

    Returns
    -------
    numpy.ndarray of float64, shape (k + 1,)
        At least one coefficient is always kept (``[0.0]`` for the zero
        polynomial).

    Examples
    --------
    >>> trim_trailing([1, -0.8, 0, 0])
    array([ 1. , -0.8])
    """
    arr = as_poly(p, "p")
    nz = np.flatnonzero(arr)
    if nz.size == 0:
        return arr[:1] * 0.0
    return arr[: nz[-1] + 1].copy()


def sylvester_matrix(A: PolyLike, B: PolyLike, deg_F: int, deg_G: int) -> FloatArray:
    """Matrix of the Diophantine equation ``A F + B G = T`` with F monic.

    Parameters
    ----------
    A : array_like, shape (n + 1,)
        Plant denominator in z^-1 (monic in use; ``A[0]`` is not read).
    B : array_like, shape (m + 1,)
        Plant numerator in z^-1, with its delay (``B[0] = 0`` in use).
    deg_F : int
        Degree of the monic F = 1 + f1 z^-1 + ... + f_degF z^-degF (>= 0).
    deg_G : int
        Degree of G = g0 + g1 z^-1 + ... + g_degG z^-degG (>= 0).

    Returns
    -------
    M : numpy.ndarray of float64, shape (N, deg_F + deg_G + 1)
        ``N = max(n + deg_F, m + deg_G)``. For ``x = [f1..f_degF, g0..g_degG]``,
        ``M @ x`` holds the coefficients of z^-1 .. z^-N of ``A F + B G - A``, so
        the unknowns solve ``M x = T[1:N+1] - A[1:N+1]`` (zero-padded).

    Raises
    ------
    ValueError
        If a degree is negative or not an integer, or A or B is invalid.

    Notes
    -----
    Entry ``M[k-1, i-1] = A[k-i]`` (column of f_i) and
    ``M[k-1, deg_F + j] = B[k-j]`` (column of g_j), zero outside the index
    ranges. For the paper's third-order plant (n = m = 3, deg F = deg G = 2)
    the matrix is 5x5::

        [[1,  0,  b1, 0,  0 ],
         [a1, 1,  b2, b1, 0 ],
         [a2, a1, b3, b2, b1],
         [a3, a2, 0,  b3, b2],
         [0,  a3, 0,  0,  b3]]

    The paper's Eq. 14 prints 0 in place of the third row's b1, a misprint
    (docs/PAPER_NOTES.md).

    References
    ----------
    .. [1] K. J. Astrom and B. Wittenmark, *Computer-Controlled Systems*,
       3rd ed., Prentice Hall, 1997, Sec. 5.2 (the Diophantine equation).
    .. [2] R. Ghazali et al., "Self-tuning control of an electro-hydraulic
       actuator system", IJSSIS 4(2), 2011, Eq. 14.

    Examples
    --------
    >>> sylvester_matrix([1, 0.5], [0, 2.0], 0, 0)
    array([[2.]])
    """
    A_ = as_poly(A, "A")
    B_ = as_poly(B, "B")
    for label, d in (("deg_F", deg_F), ("deg_G", deg_G)):
        if isinstance(d, bool) or not isinstance(d, (int, np.integer)) or d < 0:
            raise ValueError(f"{label} must be a non-negative integer, got {d!r}")
    dF, dG = int(deg_F), int(deg_G)
    n, m = A_.size - 1, B_.size - 1
    N = max(n + dF, m + dG)
    M = np.zeros((N, dF + dG + 1))
    for i in range(1, dF + 1):
        # f_i multiplies A shifted by i: coefficient of z^-k is A[k - i]
        M[i - 1 : i - 1 + n + 1, i - 1] = A_
    for j in range(dG + 1):
        # g_j multiplies B shifted by j; row k-1 <-> z^-k, so row j + l - 1 <-> B[l]
        col = dF + j
        for lag in range(B_.size):
            k = j + lag
            if k >= 1:
                M[k - 1, col] = B_[lag]
    return M
