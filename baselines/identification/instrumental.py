"""Instrumental-variable (IV) estimate of an ARX-structure model; :func:`fit_model`.

Least squares on ``A y = B u + e`` is consistent only when ``e`` is white: a
measurement noise ``v`` on ``y`` enters as the coloured equation error ``A v``,
which is correlated with the regressors ``-y(k-i)``, and the estimate is biased
(docs/DESIGN.md gives the rig's numbers). IV replaces the regressor in the normal
equations by instruments that are correlated with the noise-free signals but not
with the noise: here the regressor built from the noise-free output ``x = (B/A) u``
of an auxiliary model (Soderstrom & Stoica [1]_, Sec. 8.2, the "IV with an auxiliary
ARX model"; iterated it is the instrument step of IV4 without the prefilter).

References
----------
.. [1] T. Soderstrom and P. Stoica, *System Identification*, Prentice Hall, 1989,
   ch. 8.
.. [2] L. Ljung, *System Identification*, 2nd ed., 1999, Sec. 7.6 and 15.3.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import ArrayLike
from scipy import signal

from baselines.identification._validation import FloatArray, as_int
from baselines.identification.arx import (
    ARXFit,
    FitData,
    check_fit_data,
    continue_simulation,
    fit_arx,
    make_fit,
)
from eha_gym.core.arx_fit import arx_least_squares, arx_regressor

__all__ = ["METHODS", "fit_iv", "fit_model", "simulation_error", "stable_denominator"]

METHODS = ("arx", "iv")
"""Names accepted by :func:`fit_model`."""


def stable_denominator(A: FloatArray) -> FloatArray:
    """Reflect the roots of ``A`` outside the unit circle to ``1 / conj(root)``.

    Parameters
    ----------
    A : ndarray, shape (na + 1,)
        Monic denominator in ascending powers of ``z^-1``.

    Returns
    -------
    ndarray, shape (na + 1,)
        ``A`` itself (the same values) when all roots have modulus <= 1, else the
        monic polynomial with the reflected roots (same amplitude spectrum up to a
        gain). Used only to generate instruments, which need to be correlated with
        the regressor, not exact.

    Examples
    --------
    >>> np.round(stable_denominator(np.array([1.0, -2.0])), 12)
    array([ 1. , -0.5])
    """
    r = np.roots(A)
    if r.size == 0 or np.all(np.abs(r) <= 1.0):
        return A
    r = np.where(np.abs(r) > 1.0, 1.0 / np.conj(r), r)
    return np.asarray(np.real(np.poly(r)), dtype=np.float64)


def simulation_error(
    theta: FloatArray, y: FloatArray, u: FloatArray, na: int, nk: int, start: int
) -> FloatArray:
    r"""Output error ``y(k) - y_s(k)`` for ``k = start..N-1`` of ``theta``.

    Parameters
    ----------
    theta : ndarray, shape (na + nb,)
        ``[a_1..a_na, b_1..b_nb]``.
    y, u : ndarray, shape (N,)
        Measured output and input.
    na, nk : int
        Degree of ``A`` and input delay.
    start : int
        First compared sample; ``y(0..start-1)`` and ``u(0..start-1)`` are the
        simulation's initial conditions (as :meth:`ARXFit.simulate` with
        ``y0 = y[:start]``).

    Returns
    -------
    ndarray, shape (N - start,)
    """
    A = np.concatenate(([1.0], theta[:na]))
    B = np.concatenate((np.zeros(nk), theta[na:]))
    return np.asarray(y[start:] - continue_simulation(A, B, u, y[:start]))


def _iv_step(
    data: FitData, theta: FloatArray, Phi: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """One IV solve with instruments from the model ``theta``: new theta and Z."""
    A = stable_denominator(np.concatenate(([1.0], theta[: data.na])))
    B = np.concatenate((np.zeros(data.nk), theta[data.na :]))
    x = np.asarray(signal.lfilter(B, A, data.u), dtype=np.float64)
    Z = arx_regressor(x, data.u, data.na, data.nb, data.nk, data.start)
    scale = np.linalg.norm(Phi, axis=0)
    ZtPhi = (Z / scale).T @ (Phi / scale)
    if np.linalg.matrix_rank(ZtPhi) < theta.size:
        raise ValueError(
            "Z' Phi is singular: the input is not persistently exciting enough "
            f"for na = {data.na}, nb = {data.nb}"
        )
    ZtY = (Z / scale).T @ data.y[data.start :]
    return np.asarray(np.linalg.solve(ZtPhi, ZtY) / scale, dtype=np.float64), Z


def fit_iv(
    y: ArrayLike,
    u: ArrayLike,
    na: int,
    nb: int,
    nk: int = 1,
    *,
    start: int | None = None,
    iterations: int = 3,
) -> ARXFit:
    r"""Instrumental-variable estimate with instruments from a noise-free simulation.

    Parameters
    ----------
    y, u : array_like, shape (N_data,)
        Output and input, same length.
    na, nb, nk : int
        Orders and input delay (as :func:`~baselines.identification.fit_arx`).
    start : int, optional
        First regression row; default and minimum ``max(na, nb + nk - 1)``.
    iterations : int, default 3
        IV steps, >= 1: step 1 takes its instruments from the least-squares ARX
        model, each further step from the previous IV model.

    Returns
    -------
    ARXFit
        ``method="iv"``; ``residuals`` and ``loss`` are the simulation errors
        ``y - y_s`` (:func:`simulation_error`), ``covariance`` the nominal
        ``sigma^2 (Z'Phi)^-1 Z'Z (Phi'Z)^-1``.

    Raises
    ------
    ValueError
        As :func:`~baselines.identification.fit_arx`, or if ``Z' Phi`` is
        singular (the input is not persistently exciting).

    Notes
    -----
    With ``x = (B_m / A_m) u`` (zero initial state; unstable roots of ``A_m``
    reflected, :func:`stable_denominator`) and ``z(k)`` the regressor of ``x``
    and ``u``,

    .. math:: \hat\theta_{IV} = \Bigl(\sum_k z(k)\phi(k)'\Bigr)^{-1}
              \sum_k z(k) y(k).

    ``z`` depends on ``u`` only, so for an open-loop ``u`` independent of the
    noise the estimate is consistent for any noise colour (Soderstrom and Stoica,
    Sec. 8.2). Columns are scaled to unit norm before the solve.

    Examples
    --------
    Where least squares is biased by white measurement noise, IV is not:

    >>> from scipy.signal import lfilter
    >>> from baselines.identification import fit_arx
    >>> rng = np.random.default_rng(1)
    >>> u = rng.choice([-1.0, 1.0], 3000)
    >>> y = lfilter([0.0, 0.5], [1.0, -0.8], u) + 0.5 * rng.standard_normal(3000)
    >>> np.round(fit_arx(y, u, 1, 1).theta, 2), np.round(fit_iv(y, u, 1, 1).theta, 2)
    (array([-0.61,  0.5 ]), array([-0.8,  0.5]))
    """
    data = check_fit_data(y, u, na, nb, nk, start)
    n_iter = as_int(iterations, "iterations", 1)
    ya, ua, k0 = data.y, data.u, data.start
    ls = arx_least_squares(ya, ua, data.na, data.nb, data.nk, k0)
    theta, Phi = ls.theta, ls.regressor
    for _ in range(n_iter):
        theta, Z = _iv_step(data, theta, Phi)
    ZtPhi_inv = np.linalg.inv(Z.T @ Phi)
    inv_gram = ZtPhi_inv @ (Z.T @ Z) @ ZtPhi_inv.T
    eps = simulation_error(theta, ya, ua, data.na, data.nk, k0)
    return make_fit(data, np.asarray(theta, dtype=np.float64), eps, inv_gram, "iv")


def fit_model(
    y: ArrayLike,
    u: ArrayLike,
    na: int,
    nb: int,
    nk: int = 1,
    *,
    method: Literal["arx", "iv"] = "arx",
    start: int | None = None,
) -> ARXFit:
    """Fit by the named method: :func:`~baselines.identification.fit_arx` or IV.

    ``y, u, na, nb, nk`` and ``start`` (the first regression row) as for the fits.

    Raises
    ------
    ValueError
        If ``method`` is unknown, or the fit fails.
    """
    if method == "arx":
        return fit_arx(y, u, na, nb, nk, start=start)
    if method == "iv":
        return fit_iv(y, u, na, nb, nk, start=start)
    raise ValueError(f"method must be one of {METHODS}, got {method!r}")
