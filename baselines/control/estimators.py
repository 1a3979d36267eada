"""The estimator and the detector of the self-tuning controllers, as they drive them.

- :class:`_ControllerRLS`, :class:`_BatchedControllerRLS`: recursive least squares
  stepped with the p = 6 kernels of :mod:`baselines.estimation.rls6` (one estimator,
  or N rows), returning what the controller needs next;
- :class:`_History`: the per-sample records of an episode.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines.estimation.batched_rls import BatchedRecursiveLeastSquares
from baselines.estimation.change_detection import CusumDetector, InnovationDetector
from baselines.estimation.reidentify import replay6
from baselines.estimation.rls import RecursiveLeastSquares
from baselines.estimation.rls6 import _IL6, _IU6, DeferredStateMixin, rls_step6
from baselines.estimation.robust_detection import RobustCusumDetector

__all__: list[str] = []

_F64 = NDArray[np.float64]
_Bool = NDArray[np.bool_]


class _History:
    """Per-sample records of a self-tuning episode.

    Attributes
    ----------
    theta : list of ndarray, shape (6,)
        The estimate after each sample, physical units (converted when read).
    eps : list of float
        A-priori prediction error [m] (0 where no update was made).
    trace : list of float
        ``trace(P)`` after each sample (scaled units).
    """

    def __init__(self, b_factor: float = 1.0) -> None:
        self._b_factor = float(b_factor)
        self._theta_scaled: list[list[float]] = []
        self._theta: list[np.ndarray] = []
        self.eps: list[float] = []
        self.trace: list[float] = []

    def record(self, theta_scaled: list[float], eps: float, trace: float) -> None:
        """Append one sample: estimate (scaled units), error [m], ``trace(P)``."""
        self._theta_scaled.append(theta_scaled)
        self.eps.append(eps)
        self.trace.append(trace)

    @property
    def theta(self) -> list[np.ndarray]:
        """Estimates in physical units, one per sample."""
        done = len(self._theta)
        for th in self._theta_scaled[done:]:
            out = np.array(th)
            out[3:] /= self._b_factor
            self._theta.append(out)
        return self._theta


class _ControllerRLS(DeferredStateMixin, RecursiveLeastSquares):
    """:class:`RecursiveLeastSquares` with a fast step for the controller's loop.

    `step` does what `update` does, on plain floats (the kernels
    :func:`~baselines.estimation.rls6.rls_step6`, which the batched controller runs
    on arrays), and also returns what the controller needs next: ``xi = phi' P phi``
    (P before the update, for the detector's normalisation) and ``trace(P)`` after it
    (for the history). Between steps the state lives in those floats; every inherited
    method and property first writes it back into the arrays the base class works
    on, so the object behaves as a plain :class:`RecursiveLeastSquares`. For p = 6
    only (the controller's estimate).
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.step_bound = self._max_trace if self.settings.trace else math.inf
        self.error_clip = self.settings.error_clip
        # (P's upper triangle, theta) as floats while they are ahead of the arrays.
        self._floats: tuple[list[float], list[float]] | None = None

    def _flush(self) -> None:
        floats = self._floats
        if floats is not None:
            Pu, th = floats
            self._theta[:] = th
            self._P[_IU6] = Pu
            self._P[_IL6] = Pu
            self._floats = None

    def theta_list(self) -> list[float]:
        """The current estimate as a list of floats."""
        floats = self._floats
        return list(floats[1]) if floats is not None else self._theta.tolist()

    def set_theta(self, theta: list[float]) -> None:
        """Replace the estimate (P, lambda and the counters unchanged)."""
        self._flush()
        self._theta[:] = theta

    def restart(
        self,
        covariance: float,
        theta: list[float],
        samples: list[tuple[list[float], float]],
    ) -> None:
        """Restart from ``(theta, covariance * I)``, re-processing ``samples``.

        ``samples``: ``(phi, y)``, oldest first; plain RLS, no clip, no guard
        (:func:`~baselines.estimation.reidentify.replay6`; ValueError as it).
        """
        th, P = replay6(theta, covariance, self._lambda, samples)
        self._floats = (P, th)

    def snapshot(self) -> tuple[list[float], list[float]]:
        """The state (P's upper triangle, theta) as floats, for :meth:`restore`."""
        floats = self._floats
        if floats is None:
            return (self._P[_IU6].tolist(), self._theta.tolist())
        return floats

    def restore(self, state: tuple[list[float], list[float]]) -> None:
        """Go back to the state ``state`` of :meth:`snapshot`."""
        self._floats = state

    def step(self, phi: list[float], y: float) -> tuple[float, float, float]:
        """Process one sample (``phi`` not validated); return ``(eps, xi, trace)``.

        ``eps``: Eq. 8's a-priori error; ``xi``: ``phi' P phi`` with P before the
        update; ``trace``: ``trace(P)`` after it. ValueError as `update` (the state
        is unchanged then).
        """
        floats = self._floats
        if floats is None:
            floats = (self._P[_IU6].tolist(), self._theta.tolist())
        Pu, th = floats
        eps, xi, th_new, P_new, tr = rls_step6(
            Pu, th, phi, y, self._lambda, self.step_bound, self.error_clip
        )
        if th_new is None or P_new is None or not math.isfinite(eps):
            self._floats = floats
            self._flush()
            if not math.isfinite(eps):
                self._raise_non_finite(np.array(phi), y)
            self._raise_not_pd(xi)
        self._floats = (P_new, th_new)
        self._n_updates += 1
        return eps, xi, tr


class _BatchedControllerRLS(DeferredStateMixin, BatchedRecursiveLeastSquares):
    """:class:`BatchedRecursiveLeastSquares` with a masked step for the controller.

    `step` updates only the selected rows with the single controller's kernels
    (:func:`~baselines.estimation.rls6.rls_step6`) run on columns: P's upper
    triangle as a (21, N) array, theta as (6, N). Between steps the state lives in
    those columns; every inherited method and property first writes it back into the
    arrays the base class works on. It returns ``phi' P phi`` (P before), for the
    detector. For p = 6 only (the controller's estimates).
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        trace = self.settings.trace
        self._bound = self._max_trace if trace else np.full(self._N, np.inf)
        # A float, or one clip per row (the controller's change_error_clip).
        self.error_clip: Any = self.settings.error_clip
        self._cols: tuple[_F64, _F64] | None = None

    def _columns(self) -> tuple[_F64, _F64]:
        cols = self._cols
        if cols is None:
            cols = self._cols = (
                np.ascontiguousarray(self._P[:, _IU6[0], _IU6[1]].T),
                np.ascontiguousarray(self._theta.T),
            )
        return cols

    def _flush(self) -> None:
        cols = self._cols
        if cols is not None:
            Pc, tc = cols
            self._P[:, _IU6[0], _IU6[1]] = Pc.T
            self._P[:, _IL6[0], _IL6[1]] = Pc.T
            self._theta[:] = tc.T
            self._cols = None

    def estimate_columns(self, idx: NDArray[np.intp] | None = None) -> _F64:
        """The estimates of rows ``idx`` (default all) as columns, shape (6, m)."""
        tc = self._columns()[1]
        return tc.copy() if idx is None else tc[:, idx]

    def restart(
        self,
        row: int,
        covariance: float,
        theta: list[float],
        samples: list[tuple[list[float], float]],
    ) -> None:
        """:meth:`_ControllerRLS.restart` of one row."""
        th, P = replay6(theta, covariance, float(self._lambda[row]), samples)
        Pc, tc = self._columns()
        Pc[:, row] = P
        tc[:, row] = th

    def snapshot(self) -> tuple[_F64, _F64]:
        """Copies of the state columns: P's upper triangle (21, N), theta (6, N)."""
        Pc, tc = self._columns()
        return Pc.copy(), tc.copy()

    def restore(self, state: tuple[_F64, _F64], rows: _Bool) -> None:
        """Put the columns ``rows`` of ``state`` (a :meth:`snapshot`) back."""
        for now, was in zip(self._columns(), state, strict=True):
            now[:, rows] = was[:, rows]

    def step(self, phi: _F64, y: _F64, rows: _Bool) -> tuple[_F64, _F64]:
        """Process one sample of the selected rows; return ``(eps, xi)`` over all rows.

        ``phi``: regressors as columns (6, N); ``y``: measurements (N,); ``rows``: the
        rows to update (0 is returned for the others). ``eps``, ``xi``: a-priori
        errors and ``phi' P phi`` (P before the update). ValueError as
        :meth:`BatchedRecursiveLeastSquares.update` (nothing changed then).
        """
        Pc, tc = self._columns()
        idx = np.flatnonzero(rows)
        full = idx.size == self._N
        sel: Any = slice(None) if full else idx
        P, th = list(Pc[:, sel]), list(tc[:, sel])
        yy = y[sel]
        eps, xi, th_new, P_new, _ = rls_step6(
            P,
            th,
            list(phi[:, sel]),
            yy,
            self._lambda[sel],
            self._bound[sel],
            self.error_clip
            if not isinstance(self.error_clip, np.ndarray)
            else self.error_clip[sel],
        )
        if not np.isfinite(eps).all():
            self._flush()
            self._raise_non_finite(phi.T[sel], yy)
        if th_new is None or P_new is None:
            raise ValueError(
                f"phi' P phi < 0 in rows {idx[~(xi >= 0.0)].tolist()}: the covariance "
                "is no longer positive definite in floating point (covariance "
                "windup): use a windup guard or reset the covariance"
            )
        self._n_updates += 1
        Pc[:, sel] = P_new
        tc[:, sel] = th_new
        if full:
            return eps, xi
        eps_all, xi_all = np.zeros(self._N), np.zeros(self._N)
        eps_all[idx], xi_all[idx] = eps, xi
        return eps_all, xi_all


#: Detectors the controller hands the normalised innovation (and P = None).
_NORMALISED_HERE = (InnovationDetector, CusumDetector, RobustCusumDetector)
