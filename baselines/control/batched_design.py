"""The per-sample re-design of the batched self-tuning loop, on rows.

:class:`_BatchedRedesign` is mixed into
:class:`~baselines.control.self_tuning.BatchedSelfTuningController`: the rows whose
estimate moved are re-designed in one :class:`SylvesterDesigner` stack; a row the
stack cannot decide goes through :func:`design_pole_placement` (the single
controller's general path, its messages); a failure is logged as the single
controller logs it and the row keeps its last good design.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from baselines.control.policy import DesignEvent
from baselines.design.pole_placement import design_pole_placement
from baselines.design.sylvester import BoolArray, FloatArray, SylvesterDesigner

__all__: list[str] = []


def check_static_gain(th: Any, sign: float) -> None:
    """ValueError unless the estimate's ``B(1)`` is away from 0 with the sign ``sign``.

    ``th``: ``[a1, a2, a3, b1, b2, b3]`` (physical units); ``sign``: that of the
    initial model's ``B(1)``. The valve's direction is known: a design on an
    estimate of the opposite static gain drives the rod away from the reference
    (its ``K_f`` has the wrong sign) while the data cannot falsify it.
    """
    B1 = 0.0 + th[3] + th[4] + th[5]
    if abs(B1) < 1e-6:
        raise ValueError(f"estimated B(1) = {B1:.3g} is too close to 0")
    if B1 * sign < 0.0:
        raise ValueError(
            f"estimated B(1) = {B1:.3g} has the sign opposite to the initial model's"
        )


class _BatchedRedesign:
    """The re-design of a batched loop's rows (a mixin of the batched controller).

    Expects of the controller: ``rls`` (``estimate_columns``), ``b_factor``,
    ``T``, ``integral``, ``n_envs``, ``dt``, ``_k``, ``_set_rows``, and, with
    ``multiple_models``, ``supervisor`` and ``_design_theta`` (the estimate of each
    row's design in use, which :meth:`_designed` keeps).
    """

    rls: Any
    b_factor: float
    T: FloatArray
    integral: bool
    n_envs: int
    dt: float
    _k: Any
    supervisor: Any
    _design_theta: FloatArray
    _set_rows: Callable[..., None]

    def _init_redesign(self, cond_max: float, b1_initial: float) -> None:
        """The designer and the rows' records: none re-designed yet.

        ``b1_initial``: the initial model's ``B(1)``, whose sign an estimate must keep.
        """
        N = self.n_envs
        self._b1_sign = math.copysign(1.0, b1_initial)
        self.designer = SylvesterDesigner(self.T, self.integral, cond_max, n_rows=N)
        self._last_theta = np.full((N, 6), np.nan)
        # Rows whose latest re-design failed, and why (consulted only where failed).
        self._failed = np.zeros(N, dtype=bool)
        self._fail_reason: dict[int, str] = {}
        self._design_events: list[tuple[int, DesignEvent]] = []

    def _forget_designs(self, rows: BoolArray) -> None:
        """A new episode in ``rows``: no reference, no estimate, no event."""
        self._last_theta[rows] = np.nan
        self.designer.forget(rows)
        self._failed[rows] = False
        self._design_events = [e for e in self._design_events if not rows[e[0]]]

    def _redesign(self, rows: BoolArray) -> None:
        idx = np.flatnonzero(rows)
        th = self.rls.estimate_columns(idx).T.copy()
        th[:, 3:] /= self.b_factor
        same = (th == self._last_theta[idx]).all(axis=1)
        if same.any():
            # Same estimate, same outcome; a failure is logged again (see the single).
            for i in idx[same & self._failed[idx]].tolist():
                self._log_failure(i, self._fail_reason[i])
            idx, th = idx[~same], th[~same]
        if not idx.size:
            return
        self._last_theta[idx] = th
        B1 = ((0.0 + th[:, 3]) + th[:, 4]) + th[:, 5]
        usable = np.isfinite(th).all(axis=1) & (np.abs(B1) >= 1e-6)
        usable &= B1 * self._b1_sign >= 0.0
        pre = np.flatnonzero(usable)
        ok = np.zeros(idx.size, dtype=bool)
        if self.designer.usable and pre.size:
            okp, F, G, Kf = self.designer.solve_rows(idx[pre], th[pre])
            ok[pre] = okp
            if not okp.all():
                F, G = [_pick(f, okp) for f in F], [_pick(g, okp) for g in G]
                Kf = Kf[okp]
            self._set_rows(idx[pre[okp]], F, G, Kf)
        self._failed[idx[ok]] = False
        self._designed(idx[ok], th[ok])
        for j in np.flatnonzero(~ok).tolist():
            self._general(int(idx[j]), th[j])

    def _designed(self, idx: Any, th: FloatArray) -> None:
        """Keep the estimates (physical units, (m, 6)) of the designs of rows idx."""
        if self.supervisor is not None:
            cols = th.T.copy()
            cols[3:] *= self.b_factor
            self._design_theta[:, idx] = cols

    def _log_failure(self, i: int, reason: str) -> None:
        k = int(self._k[i])
        self._failed[i] = True
        self._fail_reason[i] = reason
        self._design_events.append((i, DesignEvent(k, k * self.dt, reason)))

    def _general(self, i: int, th: FloatArray) -> None:
        """The single controller's general path for row i (messages, rare cases)."""
        try:
            if not np.all(np.isfinite(th)):
                raise ValueError(f"non-finite estimate {th.tolist()}")
            check_static_gain(th, self._b1_sign)
            d = design_pole_placement(
                np.r_[1.0, th[:3]],
                np.r_[0.0, th[3:]],
                self.T,
                integral=self.integral,
                cond_max=self.designer.cond_max,
            )
        except ValueError as e:
            self._log_failure(i, str(e))
            return
        self._failed[i] = False
        F, G, Kf = d.control_law_coefficients()
        self._set_rows(i, F, G, Kf)
        self._designed([i], th[None, :])


def _pick(col: Any, keep: BoolArray) -> Any:
    """``col[keep]`` for a column, ``col`` for a float (F's leading 1)."""
    return col[keep] if isinstance(col, np.ndarray) else col
