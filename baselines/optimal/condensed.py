"""The oracle MPC's tracking QP, condensed once per model window.

:func:`baselines.optimal.qp.solve_tracking_qp` rebuilds and checks the whole problem at
every call, for the MPC mostly the same work again at every step, since the plant rows
of a horizon change only where the schedule changes (a few windows an episode).
:class:`CondensedQP` keeps what depends on the rows alone (the condensed
command-to-position matrix ``Phi``, the Hessian ``Q``, its inverse, the plant's
stability); a step then costs a right-hand side, a matrix-vector product and, only
where that unconstrained optimum leaves the box ``[-1, 1]``, a dense active-set
solver, warm-started. The replay is ``qp``'s own.

The unconstrained minimiser of a strictly convex QP is its solution over the box when
it lies in the box, so the actions agree with :func:`solve_tracking_qp`'s to rounding
(tests/test_optimal.py checks 1e-9).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np

from baselines.optimal.qp import (
    FloatArray,
    TrackingQPSolution,
    _band_indices,
    _effort_diagonals,
    _is_stable,
    _past_terms,
    _Problem,
    _replay,
)
from eha_gym.core.task import RewardWeights

__all__ = ["DENSE_MAX_HORIZON", "CondensedQP"]

#: Longest horizon the oracle MPC condenses. The condensed command-to-position matrix
#: grows like the plant's largest pole to the power of the horizon (1.22**40 ~ 3e3 for
#: the paper's H'), so it stays well conditioned here.
DENSE_MAX_HORIZON = 40


def _banded_lower_dense(coeffs: FloatArray, shift: int) -> FloatArray:
    """Dense banded lower-triangular matrix (see ``qp._band_indices``)."""
    H = coeffs.shape[0]
    rows, cols, vals = _band_indices(coeffs, shift)
    M = np.zeros((H, H))
    M[rows, cols] = vals
    return M


def _box_qp_active_set(
    Q: FloatArray,
    f: FloatArray,
    x0: FloatArray | None,
) -> FloatArray:
    """Minimise 1/2 x'Qx + f'x over [-1, 1]^n (Q positive definite), primal active set.

    Each iteration either moves to the minimiser on the current face (possibly stopped
    by a blocking bound, which joins the working set) or, at a face minimiser, drops
    the bound with the most negative multiplier. With Q positive definite this ends
    in finitely many steps at the unique KKT point.
    """
    n = f.shape[0]
    max_iter = 20 * n + 50
    x = np.zeros(n) if x0 is None else np.clip(np.asarray(x0, float), -1.0, 1.0)
    lo = x <= -1.0
    hi = x >= 1.0
    x[lo] = -1.0
    x[hi] = 1.0
    stationary = False
    gscale = max(1.0, float(np.max(np.abs(f))), float(np.max(np.abs(Q))))
    for _ in range(max_iter):
        g = Q @ x + f
        if stationary:
            # multipliers: at -1 need g >= 0, at +1 need g <= 0
            viol = np.where(lo, -g, np.where(hi, g, 0.0))
            worst = int(np.argmax(viol))
            if viol[worst] <= 1e-11 * gscale:
                return x
            lo[worst] = hi[worst] = False
            stationary = False
            continue
        free = ~(lo | hi)
        if not free.any():
            stationary = True
            continue
        idx = np.flatnonzero(free)
        p = np.zeros(n)
        # np.linalg.solve: scipy.linalg's small-matrix paths cost ~1 ms per call here
        p[idx] = np.linalg.solve(Q[np.ix_(idx, idx)], -g[idx])
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(
                p > 0, (1.0 - x) / p, np.where(p < 0, (-1.0 - x) / p, np.inf)
            )
        ratio[~free] = np.inf
        block = int(np.argmin(ratio))
        alpha = float(ratio[block])
        if alpha >= 1.0:
            x = x + p
            stationary = True
        else:
            x = x + max(alpha, 0.0) * p
            if p[block] > 0:
                hi[block] = True
                x[block] = 1.0
            else:
                lo[block] = True
                x[block] = -1.0
        np.clip(x, -1.0, 1.0, out=x)
    raise RuntimeError(
        f"dense active-set solver did not converge in {max_iter} iterations "
        "(status 'max_iter')"
    )


@dataclass(frozen=True)
class CondensedQP:
    """The tracking QP of fixed model rows, condensed: ``z = Phi a + z_free``.

    Build with :meth:`build`; :meth:`solve` then takes one step's past, reference and
    warm start. Attributes are read-only arrays.
    """

    A: FloatArray
    B: FloatArray
    u_max: float
    w: RewardWeights
    TA: FloatArray  # unit lower triangular: TA z = (u_max/s) TB a + c/s
    Phi: FloatArray
    Q: FloatArray
    gain: FloatArray  # -Q^-1: the unconstrained optimum is gain @ f
    stable: bool

    @classmethod
    def build(
        cls, A: FloatArray, B: FloatArray, u_max: float,
        w: RewardWeights,
    ) -> CondensedQP | None:  # fmt: skip
        """The condensed QP of rows ``A``, ``B`` (as ``solve_tracking_qp``'s).

        None where the dense solver does not apply (a horizon above
        ``DENSE_MAX_HORIZON``, or a Hessian that is not positive definite): then
        the MPC calls :func:`~baselines.optimal.qp.solve_tracking_qp`.
        """
        H = A.shape[0]
        if H > DENSE_MAX_HORIZON:
            return None
        we, wa, wr = w.error_weight, w.action_weight, w.action_rate_weight
        TA = _banded_lower_dense(A, 0)
        # (cast: numpy's stubs type solve and inv of float64 arrays as `floating`)
        Phi = cast(
            FloatArray,
            np.linalg.solve(TA, _banded_lower_dense(B, 1) * (u_max / w.error_scale)),
        )
        # The condensed cost's Hessian: 2 we Phi'Phi + 2 (wa |a|^2 + wr |Da|^2).
        main, off = _effort_diagonals(H, wa, wr)
        Q = (2.0 * we) * (Phi.T @ Phi)
        Q[np.diag_indices(H)] += 2.0 * main
        k = np.arange(H - 1)
        Q[k, k + 1] += 2.0 * off
        Q[k + 1, k] += 2.0 * off
        try:
            np.linalg.cholesky(Q)
        except np.linalg.LinAlgError:
            return None
        gain = cast(FloatArray, -np.linalg.inv(Q))
        out = cls(A, B, float(u_max), w, TA, Phi, Q, gain, _is_stable(A))
        for arr in (A, B, TA, Phi, Q, out.gain):
            arr.setflags(write=False)
        return out

    def solve(
        self,
        reference: FloatArray,
        y_past: FloatArray,
        u_past: FloatArray,
        a_prev: float,
        initial_guess: FloatArray | None = None,
    ) -> TrackingQPSolution:
        """``solve_tracking_qp`` of these rows for one step (float32 actions).

        ``y_past`` holds exactly ``na`` values, ``u_past`` ``max(nb - 1, 0)``. The
        solution's ``status`` is ``"closed-form"`` where the unconstrained optimum
        lies in the box, else ``"solved"`` (the active-set solver).
        """
        A, B, w = self.A, self.B, self.w
        s, we, wr = w.error_scale, w.error_weight, w.action_rate_weight
        zfree = np.linalg.solve(self.TA, _past_terms(A, B, y_past, u_past) / s)
        f = (2.0 * we) * (self.Phi.T @ (zfree - reference / s))
        f[0] -= 2.0 * wr * a_prev
        a = self.gain @ f
        status = "closed-form"
        if np.max(np.abs(a)) > 1.0:  # a bound is active: the QP proper
            a = _box_qp_active_set(self.Q, f, initial_guess)
            status = "solved"
        z = self.Phi @ a + zfree
        p = _Problem(A, B, reference, y_past, u_past, a_prev, self.u_max, w)
        return _replay(p, a, z, status, "dense", stable=self.stable)
