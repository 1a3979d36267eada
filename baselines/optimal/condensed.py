"""The oracle MPC's tracking QP, condensed once per model window.

:func:`baselines.optimal.qp.solve_tracking_qp` rebuilds and checks the whole problem at
every call, for the MPC mostly the same work again at every step, since the plant rows
of a horizon change only where the schedule changes (a few windows an episode).
:class:`CondensedQP` keeps what depends on the rows alone (the condensed
command-to-position matrix ``Phi``, the Hessian ``Q``, its inverse, the plant's
stability); a step then costs a right-hand side, a matrix-vector product and, only
where that unconstrained optimum leaves the box ``[-1, 1]``, the dense active-set
solver of :mod:`~baselines.optimal.qp`, warm-started. The replay is ``qp``'s own.

It is the same mathematics as ``qp._solve_dense`` (the unconstrained minimiser of a
strictly convex QP is its solution over the box when it lies in the box), so the
actions agree with ``solve_tracking_qp(..., solver="dense")`` to rounding
(tests/test_optimal.py checks 1e-9).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from baselines.optimal.qp import (
    DENSE_MAX_HORIZON,
    TrackingQPSolution,
    _banded_lower_dense,
    _box_qp_active_set,
    _condensed_hessian,
    _equation_residual,
    _is_stable,
    _Past,
    _past_terms,
    _Problem,
    _replay,
)
from eha_gym.core.task import RewardWeights

__all__ = ["CondensedQP"]


@dataclass(frozen=True)
class CondensedQP:
    """The tracking QP of fixed model rows, condensed: ``z = Phi a + z_free``.

    Build with :meth:`build`; :meth:`solve` then takes one step's past, reference and
    warm start. Attributes are read-only arrays.
    """

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    u_max: float
    w: RewardWeights
    TA: NDArray[np.float64]  # unit lower triangular: TA z = (u_max/s) TB a + c/s
    Phi: NDArray[np.float64]
    Q: NDArray[np.float64]
    gain: NDArray[np.float64]  # -Q^-1: the unconstrained optimum is gain @ f
    stable: bool

    @classmethod
    def build(
        cls, A: NDArray[np.float64], B: NDArray[np.float64], u_max: float,
        w: RewardWeights,
    ) -> CondensedQP | None:  # fmt: skip
        """The condensed QP of rows ``A``, ``B`` (as ``solve_tracking_qp``'s).

        None where the dense solver does not apply (a horizon above
        ``DENSE_MAX_HORIZON``, or a Hessian that is not positive definite): then
        ``solve_tracking_qp`` chooses another solver.
        """
        H = A.shape[0]
        if H > DENSE_MAX_HORIZON:
            return None
        we, wa, wr = w.error_weight, w.action_weight, w.action_rate_weight
        TA = _banded_lower_dense(A, 0)
        Phi = np.linalg.solve(TA, _banded_lower_dense(B, 1) * (u_max / w.error_scale))
        Q = _condensed_hessian(Phi, we, wa, wr)
        try:
            np.linalg.cholesky(Q)
        except np.linalg.LinAlgError:
            return None
        out = cls(A, B, float(u_max), w, TA, Phi, Q, -np.linalg.inv(Q), _is_stable(A))
        for arr in (A, B, TA, Phi, Q, out.gain):
            arr.setflags(write=False)
        return out

    def solve(
        self,
        reference: NDArray[np.float64],
        y_past: NDArray[np.float64],
        u_past: NDArray[np.float64],
        a_prev: float,
        initial_guess: NDArray[np.float64] | None = None,
    ) -> TrackingQPSolution:
        """``solve_tracking_qp`` of these rows for one step (float32 actions).

        ``y_past`` holds exactly ``na`` values, ``u_past`` ``max(nb - 1, 0)``. The
        solution's ``status`` is ``"closed-form"`` where the unconstrained optimum
        lies in the box, else ``"solved"`` (the active-set solver).
        """
        t0 = time.perf_counter()
        A, B, w, H = self.A, self.B, self.w, self.A.shape[0]
        s, we, wr = w.error_scale, w.error_weight, w.action_rate_weight
        zfree = np.linalg.solve(self.TA, _past_terms(A, B, y_past, u_past) / s)
        f = (2.0 * we) * (self.Phi.T @ (zfree - reference / s))
        f[0] -= 2.0 * wr * a_prev
        a = self.gain @ f
        status = "closed-form"
        if np.max(np.abs(a)) > 1.0:  # a bound is active: the QP proper
            a, _ = _box_qp_active_set(self.Q, f, initial_guess, max_iter=20 * H + 50)
            status = "solved"
        z = self.Phi @ a + zfree
        p = _Problem(A, B, reference, _Past(y_past, u_past, a_prev), self.u_max, w)
        rep = _replay(p, a, z, stable=self.stable)
        res = _equation_residual(A, B, rep.voltages, rep.positions, y_past, u_past)
        return TrackingQPSolution(
            rep.actions, rep.voltages, rep.positions, rep.cost, rep.objective, status,
            "dense", time.perf_counter() - t0, 0.0, res, rep.mode,
        )  # fmt: skip
