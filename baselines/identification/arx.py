"""Least-squares ARX estimation: the fit result and :func:`fit_arx`."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike
from scipy import signal

from baselines.identification import criteria
from baselines.identification._validation import (
    FloatArray,
    as_int,
    as_signal,
    same_length,
)
from eha_gym.core.arx_fit import arx_least_squares

__all__ = ["ARXFit", "fit_arx"]


@dataclass(frozen=True, eq=False)
class ARXFit:
    """Result of a least-squares ARX fit (see :func:`fit_arx`).

    Attributes
    ----------
    A : ndarray, shape (na + 1,)
        Monic ``A(z^-1) = [1, a_1, ..., a_na]``.
    B : ndarray, shape (nk + nb,)
        ``B(z^-1) = [0]*nk + [b_1, ..., b_nb]`` (carries its delay).
    theta : ndarray, shape (d,)
        ``[a_1..a_na, b_1..b_nb]``.
    residuals : ndarray, shape (N,)
        One-step prediction errors ``eps(k) = y(k) - phi(k)' theta`` for
        ``k = start..len(y)-1`` of the estimation data.
    N : int
        Number of residuals.
    d : int
        Number of parameters, ``na + nb``.
    loss : float
        ``V = mean(eps^2)`` (output units^2).
    noise_variance : float
        Unbiased ``sigma^2 = V N / (N - d)``.
    covariance : ndarray, shape (d, d)
        ``sigma^2 (Phi' Phi)^-1``, the asymptotic covariance of ``theta``.
    standard_errors : ndarray, shape (d,)
        ``sqrt(diag(covariance))``.
    na, nb, nk : int
        Orders and input delay.
    start : int
        Index of the first regression row in the estimation data.
    method : {"arx", "iv"}
        Estimator: least squares (:func:`fit_arx`) or instrumental variables
        (:func:`~baselines.identification.fit_iv`). For ``"iv"`` the ``residuals``
        and ``loss`` are those of the simulation error ``y - y_s`` (the only error
        the IV model defines: it carries no noise model).

    Notes
    -----
    The arrays are read-only.
    """

    A: FloatArray
    B: FloatArray
    theta: FloatArray
    residuals: FloatArray
    N: int
    d: int
    loss: float
    noise_variance: float
    covariance: FloatArray
    standard_errors: FloatArray
    na: int
    nb: int
    nk: int
    start: int
    method: str = "arx"

    @property
    def fpe(self) -> float:
        """Akaike's final prediction error at ``(loss, d, N)``."""
        return criteria.fpe(self.loss, self.d, self.N)

    @property
    def n_init(self) -> int:
        """Samples needed before the first full regressor: ``max(na, nk + nb - 1)``."""
        return max(self.na, self.nk + self.nb - 1)

    # --- model use ----------------------------------------------------------
    def simulate(self, u: ArrayLike, y0: ArrayLike | None = None) -> FloatArray:
        r"""Simulate the output ``y_s = (B / A) u`` from the input alone.

        Parameters
        ----------
        u : array_like, shape (N,)
            Input sequence (input units).
        y0 : array_like, shape (m,), optional
            Measured outputs ``y(0..m-1)``, ``m <= N``, used as initial conditions.
            If None (default), all signals are zero before ``k = 0``.

        Returns
        -------
        ndarray, shape (N,)
            With ``y0`` None: ``scipy.signal.lfilter(B, A, u)`` (zero initial
            conditions). With ``y0``: ``y_s(k) = y0(k)`` for ``k < m`` and, from
            ``k = m`` on, ``A y_s = B u`` driven by ``u`` with the past outputs
            ``y0`` and past inputs ``u(0..m-1)`` as the filter's initial state
            (``scipy.signal.lfiltic``); values before ``k = 0`` are zero. Passing
            ``y0 = y[:n_init]`` makes the simulation start exactly like the data.

        Raises
        ------
        ValueError
            If ``u`` or ``y0`` is not finite and 1-D, or ``len(y0) > len(u)``.

        Notes
        -----
        .. math:: y_s(k) = -\sum_{i=1}^{n_a} a_i y_s(k-i)
                  + \sum_{j=1}^{n_b} b_j u(k - n_k - j + 1)
        """
        ua = as_signal(u, "u")
        if y0 is None:
            return np.asarray(signal.lfilter(self.B, self.A, ua), dtype=np.float64)
        y0a = as_signal(y0, "y0")
        m = y0a.size
        if m > ua.size:
            raise ValueError(
                f"y0 must not be longer than u, got len(y0) = {m} > len(u) = {ua.size}"
            )
        out = np.empty_like(ua)
        out[:m] = y0a
        if m < ua.size:
            out[m:] = continue_simulation(self.A, self.B, ua, y0a)
        return out

    def fit_percent(self, y: ArrayLike, u: ArrayLike) -> float:
        """Fit in percent of the simulated model on ``(y, u)`` (MATLAB's ``compare``).

        The first ``n_init`` samples of ``y`` are the simulation's initial conditions
        (:meth:`simulate`); the fit (:func:`~baselines.identification.fit_percent`) is
        over samples ``n_init..N-1``, as the paper's Table 1. ``-inf`` where the
        simulation diverges.

        Raises
        ------
        ValueError
            If the data are invalid or too short, or ``y`` is constant over the
            compared samples.
        """
        ya = as_signal(y, "y")
        ua = as_signal(u, "u")
        same_length(ya, ua, "y", "u")
        k0 = self.n_init
        if ya.size - k0 < 2:
            raise ValueError(
                f"need at least {k0 + 2} samples for the fit, got {ya.size}"
            )
        with np.errstate(over="ignore", invalid="ignore"):
            yhat = self.simulate(ua, ya[:k0])
        if not np.all(np.isfinite(yhat[k0:])):
            return -math.inf  # the model's simulation diverges (an unstable fit)
        return criteria.fit_percent(ya[k0:], yhat[k0:])


def continue_simulation(
    A: FloatArray, B: FloatArray, u: FloatArray, y0: FloatArray
) -> FloatArray:
    """``y_s(k)`` of ``A y_s = B u`` for ``k >= len(y0)``, from the data's past."""
    m = y0.size
    zi = signal.lfiltic(B, A, y0[::-1][: A.size - 1], u[:m][::-1][: B.size - 1])
    return np.asarray(signal.lfilter(B, A, u[m:], zi=zi)[0], dtype=np.float64)


class FitData(NamedTuple):
    """Validated data and orders of a fit (see :func:`check_fit_data`)."""

    y: FloatArray
    u: FloatArray
    na: int
    nb: int
    nk: int
    start: int


def check_fit_data(
    y: ArrayLike, u: ArrayLike, na: int, nb: int, nk: int, start: int | None
) -> FitData:
    """Validate the data, orders and first row of an ARX-structure fit.

    ``na >= 0``, ``nb >= 1``, ``nk >= 0``; ``start`` defaults to (and must be at
    least) ``max(na, nb + nk - 1)``, and there must be more rows than parameters.
    ValueError otherwise, naming the bad value.
    """
    ya = as_signal(y, "y")
    ua = as_signal(u, "u")
    same_length(ya, ua, "y", "u")
    na = as_int(na, "na", 0)
    nb = as_int(nb, "nb", 1)
    nk = as_int(nk, "nk", 0)
    n0 = max(na, nb + nk - 1)
    k0 = n0 if start is None else as_int(start, "start", 0)
    if k0 < n0:
        raise ValueError(
            f"start must be >= max(na, nb + nk - 1) = {n0}, got start = {k0}"
        )
    if ya.size - k0 <= na + nb:
        raise ValueError(
            f"not enough data: {ya.size} samples give N = {ya.size - k0} regression "
            f"rows from start = {k0}, need more than d = na + nb = {na + nb}"
        )
    return FitData(ya, ua, na, nb, nk, k0)


def make_fit(
    data: FitData,
    theta: FloatArray,
    residuals: FloatArray,
    inv_gram: FloatArray,
    method: str,
    scale: FloatArray | None = None,
) -> ARXFit:
    """Assemble a read-only :class:`ARXFit` from an estimate.

    ``loss = mean(residuals^2)``, ``sigma^2 = loss N / (N - d)`` and ``covariance =
    sigma^2 inv_gram`` (symmetrised; divided by ``scale scale'`` where ``inv_gram`` is
    that of the column-scaled problem).
    """
    N, d = residuals.size, theta.size
    V = float(np.mean(residuals**2))
    sigma2 = V * N / (N - d)
    cov = sigma2 * inv_gram
    if scale is not None:
        cov = cov / np.outer(scale, scale)
    cov = 0.5 * (cov + cov.T)
    se = np.sqrt(np.diag(cov))
    A = np.concatenate(([1.0], theta[: data.na]))
    B = np.concatenate((np.zeros(data.nk), theta[data.na :]))
    for arr in (A, B, theta, residuals, cov, se):
        arr.setflags(write=False)
    # Positional, in the order of ARXFit's fields (A .. method).
    orders = (data.na, data.nb, data.nk, data.start)
    return ARXFit(A, B, theta, residuals, N, d, V, sigma2, cov, se, *orders, method)


def fit_arx(
    y: ArrayLike,
    u: ArrayLike,
    na: int,
    nb: int,
    nk: int = 1,
    *,
    start: int | None = None,
) -> ARXFit:
    r"""Least-squares estimate of an ARX model ``A(z^-1) y = B(z^-1) u + e``.

    Parameters
    ----------
    y, u : array_like, shape (N_data,)
        Output and input samples (output and input units), same length.
    na : int
        Degree of the monic ``A``, >= 0.
    nb : int
        Number of ``B`` coefficients, >= 1.
    nk : int, default 1
        Input delay in samples, >= 0 (``B = [0]*nk + [b_1..b_nb]``).
    start : int, optional
        First sample used as a regression row; default and minimum
        ``max(na, nb + nk - 1)`` (a common value fits all orders on the same rows).

    Returns
    -------
    ARXFit
        Estimates, residuals, loss, covariance and criteria (``method="arx"``).

    Raises
    ------
    ValueError
        If the lengths differ, a value is not finite, an order is out of range,
        there are no more regression rows than parameters, or the regressor is
        rank deficient (input not persistently exciting).

    Notes
    -----
    With ``phi(k)`` stacked into ``Phi`` (N x d) and ``Y`` for ``k = start..``,
    :func:`eha_gym.core.arx_fit.arx_least_squares` (column-scaled SVD solve) gives

    .. math::

        \hat\theta = \arg\min \lVert Y - \Phi\theta \rVert^2, \quad
        \varepsilon = Y - \Phi\hat\theta, \quad
        V = \tfrac{1}{N}\varepsilon'\varepsilon, \quad
        \operatorname{cov}\hat\theta = \frac{V N}{N - d} (\Phi'\Phi)^{-1}

    (the covariance from the SVD of the scaled regressor). Ljung [1]_, Sec. 7.3.

    References
    ----------
    .. [1] L. Ljung, *System Identification*, 2nd ed., 1999.

    Examples
    --------
    >>> from scipy.signal import lfilter
    >>> u = np.random.default_rng(0).choice([-1.0, 1.0], 500)
    >>> y = lfilter([0.0, 0.5], [1.0, -0.8], u)
    >>> np.round(fit_arx(y, u, na=1, nb=1).theta, 6)
    array([-0.8,  0.5])
    """
    data = check_fit_data(y, u, na, nb, nk, start)
    ls = arx_least_squares(data.y, data.u, data.na, data.nb, data.nk, data.start)
    if ls.rank < data.na + data.nb:
        raise ValueError(
            f"regressor matrix is rank deficient (rank {ls.rank} < d = "
            f"{data.na + data.nb}): the input is not persistently exciting enough "
            f"for na = {data.na}, nb = {data.nb}"
        )
    _, s, Vt = np.linalg.svd(ls.regressor / ls.scale, full_matrices=False)
    inv_gram_scaled = (Vt.T / s**2) @ Vt
    return make_fit(data, ls.theta, ls.residuals, inv_gram_scaled, "arx", ls.scale)
