"""FPE and fit in percent, as MATLAB's System Identification Toolbox defines them."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from baselines.identification._validation import (
    as_int,
    as_positive_float,
    as_signal,
    same_length,
)

__all__ = ["fit_percent", "fpe"]


def fpe(V: float, d: int, N: int) -> float:
    r"""Akaike's final prediction error ``V (1 + d/N) / (1 - d/N)`` (output units^2).

    An estimate of the one-step prediction error variance on fresh data (Ljung,
    *System Identification*, 2nd ed., 1999, Sec. 16.4).

    Parameters
    ----------
    V : float
        Loss ``(1/N) sum eps(k)^2`` on the estimation data, > 0 (output units^2).
    d : int
        Number of estimated parameters, >= 0.
    N : int
        Number of prediction errors, > ``d``.

    Raises
    ------
    ValueError
        If ``V <= 0`` or not finite, ``d < 0`` or ``N <= d``.

    Examples
    --------
    >>> round(fpe(1.6575, 6, 300), 4)
    1.7252
    """
    V = as_positive_float(V, "V (loss)")
    d = as_int(d, "d (number of parameters)", 0)
    N = as_int(N, "N (number of samples)", 1)
    if N <= d:
        raise ValueError(f"N (number of samples) must exceed d + 0 = {d}, got N = {N}")
    return V * (1.0 + d / N) / (1.0 - d / N)


def fit_percent(y: ArrayLike, yhat: ArrayLike) -> float:
    r"""Normalised root-mean-square fit in percent (MATLAB's ``compare`` fit).

    Parameters
    ----------
    y : array_like, shape (N,)
        Measured output; must not be constant.
    yhat : array_like, shape (N,)
        Model output (simulated or predicted), same units as ``y``.

    Returns
    -------
    float
        ``100 (1 - ||y - yhat|| / ||y - mean(y)||)``: 100 for a perfect model, 0 for
        ``yhat = mean(y)``, negative for a model worse than the mean.

    Raises
    ------
    ValueError
        If the shapes differ, a value is not finite, or ``y`` is constant.

    Notes
    -----
    .. math:: \mathrm{fit} = 100 \left(1 - \frac{\lVert y - \hat y \rVert_2}
              {\lVert y - \bar y \rVert_2}\right)

    Examples
    --------
    >>> round(fit_percent([1.0, 2.0, 3.0, 4.0], [1.0, 2.0, 3.0, 5.0]), 4)
    55.2786
    """
    ya = as_signal(y, "y")
    yh = as_signal(yhat, "yhat")
    same_length(ya, yh, "y", "yhat")
    den = float(np.linalg.norm(ya - ya.mean()))
    if not den > 0.0:
        raise ValueError("y must not be constant: ||y - mean(y)|| = 0, fit undefined")
    return 100.0 * (1.0 - float(np.linalg.norm(ya - yh)) / den)
