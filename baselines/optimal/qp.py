r"""The finite-horizon tracking QP of the EHA cost, and its trustworthy replay.

The env's per-step cost (:func:`eha_gym.core.task.stage_cost`) is a quadratic in the
actions once the plant (an ARX model, possibly switching) and the reference are known,
so the best any controller can do over a horizon is the solution of a box-constrained
quadratic program (QP). :func:`solve_tracking_qp` poses it sparsely (positions and
actions both as variables, the ARX recursion as equality constraints), solves it, and
turns the solution into a reproducible action sequence and cost.

The cost of step ``k`` (action ``a_k`` producing ``y(k+1)``) is

.. math::

    c_k = w_e \left(\frac{r(k+1) - y(k+1)}{s_e}\right)^2 + w_a a_k^2
          + w_r (a_k - a_{k-1})^2,

with ``a_{-1}`` given (0 at the start of an episode).

Examples
--------
>>> import numpy as np
>>> sol = solve_tracking_qp([1.0], [0.0, 0.01], np.full(5, 0.05),
...                         action_weight=0.0, action_rate_weight=0.0)
>>> np.allclose(sol.actions, 0.5), round(sol.cost, 12)
(True, 0.0)

Notes
-----
Variables are the actions ``a_j`` and the scaled positions ``z_j = y_j / s_e``; the
ARX recursion

.. math::

    y_j + \sum_{i=1}^{n_a} a_i(j) y_{j-i}
        - u_{max} \sum_{l=1}^{n_b} b_l(j) a_{j+1-l} = \text{(known past)}_j

is a sparse banded equality constraint, so the problem stays well conditioned even
for open-loop unstable plants (the paper's H' has a pole at 1.22, and the condensed
command-to-position matrix would have entries ~1.22**500).

Clarabel's solution is then refined by an active-set step (the active bounds fixed,
one sparse KKT solve, repeated until the multipliers have the right signs), which puts
an interior-point iterate onto a weakly active bound.

The returned actions are not replayed open loop blindly: an unstable plant amplifies
any perturbation (float32 rounding, solver tolerance, even float64 rounding) by its
pole to the power of the remaining steps, so a forward simulation of the solver's
actions diverges. The positions and cost are therefore obtained as follows. For a
plant whose models are all stable, the (rounded) actions are simulated open loop
(``replay="open-loop"``). Otherwise, or if that disagrees with the solver, each
action is re-derived in turn so that the simulated position hits the solver's
optimal position, ``a_j = (y*_j - free_j) / (b_1(j) u_max)``, then rounded and
clipped (``replay="deadbeat"``); this is a stable correction when B is minimum phase
(the paper's B is) and changes the actions by ~1e-7. Either way the returned
(actions, positions) satisfy the ARX recursion to rounding
and ``cost`` is computed directly from them: it is the exact cost of a feasible
action sequence, an upper bound on the true optimum, and it must agree with the
solver's objective within 1e-6 relative.

The simulation calls :func:`eha_gym.core.dynamics.arx_output`, the env's own plant
function, with the arguments the env gives it, so replaying the float32 actions
through an eha_gym env reproduces ``positions`` and ``cost`` to the last bit even
through H'. A simulator with another floating-point summation order would diverge
there: that is a property of the plant, not of the solution.

References
----------
.. [1] R. Ghazali, Y. M. Sam, M. F. Rahmat, Zulfatman, A. W. I. M. Hashim,
   "Self-tuning control of an electro-hydraulic actuator system", Int. J. Smart
   Sensing and Intelligent Systems 4(2), 2011.
.. [2] P. Goulart, Y. Chen, "Clarabel: An interior-point solver for conic programs
   with quadratic objectives", arXiv:2405.12762, 2024.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg
from numpy.typing import ArrayLike, NDArray

from eha_gym.core.dynamics import arx_output
from eha_gym.core.task import RewardWeights, stage_cost

__all__ = ["TrackingQPSolution", "solve_tracking_qp"]

FloatArray = NDArray[np.float64]

#: The env's default weights: the defaults of :func:`solve_tracking_qp`.
_W0 = RewardWeights()

#: Clarabel's tolerances (gaps and feasibility, scaled units).
_TOL = 1e-9
#: Largest accepted relative gap of the replay's cost to the solver's objective.
_CONSISTENCY_RTOL = 1e-6


@dataclass(frozen=True)
class TrackingQPSolution:
    """Solution of the finite-horizon tracking problem.

    Attributes
    ----------
    actions : ndarray, shape (H,)
        Optimal normalised actions ``a_0 .. a_{H-1}`` in [-1, 1] (float64 values that
        are exactly representable in float32, as the env casts actions).
    voltages : ndarray, shape (H,)
        Valve commands ``u_max * actions`` (V).
    positions : ndarray, shape (H,)
        Positions ``y(k0+1) .. y(k0+H)`` (m) produced by ``actions`` through the ARX
        recursion (computed by this module's simulator; see Notes of
        :func:`solve_tracking_qp`).
    cost : float
        The cost recomputed from ``actions`` and ``positions`` (dimensionless). This is
        the authoritative value.
    objective : float
        The cost evaluated at the solver's own (unrounded) actions and positions, for
        comparison with ``cost``.
    status : str
        Solver status (``"Solved"`` for Clarabel; ``"closed-form"`` or ``"solved"``
        for :class:`~baselines.optimal.condensed.CondensedQP`).
    solver : str
        Which solver produced the solution: ``"clarabel"`` (:func:`solve_tracking_qp`)
        or ``"dense"`` (:class:`~baselines.optimal.condensed.CondensedQP`).
    replay : str
        How ``positions`` were obtained from the solver's solution: ``"open-loop"``
        (forward simulation of the rounded actions) or ``"deadbeat"`` (actions
        re-derived step by step so that the positions follow the optimal ones; used
        when the plant is open-loop unstable, see Notes of
        :func:`solve_tracking_qp`).
    """

    actions: FloatArray
    voltages: FloatArray
    positions: FloatArray
    cost: float
    objective: float
    status: str
    solver: str
    replay: str


# --------------------------------------------------------------------------------------
# Input handling
# --------------------------------------------------------------------------------------


def _as_model_rows(P: ArrayLike, H: int, name: str) -> FloatArray:
    arr = np.asarray(P, dtype=np.float64)
    if arr.ndim == 1:
        arr = np.broadcast_to(arr, (H, arr.shape[0]))
    if arr.ndim != 2 or arr.shape[0] != H or arr.shape[1] < 1:
        raise ValueError(
            f"{name} must have shape (H, n+1) = ({H}, n+1) or (n+1,), "
            f"got shape {np.shape(P)}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got non-finite entries")
    return np.ascontiguousarray(arr)


def _check_inputs(
    A_seq: ArrayLike,
    B_seq: ArrayLike,
    reference: ArrayLike,
    y_past: ArrayLike | None,
    u_past: ArrayLike | None,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    r = np.asarray(reference, dtype=np.float64)
    if r.ndim != 1 or r.shape[0] < 1:
        raise ValueError(
            f"reference must be a 1-D array of at least one sample, got shape "
            f"{np.shape(reference)}"
        )
    if not np.all(np.isfinite(r)):
        raise ValueError("reference must be finite, got non-finite entries")
    H = r.shape[0]
    A = _as_model_rows(A_seq, H, "A_seq")
    B = _as_model_rows(B_seq, H, "B_seq")
    if not np.allclose(A[:, 0], 1.0, rtol=0.0, atol=1e-12):
        raise ValueError(
            f"A_seq rows must be monic (A[:, 0] == 1), got A[:, 0] in "
            f"[{A[:, 0].min()}, {A[:, 0].max()}]"
        )
    if np.any(B[:, 0] != 0.0):
        raise ValueError(
            "B_seq rows must carry the one-sample delay (B[:, 0] == 0), got "
            f"max |B[:, 0]| = {np.abs(B[:, 0]).max()}"
        )
    na = A.shape[1] - 1
    nb = B.shape[1] - 1
    if nb < 1:
        raise ValueError(
            f"B_seq must have at least two columns [0, b1, ...], got {B.shape[1]}"
        )
    yp = np.zeros(na) if y_past is None else np.asarray(y_past, dtype=np.float64)
    up = (
        np.zeros(max(nb - 1, 0))
        if u_past is None
        else np.asarray(u_past, dtype=np.float64)
    )
    if yp.ndim != 1 or yp.shape[0] < na:
        raise ValueError(
            f"y_past must be 1-D with at least na = {na} values "
            f"[y(k0), y(k0-1), ...], got shape {yp.shape}"
        )
    if up.ndim != 1 or up.shape[0] < nb - 1:
        raise ValueError(
            f"u_past must be 1-D with at least nb - 1 = {nb - 1} values "
            f"[u(k0-1), u(k0-2), ...] (V), got shape {up.shape}"
        )
    if not (np.all(np.isfinite(yp)) and np.all(np.isfinite(up))):
        raise ValueError("y_past and u_past must be finite")
    return A, B, r, yp[:na].copy(), up[: max(nb - 1, 0)].copy()


# --------------------------------------------------------------------------------------
# Simulation and cost (the module's single simulator)
# --------------------------------------------------------------------------------------


def _simulate(
    A: FloatArray,
    B: FloatArray,
    actions: FloatArray,
    u_max: float,
    y_past: FloatArray,
    u_past: FloatArray,
    targets: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Run the ARX recursion; optionally re-derive each action to hit ``targets``.

    Through :func:`eha_gym.core.dynamics.arx_output` with the env's arguments; the
    deadbeat re-derivation with ``targets``: see the module's Notes.

    Returns positions (m), actions and voltages (V), each of shape (H,).
    """
    H = actions.shape[0]
    nb = B.shape[1] - 1
    a_rows = A[:, 1:].tolist()
    b_rows = B[:, 1:].tolist()
    yh = [float(v) for v in y_past]  # [y(k), y(k-1), ...]
    uh = [float(v) for v in u_past[: nb - 1]]  # [u(k-1), u(k-2), ...]
    acts = actions.astype(np.float64).tolist()
    volts = [0.0] * H
    y_out = [0.0] * H
    for j in range(H):
        if targets is not None:
            free = arx_output(a_rows[j], b_rows[j], yh, [0.0, *uh])
            a = float(np.float32((float(targets[j]) - free) / (b_rows[j][0] * u_max)))
            acts[j] = min(1.0, max(-1.0, a))
        volts[j] = acts[j] * u_max  # as the env: u = a * u_max
        up = [volts[j], *uh]
        y = arx_output(a_rows[j], b_rows[j], yh, up)
        y_out[j] = y
        if yh:
            yh.insert(0, y)
            yh.pop()
        uh = up[: nb - 1]
    return (
        np.array(y_out, dtype=np.float64),
        np.array(acts, dtype=np.float64),
        np.array(volts, dtype=np.float64),
    )


def _is_stable(A: FloatArray) -> bool:
    """Tell whether every distinct A row has all its roots inside the unit circle.

    That is, whether each model of the schedule is stable on its own.
    """
    for row in np.unique(A, axis=0):
        coeffs = np.trim_zeros(row, "b")
        if coeffs.size > 1 and np.max(np.abs(np.roots(coeffs))) >= 1.0:
            return False
    return True


def _tracking_cost(
    actions: FloatArray,
    positions: FloatArray,
    reference: FloatArray,
    a_prev: float,
    w: RewardWeights,
) -> float:
    """Sum of the env's stage costs of ``actions`` producing ``positions``."""
    prev = np.concatenate([[a_prev], actions[:-1]])
    return float(np.sum(stage_cost(reference - positions, actions, prev, w)))


# --------------------------------------------------------------------------------------
# QP data
# --------------------------------------------------------------------------------------


def _past_terms(
    A: FloatArray,
    B: FloatArray,
    y_past: FloatArray,
    u_past: FloatArray,
) -> FloatArray:
    """Contribution of the known past to each y_j (m), shape (H,)."""
    H = A.shape[0]
    na = A.shape[1] - 1
    nb = B.shape[1] - 1
    c = np.zeros(H)
    for i in range(1, na + 1):
        # y(k0+j+1-i) is past when j - i < 0, i.e. y_past[i - j - 1]
        for j in range(min(i, H)):
            c[j] -= A[j, i] * y_past[i - j - 1]
    for l in range(2, nb + 1):
        # u(k0+j+1-l) is past when j + 1 - l < 0, i.e. u_past[l - j - 2]
        for j in range(min(l - 1, H)):
            c[j] += B[j, l] * u_past[l - j - 2]
    return c


def _band_indices(
    coeffs: FloatArray, shift: int
) -> tuple[NDArray[np.intp], NDArray[np.intp], FloatArray]:
    """Entries of the (H, H) matrix M with M[j, j - i + shift] = coeffs[j, i]."""
    H, n1 = coeffs.shape
    j = np.repeat(np.arange(H), n1)
    i = np.tile(np.arange(n1), H)
    col = j - i + shift
    keep = (col >= 0) & (col < H)
    return j[keep], col[keep], coeffs.ravel()[keep]


def _banded_lower(coeffs: FloatArray, shift: int) -> sp.csc_matrix:
    """Sparse banded lower-triangular matrix (see :func:`_band_indices`)."""
    H = coeffs.shape[0]
    rows, cols, vals = _band_indices(coeffs, shift)
    return sp.csc_matrix((vals, (rows, cols)), shape=(H, H))


class _Problem(NamedTuple):
    """A tracking problem: model rows, reference [m], past, u_max [V], weights.

    The past is ``y(k0), y(k0-1), ..`` [m], ``u(k0-1), ..`` [V] and ``a(k0-1)``.
    """

    A: FloatArray
    B: FloatArray
    r: FloatArray
    y_past: FloatArray
    u_past: FloatArray
    a_prev: float
    u_max: float
    w: RewardWeights


def _effort_diagonals(H: int, wa: float, wr: float) -> tuple[FloatArray, FloatArray]:
    """Return the main and off diagonals of the Hessian / 2 of wa |a|^2 + wr |Da|^2."""
    main = np.full(H, wa + 2.0 * wr)
    main[-1] = wa + wr
    return main, np.full(max(H - 1, 0), -wr)


def _polish(
    P: sp.csc_matrix,
    q: FloatArray,
    Aeq: sp.csc_matrix,
    c: FloatArray,
    x: FloatArray,
    H: int,
) -> FloatArray:
    """Refine a solver's solution by an active-set step on its active bounds.

    Guesses the active bounds from ``x`` (actions within 1e-3 of +-1), fixes them,
    solves the remaining equality-constrained QP exactly (one sparse KKT solve),
    then frees bounds whose multiplier has the wrong sign and fixes actions that
    leave the box, until the KKT conditions hold. Interior-point solutions sit
    ~sqrt(tol) inside a bound whose multiplier is ~0; this puts them on it. Returns
    ``x`` unchanged when the refinement does not settle (in 20 rounds) or does not
    improve on it.
    """
    n = x.shape[0]
    a = x[:H]
    hi = a > 1.0 - 1e-3
    lo = a < -1.0 + 1e-3
    Pcsr = P.tocsr()
    AeqT = Aeq.T.tocsr()
    gtol = 1e-9 * max(1.0, float(np.max(np.abs(q))))

    def objective(v: FloatArray) -> float:
        return float(0.5 * v @ (Pcsr @ v) + q @ v)

    for _ in range(20):
        fixed = np.zeros(n, dtype=bool)
        fixed[:H] = hi | lo
        xs = np.zeros(n)
        xs[:H][hi] = 1.0
        xs[:H][lo] = -1.0
        free = np.flatnonzero(~fixed)
        PF = P[free][:, free]
        AF = Aeq[:, free]
        K = sp.bmat([[PF, AF.T], [AF, None]], format="csc")
        rhs = np.concatenate([-(q[free] + P[free] @ xs), c - Aeq @ xs])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                sol = scipy.sparse.linalg.spsolve(K, rhs)
            except RuntimeError:  # singular factor
                return x
        if not np.all(np.isfinite(sol)):
            return x
        xn = xs.copy()
        xn[free] = sol[: free.size]
        mu = sol[free.size :]
        an = xn[:H]
        out_hi, out_lo = (an > 1.0) & ~hi, (an < -1.0) & ~lo
        # multiplier of a fixed bound: w = -(grad f + Aeq' mu); >= 0 at +1, <= 0 at -1
        w = -(Pcsr @ xn + q + AeqT @ mu)[:H]
        bad_hi, bad_lo = hi & (w < -gtol), lo & (w > gtol)
        if not (out_hi.any() or out_lo.any() or bad_hi.any() or bad_lo.any()):
            return xn if objective(xn) <= objective(x) + gtol else x
        hi = (hi & ~bad_hi) | out_hi
        lo = (lo & ~bad_lo) | out_lo
    return x


def _solve_sparse(p: _Problem) -> tuple[FloatArray, FloatArray, str]:
    """Solve the sparse QP in (a, z = y / error_scale) by Clarabel: a, z, status."""
    A, B, r, y_past, u_past, a_prev, u_max, w = p
    H = r.shape[0]
    s, we, wr = w.error_scale, w.error_weight, w.action_rate_weight
    # Row j: y_j + sum_i A[j,i] y_{j-i} - sum_l B[j,l] u_max a_{j+1-l} = past_j
    T_A = _banded_lower(A, 0)
    T_B = (_banded_lower(B, 1) * (u_max / s)).tocsc()
    c = _past_terms(A, B, y_past, u_past) / s
    main, off = _effort_diagonals(H, w.action_weight, wr)  # R: Hessian / 2 of effort
    R = sp.diags([off, main, off], [-1, 0, 1], shape=(H, H), format="csc")
    P = sp.block_diag([2.0 * R, sp.identity(H) * (2.0 * we)], format="csc")
    q = np.concatenate([np.zeros(H), -2.0 * we * (r / s)])
    q[0] -= 2.0 * wr * a_prev
    Aeq = sp.hstack([-T_B, T_A], format="csc")
    Ibox = sp.hstack([sp.identity(H), sp.csc_matrix((H, H))], format="csc")
    import clarabel

    Acl = sp.vstack([Aeq, Ibox, -Ibox], format="csc")
    bcl = np.concatenate([c, np.ones(H), np.ones(H)])
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = _TOL
    settings.tol_gap_rel = _TOL
    settings.tol_feas = _TOL
    settings.max_iter = 500
    cones = [clarabel.ZeroConeT(H), clarabel.NonnegativeConeT(2 * H)]
    sol = clarabel.DefaultSolver(
        sp.triu(P, format="csc"), q, Acl, bcl, cones, settings
    ).solve()
    status = str(sol.status)
    if sol.status != clarabel.SolverStatus.Solved:
        raise RuntimeError(
            f"Clarabel failed on the tracking QP: status {status} "
            f"(primal residual {sol.r_prim:.3g}, dual residual {sol.r_dual:.3g})"
        )
    x = np.asarray(sol.x, dtype=np.float64)
    x = _polish(P, q, Aeq, c, x, H)
    return x[:H], x[H:], status


# --------------------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------------------


def solve_tracking_qp(
    A_seq: ArrayLike,
    B_seq: ArrayLike,
    reference: ArrayLike,
    *,
    u_max: float = 10.0,
    error_scale: float = _W0.error_scale,
    error_weight: float = _W0.error_weight,
    action_weight: float = _W0.action_weight,
    action_rate_weight: float = _W0.action_rate_weight,
    y_past: ArrayLike | None = None,
    u_past: ArrayLike | None = None,
    a_prev: float = 0.0,
) -> TrackingQPSolution:
    r"""Minimise the env's tracking cost over a horizon, knowing plant and reference.

    How it is posed, solved and replayed: see the Notes of :mod:`baselines.optimal.qp`.

    Parameters
    ----------
    A_seq, B_seq : array_like, shape (H, na+1), (H, nb+1), or 1-D (every step)
        Monic A and delayed B (``B[:, 0] == 0``, m/V) polynomials in z^-1; row ``j``
        is the model producing ``y(k0+j+1)``.
    reference : array_like, shape (H,)
        ``r(k0+1) .. r(k0+H)`` (m).
    u_max : float, default 10.0
        Command at ``|a| = 1`` (V).
    error_scale, error_weight, action_weight, action_rate_weight : float
        ``s_e`` (m) and the weights ``w_e``, ``w_a``, ``w_r`` (>= 0); defaults those
        of :class:`eha_gym.core.task.RewardWeights`.
    y_past, u_past : array_like, optional
        ``[y(k0), y(k0-1), ...]`` (m, >= na values) and ``[u(k0-1), ...]`` (V, >= nb-1
        values); zeros if omitted.
    a_prev : float, default 0.0
        ``a_{k0-1}`` for the first action-rate term.

    Returns
    -------
    TrackingQPSolution
        Actions, voltages, positions and the recomputed cost.

    Raises
    ------
    ValueError
        For invalid shapes, polynomials, weights or scales.
    RuntimeError
        If the solver fails (naming its status), or the replay's cost disagrees.
    """
    A, B, r, yp, up = _check_inputs(A_seq, B_seq, reference, y_past, u_past)
    w = _check_weights(u_max, error_scale, error_weight, action_weight,
                       action_rate_weight)  # fmt: skip
    if not np.isfinite(a_prev):
        raise ValueError(f"a_prev must be finite, got {a_prev!r}")
    p = _Problem(A, B, r, yp, up, float(a_prev), float(u_max), w)
    a, z, status = _solve_sparse(p)
    return _replay(p, a, z, status, "clarabel")


def _check_weights(
    u_max: float,
    error_scale: float,
    error_weight: float,
    action_weight: float,
    action_rate_weight: float,
) -> RewardWeights:
    for name, val in (("u_max", u_max), ("error_scale", error_scale)):
        if not (np.isfinite(val) and val > 0):
            raise ValueError(f"{name} must be finite and > 0, got {val!r}")
    weights = (float(error_weight), float(action_weight), float(action_rate_weight))
    for name, val in zip(
        ("error_weight", "action_weight", "action_rate_weight"), weights, strict=True
    ):
        if not (np.isfinite(val) and val >= 0):
            raise ValueError(f"{name} must be finite and >= 0, got {val!r}")
    return RewardWeights(float(error_scale), *weights)


def _replay(
    p: _Problem,
    a: FloatArray,
    z: FloatArray,
    status: str,
    solver: str,
    stable: bool | None = None,
) -> TrackingQPSolution:
    """The solution of a solver's optimum, replayed through the plant.

    ``stable`` (of ``p.A``) is computed where not given.
    """
    A, B, r, y_past, u_past, a_prev, u_max, w = p
    # The solver's objective evaluated directly at its (a, z): 1/2 x'Px + q'x + const
    # loses ~|const| * eps to cancellation, which is large next to a small optimum.
    obj = _tracking_cost(a, z * w.error_scale, r, a_prev, w)
    a = np.clip(a, -1.0, 1.0)
    a = a.astype(np.float32).astype(np.float64)  # the env casts actions to float32
    modes = ["open-loop", "deadbeat"]
    if not (_is_stable(A) if stable is None else stable):
        modes.reverse()
    if np.any(B[:, 1] == 0.0):
        modes.remove("deadbeat")
    gap_tol = _CONSISTENCY_RTOL * abs(obj) + 1e-12
    found = []
    for mode in modes:
        targets = None if mode == "open-loop" else z * w.error_scale
        with np.errstate(all="ignore"):  # a diverging replay is detected just below
            y, acts, volts = _simulate(A, B, a, u_max, y_past, u_past, targets=targets)
            cost = _tracking_cost(acts, y, r, a_prev, w)
        if np.isfinite(cost) and abs(cost - obj) <= gap_tol:
            for arr in (acts, volts, y):
                arr.setflags(write=False)
            return TrackingQPSolution(acts, volts, y, cost, obj, status, solver, mode)
        found.append(f"{mode}: {cost:.10g}")
    raise RuntimeError(
        f"no replay of the solver's optimum (objective {obj:.10g}) reproduces its "
        f"cost within {_CONSISTENCY_RTOL:g} relative ({'; '.join(found)})"
        "; an open-loop unstable plant needs b1 != 0 and a minimum-phase B"
    )
