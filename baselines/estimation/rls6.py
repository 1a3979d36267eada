"""The p = 6 kernels of recursive least squares, and the estimators that step them.

:func:`rls_step6` is one update of the plain algorithm (with or without the trace
guard and the robust clip) for six parameters, written once for floats (P's upper
triangle, :data:`UPPER6`) and for (n,) arrays of n estimators in lock-step. The
self-tuning controllers step their estimator with it: :class:`_ControllerRLS` (one)
and :class:`_BatchedControllerRLS` (N rows), whose state lives in the kernel's
floats or columns between steps (:class:`DeferredStateMixin`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines.estimation.rls import clip_normalised_error

__all__ = ["UPPER6", "DeferredStateMixin", "rls_step6"]

_F64 = NDArray[np.float64]
_Bool = NDArray[np.bool_]

# --------------------------------------------------------------------------------------
# The unrolled p = 6 step: one kernel for floats (a single estimator) and for arrays of
# shape (n,) (n estimators in lock-step, "columns"), as ``arx_output`` in
# eha_gym.core.dynamics. Every name below is a float or an (n,) array.
# --------------------------------------------------------------------------------------

#: Position of ``P[i, j]`` (i <= j) in the 21-entry upper triangle, row by row.
UPPER6: tuple[tuple[int, int], ...] = tuple(
    (i, j) for i in range(6) for j in range(i, 6)
)


def rls_step6(
    P: Sequence[Any],
    th: Sequence[Any],
    phi: Sequence[Any],
    y: Any,
    lam: Any,
    max_trace: Any,
    error_clip: float | None = None,
) -> tuple[Any, Any, list[Any] | None, list[Any] | None, Any]:
    """One RLS step (Eqs. 8-10, robust clip, "trace" guard) for p = 6.

    The operations of :meth:`RecursiveLeastSquares.update` on the 21 floats of P's
    upper triangle (:data:`UPPER6`), or on (n,) arrays of n estimators in lock-step.
    Unrolled: on floats six-element numpy calls cost more than the arithmetic.

    Parameters
    ----------
    P, th, phi : sequences of 21, 6, 6
        Covariance (upper triangle, row by row), estimate, regressor.
    y, lam, max_trace : float or ndarray
        Measurement, forgetting factor, bound of the "trace" guard (inf: none).
    error_clip : float, optional
        Clip of the normalised error (None: off).

    Returns
    -------
    eps, xi, theta, P, trace
        Eq. 8's error, ``phi' P phi`` (P before), the new estimate (6) and
        covariance (21; both None where ``xi >= 0`` fails: a wound-up P, the caller
        raises, as for a non-finite eps) and ``trace(P)`` after the update.
    """
    p0, p1, p2, p3, p4, p5 = phi
    t0, t1, t2, t3, t4, t5 = th
    (
        P00, P01, P02, P03, P04, P05,
        P11, P12, P13, P14, P15,
        P22, P23, P24, P25,
        P33, P34, P35,
        P44, P45,
        P55,
    ) = P  # fmt: skip
    eps = y - (p0 * t0 + p1 * t1 + p2 * t2 + p3 * t3 + p4 * t4 + p5 * t5)
    q0 = P00 * p0 + P01 * p1 + P02 * p2 + P03 * p3 + P04 * p4 + P05 * p5
    q1 = P01 * p0 + P11 * p1 + P12 * p2 + P13 * p3 + P14 * p4 + P15 * p5
    q2 = P02 * p0 + P12 * p1 + P22 * p2 + P23 * p3 + P24 * p4 + P25 * p5
    q3 = P03 * p0 + P13 * p1 + P23 * p2 + P33 * p3 + P34 * p4 + P35 * p5
    q4 = P04 * p0 + P14 * p1 + P24 * p2 + P34 * p3 + P44 * p4 + P45 * p5
    q5 = P05 * p0 + P15 * p1 + P25 * p2 + P35 * p3 + P45 * p4 + P55 * p5
    xi = p0 * q0 + p1 * q1 + p2 * q2 + p3 * q3 + p4 * q4 + p5 * q5
    arrays = isinstance(xi, np.ndarray)
    if not (xi >= 0.0).all() if arrays else not xi >= 0.0:  # NaN included
        return eps, xi, None, None, math.nan
    e_used = eps if error_clip is None else clip_normalised_error(eps, xi, error_clip)
    den = lam + xi
    c = e_used / den  # Eq. 10 with K = P(k) phi
    th_new = [
        t0 + q0 * c,
        t1 + q1 * c,
        t2 + q2 * c,
        t3 + q3 * c,
        t4 + q4 * c,
        t5 + q5 * c,
    ]
    sd = np.sqrt(den) if arrays else math.sqrt(den)
    g0, g1, g2, g3, g4, g5 = q0 / sd, q1 / sd, q2 / sd, q3 / sd, q4 / sd, q5 / sd
    il = 1.0 / lam
    P_new = [  # Eq. 9: (P - g g') / lambda
        (P00 - g0 * g0) * il, (P01 - g0 * g1) * il, (P02 - g0 * g2) * il,
        (P03 - g0 * g3) * il, (P04 - g0 * g4) * il, (P05 - g0 * g5) * il,
        (P11 - g1 * g1) * il, (P12 - g1 * g2) * il, (P13 - g1 * g3) * il,
        (P14 - g1 * g4) * il, (P15 - g1 * g5) * il,
        (P22 - g2 * g2) * il, (P23 - g2 * g3) * il, (P24 - g2 * g4) * il,
        (P25 - g2 * g5) * il,
        (P33 - g3 * g3) * il, (P34 - g3 * g4) * il, (P35 - g3 * g5) * il,
        (P44 - g4 * g4) * il, (P45 - g4 * g5) * il,
        (P55 - g5 * g5) * il,
    ]  # fmt: skip
    P_new, tr = _trace_guard6(P_new, max_trace)
    return eps, xi, th_new, P_new, tr


def _trace_guard6(P: list[Any], max_trace: Any) -> tuple[list[Any], Any]:
    """The "trace" guard on P's upper triangle: scale, never clip; ``(P, trace)``."""
    tr = P[0] + P[6] + P[11] + P[15] + P[18] + P[20]
    if isinstance(tr, np.ndarray):  # by 1 where within the bound
        over = tr > max_trace
        if not over.any():
            return P, tr
        s = np.where(over, max_trace / np.where(over, tr, 1.0), 1.0)
    elif tr > max_trace:
        s = max_trace / tr
    else:
        return P, tr
    P = [v * s for v in P]
    return P, P[0] + P[6] + P[11] + P[15] + P[18] + P[20]


#: Upper triangle of a 6x6 matrix, row by row (UPPER6), and its mirror image.
_IU6 = (np.array([i for i, _ in UPPER6]), np.array([j for _, j in UPPER6]))
_IL6 = (_IU6[1], _IU6[0])


class DeferredStateMixin:
    """For estimators whose state may run ahead of their arrays (a kernel's copy).

    Mixed in before an estimator class: ``_flush()`` (the subclass's) writes the
    kernel's state back before any inherited property or method reads or changes
    the arrays, so the object behaves as the plain estimator.
    """

    def _flush(self) -> None:  # pragma: no cover - provided by the subclass
        raise NotImplementedError

    @property
    def theta(self) -> _F64:
        """Current estimate(s) (a copy)."""
        self._flush()
        return super().theta  # type: ignore[misc]

    @property
    def covariance(self) -> _F64:
        """Current covariance(s) (a copy)."""
        self._flush()
        return super().covariance  # type: ignore[misc]

    def update(self, *args: Any, **kwargs: Any) -> Any:
        """Process one sample (see the estimator's ``update``)."""
        self._flush()
        return super().update(*args, **kwargs)  # type: ignore[misc]

    def reset(self, *args: Any, **kwargs: Any) -> None:
        """Covariance resetting (see the estimator's ``reset``)."""
        self._flush()
        super().reset(*args, **kwargs)  # type: ignore[misc]
