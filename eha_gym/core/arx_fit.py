"""The one ARX least-squares kernel: the regressor and its (scaled) solution.

Both :func:`baselines.identification.fit_arx` and :func:`fit_arx3` (the reference
model of the rig, :func:`eha_gym.core.hydraulics.reference_arx`) call
:func:`arx_least_squares`; it lives in
``eha_gym.core`` because ``eha_gym`` may not import ``baselines``. Pure numpy.

Model and ordering (MATLAB's): ``A(z^-1) y(k) = B(z^-1) u(k) + c0 + e(k)`` with
``theta = [a_1..a_na, b_1..b_nb(, c0)]`` and
``phi(k) = [-y(k-1)..-y(k-na), u(k-nk)..u(k-nk-nb+1)(, 1)]``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["ARXLeastSquares", "arx_least_squares", "arx_regressor", "fit_arx3"]

FloatArray = NDArray[np.float64]


def arx_regressor(
    y: FloatArray, u: FloatArray, na: int, nb: int, nk: int, start: int
) -> FloatArray:
    """Stack the rows ``phi(k)`` for ``k = start..N-1``.

    Parameters
    ----------
    y, u : ndarray, shape (N,)
        Output and input (already validated, float64, same length).
    na, nb, nk : int
        Orders and input delay; needs ``start >= max(na, nk + nb - 1)``.
    start : int
        First regression row.

    Returns
    -------
    ndarray, shape (N - start, na + nb)
        ``[-y(k-1)..-y(k-na), u(k-nk)..u(k-nk-nb+1)]`` per row.

    Examples
    --------
    >>> arx_regressor(np.arange(4.0), 10 + np.arange(4.0), 1, 2, 1, 2)
    array([[-1., 11., 10.],
           [-2., 12., 11.]])
    """
    N = y.size
    cols = [-y[start - i : N - i] for i in range(1, na + 1)]
    cols += [u[start - nk - j : N - nk - j] for j in range(nb)]
    return np.column_stack(cols) if cols else np.empty((N - start, 0))


class ARXLeastSquares(NamedTuple):
    """Result of :func:`arx_least_squares`.

    Attributes
    ----------
    theta : ndarray, shape (d,)
        ``[a_1..a_na, b_1..b_nb]``, then the intercept ``c0`` if requested.
    residuals : ndarray, shape (N,)
        ``Y - Phi theta`` (equation errors of the regression rows).
    regressor : ndarray, shape (N, d)
        ``Phi`` (with the column of ones last if an intercept was requested).
    scale : ndarray, shape (d,)
        Column norms the regressor was divided by before solving (ones without
        column scaling).
    rank : int
        Numerical rank of the (scaled) regressor.
    """

    theta: FloatArray
    residuals: FloatArray
    regressor: FloatArray
    scale: FloatArray
    rank: int


def arx_least_squares(
    y: FloatArray,
    u: FloatArray,
    na: int,
    nb: int,
    nk: int,
    start: int,
    *,
    intercept: bool = False,
    column_scaling: bool = True,
) -> ARXLeastSquares:
    r"""Batch least squares ``theta = argmin ||Y - Phi theta||^2`` of an ARX model.

    Parameters
    ----------
    y, u : ndarray, shape (N_data,)
        Output and input (validated by the caller: finite, 1-D, same length).
    na, nb, nk : int
        Orders and input delay.
    start : int
        First regression row, ``>= max(na, nk + nb - 1)``.
    intercept : bool, default False
        Append a column of ones (the estimate then ends with the offset ``c0``).
    column_scaling : bool, default True
        Divide each column by its norm before ``np.linalg.lstsq`` and scale the
        solution back (``b_i ~ 1e-2`` against ``a_i ~ 1`` on this plant).

    Returns
    -------
    ARXLeastSquares

    Raises
    ------
    ValueError
        If a column of the regressor is identically zero (with column scaling).

    Notes
    -----
    .. math:: \hat\theta = (\Phi'\Phi)^{-1}\Phi' Y

    solved by SVD (``np.linalg.lstsq``, ``rcond=None``), never by the normal
    equations.

    Examples
    --------
    >>> from scipy.signal import lfilter
    >>> u = np.sign(np.sin(np.arange(200.0) * 0.7 + 0.3))
    >>> y = lfilter([0.0, 0.5], [1.0, -0.8], u)
    >>> np.round(arx_least_squares(y, u, 1, 1, 1, 1).theta, 12)
    array([-0.8,  0.5])
    """
    Phi = arx_regressor(y, u, na, nb, nk, start)
    if intercept:
        Phi = np.column_stack([Phi, np.ones(Phi.shape[0])])
    Y = y[start:]
    if column_scaling:
        scale = np.linalg.norm(Phi, axis=0)
        if np.any(scale == 0.0):
            col = int(np.flatnonzero(scale == 0.0)[0])
            raise ValueError(
                f"regressor column {col} is identically zero: the data cannot "
                "identify this parameter"
            )
        x, _, rank, _ = np.linalg.lstsq(Phi / scale, Y, rcond=None)
        theta = x / scale
    else:
        scale = np.ones(Phi.shape[1])
        theta, _, rank, _ = np.linalg.lstsq(Phi, Y, rcond=None)
    theta = np.asarray(theta, dtype=np.float64)
    return ARXLeastSquares(theta, Y - Phi @ theta, Phi, scale, int(rank))


def fit_arx3(u: ArrayLike, y: ArrayLike) -> FloatArray:
    """Least-squares third-order ARX fit with an intercept.

    ``y(k) = phi(k)' theta + c0``, ``phi(k) = [-y(k-1), -y(k-2), -y(k-3), u(k-1),
    u(k-2), u(k-3)]`` for k = 3..N-1; the intercept absorbs the operating point's
    offset (the plant's A(1) is small but not zero).

    Parameters
    ----------
    u, y : array_like, shape (N,)
        Input (V) and output (m).

    Returns
    -------
    theta : ndarray, shape (6,)
        ``[a1, a2, a3, b1, b2, b3]``.

    Raises
    ------
    ValueError
        If ``u`` and ``y`` are not 1-D of equal length >= 10.
    """
    ua = np.asarray(u, dtype=np.float64)
    ya = np.asarray(y, dtype=np.float64)
    if ua.shape != ya.shape or ua.ndim != 1 or ua.size < 10:
        raise ValueError(
            f"u and y must be 1-D of equal length >= 10, got {ua.shape}, {ya.shape}"
        )
    # Unscaled columns: scaling them moves theta by up to 1.1e-12 (relative) and
    # with it every number built on reference_arx.
    ls = arx_least_squares(ya, ua, 3, 3, 1, 3, intercept=True, column_scaling=False)
    return np.asarray(ls.theta[:6], dtype=np.float64)
