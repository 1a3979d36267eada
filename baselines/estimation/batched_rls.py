"""N recursive least-squares estimators in lock-step, vectorised over a batch axis.

The numbers of :class:`BatchedRecursiveLeastSquares` equal those of N separate
:class:`~baselines.estimation.rls.RecursiveLeastSquares` with the same settings
(the algorithm, its settings and its checks are that module's).
"""

from __future__ import annotations

from typing import Any, NoReturn

import numpy as np
from numpy.typing import ArrayLike, NDArray

from baselines.estimation.rls import (
    RLSSettings,
    _check_covariance,
    _check_forgetting,
    _check_positive,
    _check_theta,
    _Estimator,
    _general_update,
)

__all__ = ["BatchedRecursiveLeastSquares"]


class BatchedRecursiveLeastSquares(_Estimator):
    r"""N independent recursive least-squares estimators, vectorised.

    Row n of every array is one estimator; the numbers equal those of N separate
    `RecursiveLeastSquares` with the same settings (to rounding, ~1e-15 relative).

    Parameters
    ----------
    theta0 : array_like, shape (p,)
        Initial estimate of every row.
    covariance : float or array_like, shape (p, p)
        Initial covariance P0 of every row (scalar c: ``c I``).
    forgetting : float, default 1.0
        Forgetting factor in (0, 1].
    n_envs : int
        Number of estimators N.
    max_trace : float, optional
        As for `RecursiveLeastSquares` (default ``trace(P0)``).
    **settings
        ``windup_guard``, ``error_clip``: as for `RecursiveLeastSquares`
        (:meth:`RLSSettings.from_args`).

    Raises
    ------
    ValueError
        On inconsistent shapes or any invalid value (see `RecursiveLeastSquares`).

    Notes
    -----
    Same equations as `RecursiveLeastSquares` (Eqs. 8-10 and the guards), applied row by
    row with ``einsum``/broadcasting. A step costs a few (N, p, p) array operations.

    Examples
    --------
    >>> import numpy as np
    >>> rls = BatchedRecursiveLeastSquares(np.zeros(2), 100.0, 0.99, n_envs=3)
    >>> eps = rls.update(np.ones((3, 2)), np.array([1.0, 2.0, 3.0]))
    >>> eps
    array([1., 2., 3.])
    >>> rls.reset(mask=np.array([True, False, False]))
    >>> float(rls.covariance[0, 0, 0])
    100.0
    """

    def __init__(
        self,
        theta0: ArrayLike,
        covariance: float | ArrayLike,
        forgetting: float = 1.0,
        *,
        n_envs: int,
        max_trace: float | None = None,
        **settings: Any,
    ) -> None:
        theta = _check_theta(theta0)
        N, p = int(n_envs), theta.size
        if N < 1:
            raise ValueError(f"n_envs must be >= 1, got {N}")
        self._N, self._p = N, p
        self._theta = np.tile(theta, (N, 1))
        self._P0 = self._broadcast_covariance(covariance)
        self._lambda = np.full(N, _check_forgetting(forgetting))
        self.settings = RLSSettings.from_args(**settings)
        if max_trace is None:
            self._max_trace = np.trace(self._P0, axis1=1, axis2=2)
        else:
            self._max_trace = np.full(N, _check_positive(max_trace, "max_trace"))
        self._P = self._P0.copy()
        self._n_updates = 0

    # ------------------------------------------------------------------ properties
    @property
    def n_envs(self) -> int:
        """Number of estimators N."""
        return self._N

    # --------------------------------------------------------------------- methods
    def update(self, phi: ArrayLike, y: ArrayLike) -> NDArray[np.float64]:
        """Process one sample per row and return the a-priori prediction errors.

        Parameters
        ----------
        phi : array_like, shape (N, p)
            Regressors.
        y : array_like, shape (N,)
            Measurements.

        Returns
        -------
        ndarray, shape (N,)
            ``eps[n] = y[n] - phi[n]' theta[n]`` before the update (Eq. 8).

        Raises
        ------
        ValueError
            If a shape is wrong, any entry of `phi` or `y` is not finite, or
            ``phi' P phi < 0`` in a row (a wound-up covariance). The state is
            unchanged then.
        """
        phi = self._check_phi(phi)
        y = np.asarray(y, dtype=np.float64)
        if y.shape != (self._N,):
            raise ValueError(f"y must have shape ({self._N},), got shape {y.shape}")
        theta, P = self._theta, self._P
        eps = y - np.einsum("ni,ni->n", phi, theta)
        if not np.all(np.isfinite(eps)):
            self._raise_non_finite(phi, y)
        Pphi = np.matmul(P, phi[:, :, None])[:, :, 0]
        xi = np.einsum("ni,ni->n", phi, Pphi)
        if not np.all(xi >= 0.0):
            bad = np.flatnonzero(~(xi >= 0.0))
            raise ValueError(
                f"phi' P phi < 0 in rows {bad.tolist()}: the covariance is no longer "
                "positive definite in floating point (covariance windup): use a "
                "windup guard or reset the covariance"
            )
        self._n_updates += 1
        self._P = _general_update(
            self.settings, theta, P, self._lambda, self._max_trace, eps, Pphi, xi
        )
        return eps

    def reset(
        self,
        mask: ArrayLike | None = None,
        theta: ArrayLike | None = None,
        covariance: float | ArrayLike | None = None,
    ) -> None:
        """Covariance resetting of selected rows.

        Parameters
        ----------
        mask : array_like of bool, shape (N,), optional
            Rows to reset; default all.
        theta : array_like, shape (p,), optional
            New estimate; default keep.
        covariance : float or array_like, shape (p, p), optional
            Covariance to restart from; default P0.

        Raises
        ------
        ValueError
            If `mask` is not a boolean (N,) array or another argument is invalid
            (nothing is changed then).
        """
        N, p = self._N, self._p
        if mask is None:
            sel = np.ones(N, dtype=bool)
        else:
            sel = np.asarray(mask)
            if sel.dtype != np.bool_ or sel.shape != (N,):
                raise ValueError(
                    f"mask must be a boolean array of shape ({N},), got dtype "
                    f"{sel.dtype} and shape {sel.shape}"
                )
        new_theta = None if theta is None else _check_theta(theta, "theta")
        if new_theta is not None and new_theta.shape != (p,):
            raise ValueError(f"theta must have shape ({p},), got {new_theta.shape}")
        new_P = (
            self._P0 if covariance is None else self._broadcast_covariance(covariance)
        )
        if new_theta is not None:
            self._theta[sel] = new_theta
        self._P[sel] = new_P[sel]

    # ------------------------------------------------------------------- internals
    def _check_phi(self, phi: ArrayLike) -> NDArray[np.float64]:
        phi_arr = np.asarray(phi, dtype=np.float64)
        if phi_arr.shape != (self._N, self._p):
            raise ValueError(
                f"phi must have shape ({self._N}, {self._p}), got shape {phi_arr.shape}"
            )
        return phi_arr

    @staticmethod
    def _raise_non_finite(phi: NDArray[np.float64], y: NDArray[np.float64]) -> NoReturn:
        bad_phi = np.flatnonzero(~np.all(np.isfinite(phi), axis=1))
        if bad_phi.size:
            raise ValueError(
                f"phi must be finite; rows {bad_phi.tolist()} are not: {phi[bad_phi]}"
            )
        bad_y = np.flatnonzero(~np.isfinite(y))
        if bad_y.size:
            raise ValueError(
                f"y must be finite; rows {bad_y.tolist()} are not: {y[bad_y]}"
            )
        raise ValueError(
            "prediction error is not finite (overflow: scale the signals to O(1))"
        )

    def _broadcast_covariance(
        self, covariance: float | ArrayLike
    ) -> NDArray[np.float64]:
        """A valid covariance (scalar or (p, p)) for every row, shape (N, p, p)."""
        N, p = self._N, self._p
        return np.broadcast_to(_check_covariance(covariance, p), (N, p, p)).copy()
