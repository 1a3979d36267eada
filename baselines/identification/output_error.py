"""Output-error (OE) estimate and the choice between the ARX, IV and OE fits.

The OE model ``y = (B/A) u + v`` with ``v`` unmodelled is fitted by minimising the
simulation error ``sum (y - y_s)^2`` (nonlinear in ``A``), which does not weight
the noise by ``A`` as least squares on the equation error does: for a
measurement noise ``v`` on ``y`` it is the maximum-likelihood (white ``v``) or at
least a consistent (coloured ``v``, open loop) estimate [1]_. The criterion is
not convex and, on a near-integrating plant, dominated by the low-frequency drift
of the simulation: on the retired EHA-Physical-v0 it gave the best validation
simulation fit of the three methods but parameters that varied strongly from record
to record.

References
----------
.. [1] L. Ljung, *System Identification*, 2nd ed., 1999, Sec. 4.2 (OE model),
   8.3 and 10.2.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike
from scipy import optimize, signal

from baselines.identification._validation import (
    FloatArray,
    as_int,
    as_positive_float,
)
from baselines.identification.arx import (
    ARXFit,
    FitData,
    fit_arx,
    fit_on_data,
    make_fit,
)
from baselines.identification.instrumental import (
    fit_iv,
    simulation_error,
    stable_denominator,
)
from eha_gym.core.arx_fit import arx_regressor

__all__ = ["METHODS", "fit_model", "fit_oe", "simulation_error_jacobian"]

METHODS = ("arx", "iv", "oe")
"""Names accepted by :func:`fit_model`."""

# A diverging trial simulation (a pole pushed outside the unit circle) returns this
# residual instead of inf, so that least_squares rejects the step and shrinks it.
_DIVERGED = 1e6


def _starts(data: FitData, initial: ARXFit | None) -> list[FloatArray]:
    """Search starts: ``initial``, else the ARX and the IV estimate of ``data``.

    Unstable poles are reflected into the unit circle (a diverging simulation has
    no useful gradient).
    """
    if initial is None:
        args = (data.y, data.u, data.na, data.nb, data.nk)
        fits = [fit_arx(*args, start=data.start), fit_iv(*args, start=data.start)]
    else:
        if (initial.na, initial.nb, initial.nk) != (data.na, data.nb, data.nk):
            raise ValueError(
                f"initial must have na, nb, nk = {data.na}, {data.nb}, {data.nk}, "
                f"got {initial.na}, {initial.nb}, {initial.nk}"
            )
        fits = [initial]
    out = []
    for f in fits:
        A0 = stable_denominator(np.asarray(f.A, dtype=np.float64))
        out.append(np.concatenate((A0[1:], f.theta[data.na :])))
    return out


def simulation_error_jacobian(theta: FloatArray, data: FitData) -> FloatArray:
    r"""Jacobian of :func:`simulation_error` with respect to ``theta``.

    Parameters
    ----------
    theta : ndarray, shape (na + nb,)
        ``[a_1..a_na, b_1..b_nb]``.
    data : FitData
        Data, orders and first compared sample.

    Returns
    -------
    ndarray, shape (N - start, na + nb)
        ``-d y_s(k) / d theta``: the regressor of the simulated output (measured
        values before ``start``) filtered by ``1 / A`` from a zero state, since
        :math:`A(q) \, \partial y_s(k) / \partial\theta = \phi_s(k)` for
        ``k >= start`` and ``y_s`` does not depend on ``theta`` before.
    """
    eps = simulation_error(theta, data.y, data.u, data.na, data.nk, data.start)
    ys = np.concatenate((data.y[: data.start], data.y[data.start :] - eps))
    Phi_s = arx_regressor(ys, data.u, data.na, data.nb, data.nk, data.start)
    A = np.concatenate(([1.0], theta[: data.na]))
    return -np.asarray(signal.lfilter([1.0], A, Phi_s, axis=0), dtype=np.float64)


def _search(
    data: FitData, theta0: FloatArray, tolerance: float, max_evaluations: int
) -> Any:
    """``scipy.optimize.least_squares`` on the simulation error from ``theta0``."""

    def resid(theta: FloatArray) -> FloatArray:
        e = simulation_error(theta, data.y, data.u, data.na, data.nk, data.start)
        return e if np.all(np.isfinite(e)) else np.full(e.size, _DIVERGED)

    def jac(theta: FloatArray) -> FloatArray:
        J = simulation_error_jacobian(theta, data)
        return J if np.all(np.isfinite(J)) else np.zeros_like(J)

    sol = optimize.least_squares(
        resid,
        theta0,
        jac=jac,
        x_scale="jac",
        ftol=tolerance,
        xtol=tolerance,
        gtol=tolerance,
        max_nfev=max_evaluations,
    )
    if sol.status < 0:  # pragma: no cover - improper input, checked before
        raise ValueError(f"output-error search failed: {sol.message}")
    return sol


@fit_on_data
def fit_oe(
    data: FitData,
    *,
    initial: ARXFit | None = None,
    tolerance: float = 1e-12,
    max_evaluations: int = 2000,
) -> ARXFit:
    r"""Output-error estimate: nonlinear least squares on the simulation error.

    Parameters
    ----------
    y, u : array_like, shape (N_data,)
        Output and input, same length.
    na, nb, nk : int
        Orders and input delay (``na`` is the degree of the OE denominator F).
    start : int, optional
        First compared sample; default and minimum ``max(na, nb + nk - 1)``;
        ``y(0..start-1)`` serve as the simulation's initial conditions.
    initial : ARXFit, optional
        Start of the search, of the same orders; default: two searches, from the
        ARX and from the IV estimate on the same data, keeping the better optimum.
    tolerance : float, default 1e-12
        ``ftol``, ``xtol`` and ``gtol`` of ``scipy.optimize.least_squares``.
    max_evaluations : int, default 2000
        ``max_nfev`` of each search; a search that reaches it keeps its best point.

    Returns
    -------
    ARXFit
        ``method="oe"``; ``residuals`` are the simulation errors at the optimum,
        ``covariance`` the Gauss-Newton ``sigma^2 (J'J)^-1``.

    Raises
    ------
    ValueError
        As :func:`~baselines.identification.fit_arx`, or if ``initial`` has other
        orders, or the search fails.

    Notes
    -----
    .. math:: \hat\theta_{OE} = \arg\min_\theta \sum_{k \ge k_0}
              \bigl(y(k) - y_s(k, \theta)\bigr)^2

    by trust-region reflective least squares (analytic Jacobian
    :func:`simulation_error_jacobian`, ``x_scale="jac"``), each start with its
    unstable poles reflected into the unit circle. The criterion is not convex;
    the second start guards against a local minimum (with finite-difference
    Jacobians the two searches on the retired EHA-Physical-v0's order-3 data
    ended in minima of loss 5.38e-7 and 5.25e-7 m^2; with the analytic one both
    reached 2.00e-7).

    Examples
    --------
    >>> from scipy.signal import lfilter
    >>> u = np.random.default_rng(0).choice([-1.0, 1.0], 400)
    >>> y = lfilter([0.0, 1.0, 0.5], [1.0, -1.5, 0.7], u)
    >>> np.round(fit_oe(y, u, 2, 2).theta, 9)
    array([-1.5,  0.7,  1. ,  0.5])
    """
    tol = as_positive_float(tolerance, "tolerance")
    n_eval = as_int(max_evaluations, "max_evaluations", 1)
    sols = [_search(data, t0, tol, n_eval) for t0 in _starts(data, initial)]
    sol = min(sols, key=lambda r: float(r.cost))
    theta = np.asarray(sol.x, dtype=np.float64)
    J = np.asarray(sol.jac, dtype=np.float64)
    inv_gram = np.asarray(np.linalg.pinv(J.T @ J), dtype=np.float64)
    eps = simulation_error(theta, data.y, data.u, data.na, data.nk, data.start)
    return make_fit(data, theta, eps, inv_gram, "oe")


def fit_model(
    y: ArrayLike,
    u: ArrayLike,
    na: int,
    nb: int,
    nk: int = 1,
    *,
    method: Literal["arx", "iv", "oe"] = "arx",
    start: int | None = None,
) -> ARXFit:
    """Fit by the named method: :func:`fit_arx`, :func:`fit_iv` or :func:`fit_oe`.

    Parameters
    ----------
    y, u, na, nb, nk
        Data, orders and delay, as for the three fits.
    method : {"arx", "iv", "oe"}
        Estimator.
    start : int, optional
        First regression row.

    Returns
    -------
    ARXFit

    Raises
    ------
    ValueError
        If ``method`` is unknown, or the fit fails.
    """
    if method == "arx":
        return fit_arx(y, u, na, nb, nk, start=start)
    if method == "iv":
        return fit_iv(y, u, na, nb, nk, start=start)
    if method == "oe":
        return fit_oe(y, u, na, nb, nk, start=start)
    raise ValueError(f"method must be one of {METHODS}, got {method!r}")
