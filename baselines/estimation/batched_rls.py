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
    DEFAULT_TRACE_MULTIPLE,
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
    theta0 : array_like, shape (N, p) or (p,)
        Initial estimates. A 1-D `theta0` is broadcast to `n_envs` rows.
    covariance : float or array_like, shape (p, p) or (N, p, p)
        Initial covariance(s) P0 (scalar c: ``c I``), each symmetric positive definite.
    forgetting : float or array_like, shape (N,), default 1.0
        Initial forgetting factor(s) in (0, 1].
    n_envs : int, optional
        Number of estimators; required when `theta0` is 1-D, checked otherwise.
    max_trace : float, optional
        As for `RecursiveLeastSquares`; with None each row's bound is
        ``DEFAULT_TRACE_MULTIPLE * trace(P0[n])``.
    **settings
        ``windup_guard``, ``dead_zone``, ``error_clip``: as for `RecursiveLeastSquares`
        (:meth:`RLSSettings.from_args`), shared by all rows.

    Raises
    ------
    ValueError
        On inconsistent shapes or any invalid value (see `RecursiveLeastSquares`).

    Notes
    -----
    Same equations as `RecursiveLeastSquares` (Eqs. 8-10 and the guards), applied row by
    row with ``einsum``/broadcasting and boolean masks for the rows the dead zone
    skips. A step costs a few (N, p, p) array operations.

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
        forgetting: float | ArrayLike = 1.0,
        *,
        n_envs: int | None = None,
        max_trace: float | None = None,
        **settings: Any,
    ) -> None:
        theta = np.array(theta0, dtype=np.float64)
        if theta.ndim == 1:
            if n_envs is None:
                raise ValueError("n_envs must be given when theta0 is 1-D")
            theta = np.broadcast_to(_check_theta(theta), (int(n_envs), theta.size))
        elif theta.ndim != 2 or theta.size == 0:
            raise ValueError(
                f"theta0 must have shape (N, p) or (p,), got shape {theta.shape}"
            )
        N, p = theta.shape
        if n_envs is not None and int(n_envs) != N:
            raise ValueError(f"n_envs={n_envs!r} does not match theta0 rows {N}")
        if N < 1:
            raise ValueError(f"n_envs must be >= 1, got {N}")
        if not np.all(np.isfinite(theta)):
            raise ValueError(f"theta0 must be finite, got {theta}")
        self._N, self._p = N, p
        self._theta = np.array(theta, dtype=np.float64)
        self._P0 = self._check_batch_covariance(covariance, "covariance")
        self._lambda = self._check_batch_forgetting(forgetting, "forgetting")
        self.settings = RLSSettings.from_args(**settings)
        if max_trace is None:
            self._max_trace = DEFAULT_TRACE_MULTIPLE * np.trace(
                self._P0, axis1=1, axis2=2
            )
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
        theta : array_like, shape (p,) or (N, p), optional
            New estimates (rows outside `mask` are ignored); default keep.
        covariance : float or array_like, shape (p, p) or (N, p, p), optional
            Covariance to restart from; default each row's P0.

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
        new_theta = None
        if theta is not None:
            t = np.array(theta, dtype=np.float64)
            if t.shape not in ((p,), (N, p)):
                raise ValueError(
                    f"theta must have shape ({p},) or ({N}, {p}), got shape {t.shape}"
                )
            if not np.all(np.isfinite(t)):
                raise ValueError(f"theta must be finite, got {t}")
            new_theta = np.broadcast_to(t, (N, p))
        new_P = (
            self._P0
            if covariance is None
            else self._check_batch_covariance(covariance, "covariance")
        )
        if new_theta is not None:
            self._theta[sel] = new_theta[sel]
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

    def _check_batch_covariance(
        self, covariance: float | ArrayLike, name: str
    ) -> NDArray[np.float64]:
        N, p = self._N, self._p
        arr = np.array(covariance, dtype=np.float64)
        if arr.ndim == 3:
            if arr.shape != (N, p, p):
                raise ValueError(
                    f"{name} must be a scalar, ({p}, {p}) or ({N}, {p}, {p}), got "
                    f"shape {arr.shape}"
                )
            return np.stack(
                [_check_covariance(arr[n], p, f"{name}[{n}]") for n in range(N)]
            )
        return np.broadcast_to(_check_covariance(arr, p, name), (N, p, p)).copy()

    def _check_batch_forgetting(
        self, forgetting: float | ArrayLike, name: str
    ) -> NDArray[np.float64]:
        arr = np.array(forgetting, dtype=np.float64)
        if arr.ndim == 0:
            return np.full(self._N, _check_forgetting(float(arr), name))
        if arr.shape != (self._N,):
            raise ValueError(
                f"{name} must be a scalar or shape ({self._N},), got shape {arr.shape}"
            )
        for n, v in enumerate(arr):
            _check_forgetting(float(v), f"{name}[{n}]")
        return arr
