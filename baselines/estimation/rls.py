"""Recursive least squares with forgetting, windup guards and covariance resetting.

`RecursiveLeastSquares` estimates the parameters of a linear-in-the-parameters model
``y(k) = phi(k)' theta + e(k)`` one sample at a time (Eqs. 8-10 of the paper).
:class:`~baselines.estimation.batched_rls.BatchedRecursiveLeastSquares` runs N
independent estimators in lock-step with the same numbers as N separate estimators.

Both are plain numpy, with no framework imports.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NoReturn

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "clip_normalised_error",
    "RLSSettings",
    "WINDUP_GUARDS",
    "RecursiveLeastSquares",
]


#: The accepted names of windup guards.
WINDUP_GUARDS: tuple[str, ...] = ("none", "trace")

_SYMMETRY_RTOL = 1e-10
_F64 = NDArray[np.float64]


# --------------------------------------------------------------------------------------
# Validation helpers (shared by the single and batched estimators)
# --------------------------------------------------------------------------------------


def _parse_guard(windup_guard: str) -> bool:
    """Whether the "trace" guard is on, for a guard name."""
    if windup_guard not in WINDUP_GUARDS:
        raise ValueError(
            f"windup_guard must be one of {WINDUP_GUARDS}, got {windup_guard!r}"
        )
    return windup_guard == "trace"


def _check_forgetting(value: float, name: str = "forgetting") -> float:
    lam = float(value)
    if not (math.isfinite(lam) and 0.0 < lam <= 1.0):
        raise ValueError(f"{name} must be in (0, 1], got {value!r}")
    return lam


def _check_theta(theta: ArrayLike, name: str = "theta0") -> NDArray[np.float64]:
    arr = np.array(theta, dtype=np.float64)
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"{name} must be a non-empty 1-D array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr}")
    return arr


def _check_covariance(
    covariance: float | ArrayLike, p: int, name: str = "covariance"
) -> NDArray[np.float64]:
    """Validate a covariance: scalar c > 0 (P = c I) or a (p, p) SPD matrix."""
    arr = np.array(covariance, dtype=np.float64)
    if arr.ndim == 0:
        c = float(arr)
        if not (math.isfinite(c) and c > 0.0):
            raise ValueError(f"{name} must be a positive finite scalar, got {c!r}")
        return c * np.eye(p)
    if arr.shape != (p, p):
        raise ValueError(
            f"{name} must be a scalar or a ({p}, {p}) matrix, got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr}")
    scale = float(np.max(np.abs(arr)))
    if np.max(np.abs(arr - arr.T)) > _SYMMETRY_RTOL * scale:
        raise ValueError(f"{name} must be symmetric, got {arr}")
    arr = 0.5 * (arr + arr.T)
    try:
        np.linalg.cholesky(arr)
    except np.linalg.LinAlgError as e:
        eig = np.linalg.eigvalsh(arr)
        raise ValueError(
            f"{name} must be positive definite, got smallest eigenvalue {eig[0]:.6g}"
        ) from e
    return arr


def _check_positive(value: float, name: str) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return v


def clip_normalised_error(eps: Any, xi: Any, clip: float) -> Any:
    """The robust update's error: ``eps / s`` clipped at ``+-clip``, times ``s``.

    ``s = sqrt(1 + xi)``; floats or arrays of one shape (``xi = phi' P phi >= 0``).
    """
    if isinstance(eps, np.ndarray):
        s1 = np.sqrt(1.0 + xi)
        return np.minimum(np.maximum(eps / s1, -clip), clip) * s1
    s1 = math.sqrt(1.0 + xi)
    return min(max(eps / s1, -clip), clip) * s1


@dataclass(frozen=True)
class RLSSettings:
    """The configuration of an estimator, shared by the single and batched ones.

    Built by :meth:`from_args` from the constructor arguments of
    :class:`RecursiveLeastSquares` (validated there, with the same messages).

    Attributes
    ----------
    trace : bool
        Whether the "trace" windup guard is on.
    error_clip : float or None
        Clip of the normalised error (None: off).
    """

    trace: bool
    error_clip: float | None

    @classmethod
    def from_args(
        cls, windup_guard: str = "trace", error_clip: float | None = None
    ) -> RLSSettings:
        """Validate the constructor arguments (ValueError naming the bad value)."""
        return cls(
            _parse_guard(windup_guard),
            None if error_clip is None else _check_positive(error_clip, "error_clip"),
        )


def _general_update(
    s: RLSSettings,
    theta: _F64,
    P: _F64,
    lam: _F64,
    max_trace: _F64,
    eps: _F64,
    Pphi: _F64,
    xi: _F64,
) -> _F64:
    """Eqs. 9-10 with the guards for N rows, after Eq. 8 (``eps``, ``P phi``, ``xi``).

    The one implementation of the update behind both estimators (the single one is
    its N = 1 case). ``theta`` (N, p) is updated in place; returns the new P.
    """
    e_used = (
        eps if s.error_clip is None else clip_normalised_error(eps, xi, s.error_clip)
    )
    den = lam + xi
    theta += Pphi * (e_used / den)[:, None]  # Eq. 10 with K = P(k) phi
    # Eq. 9. g g' is exactly symmetric (g_i g_j == g_j g_i in IEEE arithmetic),
    # so P stays exactly symmetric without a symmetrisation pass.
    g = Pphi / np.sqrt(den)[:, None]
    P = P - g[:, :, None] * g[:, None, :]
    P *= (1.0 / lam)[:, None, None]
    if s.trace:  # the "trace" guard: scale, never clip
        tr = np.trace(P, axis1=1, axis2=2)
        over = tr > max_trace
        if over.any():
            scale = np.where(over, max_trace / np.where(over, tr, 1.0), 1.0)
            P *= scale[:, None, None]
    return P


class _Estimator:
    """The read-only state both estimators expose (single: no leading N axis).

    Subclasses set ``_theta`` (p,) or (N, p), ``_P`` (p, p) or (N, p, p),
    ``_lambda`` and ``_max_trace`` (float or (N,)), ``_n_updates``.
    """

    _theta: NDArray[np.float64]
    _P: NDArray[np.float64]
    _lambda: Any
    _max_trace: Any
    _n_updates: int

    @property
    def theta(self) -> NDArray[np.float64]:
        """Current estimate(s), shape (p,) or (N, p) (a copy)."""
        return self._theta.copy()

    @property
    def covariance(self) -> NDArray[np.float64]:
        """Current covariance(s) P, shape (p, p) or (N, p, p) (a copy)."""
        return self._P.copy()

    @property
    def forgetting(self) -> Any:
        """Forgetting factor(s) lambda: float or (N,) copy."""
        lam = self._lambda
        return lam.copy() if isinstance(lam, np.ndarray) else lam

    @property
    def max_trace(self) -> Any:
        """Bound(s) on ``trace(P)`` of the "trace" guard: float or (N,) copy."""
        mt = self._max_trace
        return mt.copy() if isinstance(mt, np.ndarray) else mt

    @property
    def n_updates(self) -> int:
        """Number of `update` calls since construction (including skipped samples)."""
        return self._n_updates


class RecursiveLeastSquares(_Estimator):
    r"""Recursive least squares with exponential forgetting and windup guards.

    Estimates ``theta`` in ``y(k) = phi(k)' theta + e(k)`` one sample at a time. For
    the project's ARX models ``theta = [a1, a2, a3, b1, b2, b3]`` and
    ``phi(k) = [-y(k-1), -y(k-2), -y(k-3), u(k-1), u(k-2), u(k-3)]``.

    Parameters
    ----------
    theta0 : array_like, shape (p,)
        Initial estimate (for the paper: the offline model H), in the units of the
        model's parameters.
    covariance : float or array_like, shape (p, p)
        Initial covariance P0: a scalar ``c > 0`` means ``P0 = c I``; a matrix must be
        symmetric positive definite. Units: parameter units squared per unit of ``y``
        squared (P is the inverse information matrix, unscaled by the noise variance).
        Also the value `reset` restores.
    forgetting : float, default 1.0
        Forgetting factor lambda in (0, 1]. 1 means no forgetting (ordinary recursive
        least squares); the memory is about ``1 / (1 - lambda)`` samples.
    windup_guard : {"trace", "none"}, default "trace"
        Protection against covariance windup (see Notes).
    max_trace : float, optional
        Upper bound on ``trace(P)`` for the "trace" guard. Default ``trace(P0)``: P
        never becomes more uncertain than right after a reset. Fixed at construction
        (``reset`` with another covariance does not change it).
    error_clip : float, optional (off)
        Robust update: clip the normalised error at ``+-error_clip`` (units of ``y``)
        before it enters the parameter update, so that one outlier moves theta by a
        bounded amount. The returned prediction error is never clipped.

    Raises
    ------
    ValueError
        If an argument is out of range: non-finite or empty `theta0`, a covariance that
        is not a positive scalar or a symmetric positive definite (p, p) matrix, a
        forgetting factor outside (0, 1], an unknown guard, a non-positive clip...

    Notes
    -----
    One call of `update` with regressor ``phi``, measurement ``y``, current ``lambda``
    and ``xi = phi' P phi`` does

    .. math::

        \varepsilon &= y - \varphi^T \hat\theta                          &(8)\\
        P &\leftarrow \frac{1}{\lambda}\left(P - \frac{P\varphi\,(P\varphi)^T}
             {\lambda + \varphi^T P \varphi}\right)                      &(9)\\
        \hat\theta &\leftarrow \hat\theta + \frac{P_{old}\varphi}
             {\lambda + \varphi^T P_{old} \varphi}\,\varepsilon           &(10)

    (Eq. 10 written with the gain ``K = P(k) phi = P(k-1) phi / (lambda + xi)``). The
    rank-one term is built as ``g g'`` with ``g = P phi / sqrt(lambda + xi)``; since
    ``g_i g_j == g_j g_i`` exactly in IEEE arithmetic, P (symmetrised once at
    construction) stays bitwise symmetric. Everything is float64.

    With ``lambda < 1`` and a regressor that stops exciting some direction, P grows as
    ``lambda^-t`` there (windup). Guards:

    * "none": the plain algorithm above.
    * "trace" (default): after the covariance step, if ``trace(P) > max_trace``, scale P
      by ``max_trace / trace(P)`` (which keeps P positive definite).

    Covariance resetting (the paper's response to a plant change) is `reset`: P back
    to P0, theta kept. A detector from
    :mod:`baselines.estimation.change_detection` decides when.

    References
    ----------
    .. [1] K. J. Astrom and B. Wittenmark, *Adaptive Control*, 2nd ed., Addison-Wesley,
       1995, ch. 2 and sec. 11.2 (estimator windup, covariance resetting).
    .. [2] L. Ljung, *System Identification: Theory for the User*, 2nd ed., Prentice
       Hall, 1999, ch. 11 (recursive least squares).
    .. [3] R. Ghazali et al., "Self-tuning control of an electro-hydraulic actuator
       system", 2011, Eqs. 8-10.

    Examples
    --------
    >>> import numpy as np
    >>> rls = RecursiveLeastSquares(np.zeros(2), 1000.0, forgetting=0.98)
    >>> rng = np.random.default_rng(0)
    >>> for _ in range(200):
    ...     phi = rng.standard_normal(2)
    ...     eps = rls.update(phi, phi @ [0.5, -2.0])
    >>> np.round(rls.theta, 4)
    array([ 0.5, -2. ])
    >>> rls.reset()  # covariance resetting: P back to P0, theta kept
    >>> float(np.trace(rls.covariance))
    2000.0
    """

    def __init__(
        self,
        theta0: ArrayLike,
        covariance: float | ArrayLike,
        forgetting: float = 1.0,
        *,
        max_trace: float | None = None,
        **settings: Any,
    ) -> None:
        self._theta = _check_theta(theta0)
        p = self._theta.size
        self._P0 = _check_covariance(covariance, p)
        self._lambda = _check_forgetting(forgetting)
        self.settings = RLSSettings.from_args(**settings)
        self._max_trace = (
            float(np.trace(self._P0))
            if max_trace is None
            else _check_positive(max_trace, "max_trace")
        )
        self._P = self._P0.copy()
        self._shape = (p,)
        self._n_updates = 0

    def update(self, phi: ArrayLike, y: float) -> float:
        """Process one sample and return the a-priori prediction error.

        Parameters
        ----------
        phi : array_like, shape (p,)
            Regressor ``phi(k)``.
        y : float
            Measurement ``y(k)``.

        Returns
        -------
        float
            ``eps = y - phi' theta`` with theta before the update (Eq. 8), units of y.

        Raises
        ------
        ValueError
            If `phi` has the wrong shape, or `phi` or `y` is not finite, or
            ``phi' P phi < 0`` (P has lost positive definiteness in floating point,
            which only a wound-up covariance does: possible with
            ``windup_guard="none"``). The estimator's state is unchanged then.
        """
        phi = np.asarray(phi, dtype=np.float64)
        if phi.shape != self._shape:
            raise ValueError(
                f"phi must have shape {self._shape}, got shape {phi.shape}"
            )
        y = float(y)
        theta = self._theta
        P = self._P
        # One scalar test covers phi and y: any inf/nan in phi makes phi' theta
        # non-finite (theta is finite), so the common path costs a single isfinite.
        eps = y - float(phi @ theta)
        if not math.isfinite(eps):
            self._raise_non_finite(phi, y)
        Pphi = P @ phi
        xi = float(phi @ Pphi)
        if not xi >= 0.0:
            self._raise_not_pd(xi)
        self._n_updates += 1

        P[:] = _general_update(
            self.settings,
            theta[None],
            P[None],
            np.array([self._lambda]),
            np.array([self._max_trace]),
            np.array([eps]),
            Pphi[None],
            np.array([xi]),
        )[0]
        return eps

    def reset(
        self,
        theta: ArrayLike | None = None,
        covariance: float | ArrayLike | None = None,
    ) -> None:
        """Covariance resetting: restore P, optionally set theta.

        Parameters
        ----------
        theta : array_like, shape (p,), optional
            New estimate; by default the current estimate is kept (the paper resets
            only P).
        covariance : float or array_like, shape (p, p), optional
            Covariance to restart from (validated like the constructor's); default P0.
            It does not replace P0 for later resets.

        Raises
        ------
        ValueError
            If an argument is invalid (nothing is changed then).
        """
        p = self._theta.size
        new_theta = None if theta is None else _check_theta(theta, "theta")
        if new_theta is not None and new_theta.shape != (p,):
            raise ValueError(f"theta must have shape ({p},), got {new_theta.shape}")
        new_P = self._P0 if covariance is None else _check_covariance(covariance, p)
        if new_theta is not None:
            self._theta[:] = new_theta
        self._P[:] = new_P

    @staticmethod
    def _raise_non_finite(phi: NDArray[np.float64], y: float) -> NoReturn:
        if not np.all(np.isfinite(phi)):
            raise ValueError(f"phi must be finite, got {phi}")
        if not math.isfinite(y):
            raise ValueError(f"y must be finite, got {y!r}")
        raise ValueError(
            f"prediction error is not finite for phi={phi}, y={y!r} (overflow: scale "
            "the signals to O(1))"
        )

    def _raise_not_pd(self, xi: float) -> NoReturn:
        raise ValueError(
            f"phi' P phi = {xi:.6g} < 0: the covariance is no longer positive "
            f"definite in floating point (trace(P) = {float(self._P.trace()):.3g}); "
            "this is covariance windup: use a windup guard or reset the covariance"
        )
