r"""The per-sample re-design of the self-tuning controller, for one estimate or many.

:class:`SylvesterDesigner` gives the numbers of
:func:`baselines.design.pole_placement.design_pole_placement` for third-order
estimates ``A = [1, a1, a2, a3]``, ``B = [0, b1, b2, b3]``: the same Sylvester system,
the same LAPACK ``dgesv`` solve of its right-hand side, the same acceptance rule
``cond_2(M) <= cond_max``, without the general path's input validation and without an
SVD every sample. One algorithm serves one estimate (:meth:`SylvesterDesigner.solve`,
on Python floats: the single controller's loop) and a stack of estimates
(:meth:`SylvesterDesigner.solve_rows`, on arrays: the batched controller); the
acceptance test (:func:`weyl_certified`), the reference bound
(:func:`inverse_reference`) and the law's assembly (:func:`law_from_solution`) are
written once for floats and arrays.

Acceptance, in three tiers:

1. Weyl's inequality for singular values,
   ``|sigma_i(M) - sigma_i(M_ref)| <= ||M - M_ref||_2 <= ||M - M_ref||_F``: with the
   singular-value bounds of a reference matrix (an earlier estimate's) and
   ``delta = ||M - M_ref||_F`` (cheap: each ``a_i`` sits ``deg F`` times in M, each
   ``b_i`` ``deg G + 1`` times),

   .. math:: \operatorname{cond}(M) \le \frac{\sigma_1^{ref} + \delta}
             {\sigma_n^{ref} - \delta} \le \frac{\text{cond\_max}}{1 + 10^{-3}}

   accepts without further work.
2. Otherwise the inverse (``M X = I``) bounds ``cond_2(M) <= ||M||_F ||M^-1||_F`` (at
   most n times too large) and gives the next reference (``sigma_1 <= ||M||_F``,
   ``sigma_n >= 1 / ||M^-1||_F``).
3. Only where that bound cannot accept is ``cond(M)`` computed exactly as
   ``design_pole_placement`` computes it (SVD), and decides.

Every tier accepts only matrices with ``cond_2(M) <= cond_max``, and the exact test
decides wherever the bounds cannot, so the outcome is that of the general path.
Wherever the general path must decide (rejection, singular or non-finite solve) the
row comes back not ok: the caller then calls ``design_pole_placement``, which raises
with its usual message.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.lapack import dgesv

from baselines.design.polynomials import sylvester_matrix, trim_trailing

__all__ = [
    "FAST_COND_MAX",
    "SylvesterDesigner",
    "inverse_reference",
    "law_from_solution",
    "weyl_certified",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
#: ``(F, G, K_f)`` of one design, floats.
Law = tuple[tuple[float, ...], tuple[float, ...], float]

#: Largest ``cond_max`` certified by the bounds; above it rounding of the singular
#: values matters and every sample takes the general path.
FAST_COND_MAX = 1e12
#: Relative safety margin of the certificates (the exact test decides inside it).
_MARGIN = 1e-3
#: Relative slack on the bounds of tier 2 (rounding of the norms).
_BOUND_SLACK = 1e-9


def weyl_certified(
    c: Sequence[Any],
    ref_c: Sequence[Any],
    smax: Any,
    smin: Any,
    na: int,
    weights: tuple[float, float],
    accept: float,
) -> Any:
    """Tier 1: True where Weyl's inequality certifies ``cond(M) <= accept``.

    Floats (one estimate) or arrays of shape (m,) (one entry per estimate).

    Parameters
    ----------
    c, ref_c : sequence of length na + 3
        Estimate-dependent entries of M (``[A[1..na], B[1..3]]``) and the reference's.
    smax, smin : float or ndarray
        Bounds ``sigma_1 <= smax``, ``sigma_n >= smin`` of the reference (NaN: none).
    na : int
        Number of A coefficients in ``c``.
    weights : (float, float)
        How often each A and each B coefficient sits in M (``deg F``, ``deg G + 1``).
    accept : float
        Largest certified condition number.

    Returns
    -------
    bool or ndarray of bool
    """
    da: Any = 0.0
    db: Any = 0.0
    for i in range(len(c)):
        d = c[i] - ref_c[i]
        if i < na:
            da = da + d * d
        else:
            db = db + d * d
    w = weights[0] * da + weights[1] * db
    # Plus the rounding of the reference's singular values (~n eps sigma_1).
    delta = (np.sqrt(w) if isinstance(w, np.ndarray) else math.sqrt(w)) + 1e-13 * smax
    lo = smin - delta
    return (lo > 0.0) & (smax + delta <= accept * lo)


def inverse_reference(
    M: FloatArray, X: FloatArray, accept: float
) -> tuple[Any, Any, Any]:
    """Tier 2 from ``X = M^-1``: ``(ok, smax, smin)``, for one matrix or a stack.

    ``ok`` where ``||M||_F ||M^-1||_F <= accept`` (so ``cond_2(M) <= accept``);
    ``smax``, ``smin`` bound the singular values of M (the next reference). Shapes
    ``(n, n)`` or ``(m, n, n)``; returns floats or arrays of shape (m,).
    """
    inv2 = np.einsum("...ij,...ij->...", X, X)
    nM2 = np.einsum("...ij,...ij->...", M, M)
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        ok = nM2 * inv2 <= accept * accept
        smax = np.sqrt(nM2) * (1.0 + _BOUND_SLACK)
        smin = (1.0 - _BOUND_SLACK) / np.sqrt(inv2)
    return ok, smax, smin


def law_from_solution(
    x: Sequence[Any], b: Sequence[Any], dF: int, integral: bool, T1: float
) -> tuple[tuple[Any, ...], tuple[Any, ...], Any]:
    """``(F, G, K_f)`` from the Sylvester solution ``x = [f_1..f_dF, g_0..]``.

    Floats or arrays of one shape (m,) per entry; ``b = [b1, b2, b3]``; ``T1 = T(1)``.
    With ``integral`` the solution is F1 of ``F = (1 - z^-1) F1``.
    """
    if integral:
        F1 = [1.0, *x[:dF]]
        F = (1.0, *(F1[i] - F1[i - 1] for i in range(1, dF + 1)), -F1[dF])
    else:
        F = (1.0, *x[:dF])
    B1 = 0.0 + b[0] + b[1] + b[2]  # eval_at_one(B): numpy's order of summation
    return F, tuple(x[dF:]), T1 / B1


def _solve_stack(M: FloatArray, R: FloatArray) -> tuple[FloatArray, BoolArray]:
    """``np.linalg.solve`` on a stack; rows with a singular matrix come back False."""
    try:
        X: FloatArray = np.asarray(np.linalg.solve(M, R), dtype=np.float64)
        return X, np.ones(len(M), dtype=bool)
    except np.linalg.LinAlgError:  # one singular matrix fails the whole stack
        X = np.zeros(R.shape)
        good = np.ones(len(M), dtype=bool)
        for i in range(len(M)):
            try:
                X[i] = np.linalg.solve(M[i], R[i])
            except np.linalg.LinAlgError:
                good[i] = False
        return X, good


class SylvesterDesigner:
    """Per-sample pole-placement re-design for third-order estimates.

    Parameters
    ----------
    T : array_like
        Desired closed-loop polynomial (validated by the caller's initial design).
    integral : bool
        Solve for ``A (1 - z^-1)`` and multiply F by ``1 - z^-1``.
    cond_max : float
        Largest accepted 2-norm condition number of the Sylvester matrix M.
    n_rows : int, optional
        Number of estimates of :meth:`solve_rows` (their references are kept per
        row). None: one estimate, :meth:`solve`.

    Attributes
    ----------
    usable : bool
        False where the general path must decide every sample (``deg T`` too high
        for the fixed degrees, or ``cond_max`` outside ``[1, FAST_COND_MAX]``).
    n_svd : int
        Exact condition tests done (tier 3), for diagnostics.

    Examples
    --------
    >>> d = SylvesterDesigner([1.0, -0.8], False, 1e8)
    >>> F, G, Kf = d.solve([-1.8, 0.9, -0.1, 0.01, -0.01, 0.006])
    >>> len(F), len(G)
    (3, 3)
    """

    def __init__(
        self, T: Any, integral: bool, cond_max: float, n_rows: int | None = None
    ) -> None:
        self.integral = bool(integral)
        na = 4 if self.integral else 3  # degree of the A of the Diophantine equation
        self.na = na
        self.dF, self.dG = 2, na - 1  # deg B - 1, deg A - 1
        n = self.size = na + 2
        T_ = np.asarray(T, dtype=np.float64)
        cm = float(cond_max)
        deg_T = int(trim_trailing(T_).size - 1)
        self.usable = deg_T <= n and math.isfinite(cm) and 1.0 <= cm <= FAST_COND_MAX
        self.cond_max = cm
        self.accept = cm / (1.0 + _MARGIN)
        self.T = T_
        Tp = np.zeros(n + 1)
        Tp[: min(T_.size, n + 1)] = T_[: n + 1]
        self._t = Tp[1:].tolist()
        self._t_arr = Tp[1:]
        self._T1 = float(np.sum(T_))  # eval_at_one(T)
        self._weights = (float(self.dF), float(self.dG + 1))
        self._layout()
        self.n_svd = 0
        self.n_rows = n_rows
        self._ref: tuple[list[float], float, float] | None = None
        if n_rows is not None:
            self._ref_c = np.zeros((n_rows, na + 3))
            self._ref_smax = np.full(n_rows, np.nan)
            self._ref_smin = np.full(n_rows, np.nan)

    def _layout(self) -> None:
        """Where the entries ``c = [A[1..na], B[1..3]]`` sit in M.

        ``M[k-1, i-1] = A[k-i]`` (f_i, i = 1..dF), ``M[k-1, dF+j] = B[k-j]`` (g_j): the
        layout of :func:`baselines.design.polynomials.sylvester_matrix`.
        """
        n, na = self.size, self.na
        M = np.zeros((n, n))
        dst: list[int] = []
        src: list[int] = []
        for i in range(1, self.dF + 1):
            M[i - 1, i - 1] = 1.0  # A[0]
            for j in range(1, na + 1):
                dst.append((i - 1 + j) * n + (i - 1))
                src.append(j - 1)
        for jg in range(self.dG + 1):
            for j in range(1, 4):
                dst.append((jg + j - 1) * n + self.dF + jg)
                src.append(na + j - 1)
        self._M = M  # the single estimate's matrix, rewritten in place
        self._Mflat = M.reshape(-1)
        self._dst = np.array(dst)
        self._pick = operator.itemgetter(*src)
        # Stacks: M = ext[:, gather] with ext = [c, 0, 1], one take per stack.
        nc = na + 3
        gather = np.where(M.reshape(-1) == 1.0, nc + 1, nc)
        gather[self._dst] = src
        self._gather = gather
        self._eye = np.eye(n)

    def entries(self, th: Sequence[Any]) -> list[Any]:
        """``c = [A[1..na], B[1..3]]`` for ``th = [a1, a2, a3, b1, b2, b3]``.

        Floats or arrays (one shape); with integral action A is ``A (1 - z^-1)``.
        """
        a1, a2, a3, b1, b2, b3 = th
        if self.integral:  # np.convolve(A, [1, -1])[1:]
            return [a1 - 1.0, a2 - a1, a3 - a2, -a3, b1, b2, b3]
        return [a1, a2, a3, b1, b2, b3]

    def sylvester(self, th: Sequence[float]) -> FloatArray:
        """The Sylvester matrix of the design for ``th`` (general code path)."""
        A = np.r_[1.0, th[:3]]
        if self.integral:
            A = np.convolve(A, [1.0, -1.0])
        return sylvester_matrix(A, np.r_[0.0, th[3:]], self.dF, self.dG)

    # ------------------------------------------------------------ one estimate
    def solve(self, th: list[float]) -> Law | None:
        """``(F, G, K_f)`` for one estimate ``[a1, ..., b3]`` (floats), or None."""
        c = self.entries(th)
        self._Mflat[self._dst] = self._pick(c)
        ref = self._ref
        if ref is None or not weyl_certified(
            c, ref[0], ref[1], ref[2], self.na, self._weights, self.accept
        ):
            got = self._new_reference()
            if got is None:
                return None
            self._ref = (c, got[0], got[1])
        t, na = self._t, self.na
        rhs = [t[i] - c[i] for i in range(na)] + t[na:]
        _, _, x, info = dgesv(self._M, rhs)
        if info != 0:
            return None
        xl: list[float] = x.tolist()
        if not math.isfinite(sum(xl)):
            return None
        F, G, Kf = law_from_solution(xl, th[3:], self.dF, self.integral, self._T1)
        return F, G, Kf

    def _new_reference(self) -> tuple[float, float] | None:
        """Tiers 2 and 3 for the single estimate's M: its bounds, or None (rejected)."""
        _, _, X, info = dgesv(self._M, self._eye)
        if info == 0:
            ok, smax, smin = inverse_reference(self._M, X, self.accept)
            if ok:
                return float(smax), float(smin)
        try:
            sv = np.linalg.svd(self._M, compute_uv=False)
        except np.linalg.LinAlgError:
            return None
        self.n_svd += 1
        s0, s1 = float(sv[0]), float(sv[-1])
        # s[0] / s[-1] is np.linalg.cond(M), design_pole_placement's test.
        if not (s1 > 0.0 and s0 / s1 <= self.cond_max) or info != 0:
            return None
        return s0, s1

    # ------------------------------------------------------------ many estimates
    def forget(self, rows: Any) -> None:
        """Drop the references of ``rows`` (their next sample takes tier 2)."""
        self._ref_smax[rows] = np.nan
        self._ref_smin[rows] = np.nan

    def solve_rows(
        self, idx: NDArray[np.intp], th: FloatArray
    ) -> tuple[BoolArray, list[Any], list[Any], FloatArray]:
        """Designs for the rows ``idx`` with estimates ``th`` (m, 6), physical units.

        Returns ``(ok, F, G, Kf)``: ``F`` and ``G`` lists of (m,) columns (F[0] the
        float 1.0), ``Kf`` shape (m,); ``ok`` False where the general path must decide.
        """
        if self.n_rows is None:
            raise ValueError("solve_rows needs a designer built with n_rows")
        cols = self.entries(list(th.T))
        m, n, nc = len(idx), self.size, len(cols)
        ext = np.empty((m, nc + 2))
        for i, col in enumerate(cols):
            ext[:, i] = col
        ext[:, nc] = 0.0
        ext[:, nc + 1] = 1.0
        M = ext.take(self._gather, axis=1).reshape(m, n, n)
        with np.errstate(invalid="ignore"):
            cert = weyl_certified(
                cols,
                list(self._ref_c[idx].T),
                self._ref_smax[idx],
                self._ref_smin[idx],
                self.na,
                self._weights,
                self.accept,
            )
        rhs = np.broadcast_to(self._t_arr, (m, n)).copy()
        rhs[:, : self.na] -= ext[:, : self.na]
        xr, ok = _solve_stack(M, rhs[:, :, None])
        if not cert.all():
            r = np.flatnonzero(~cert)
            ok[r] &= self._new_references(idx[r], M[r], ext[r, :nc])
        x = xr[:, :, 0]
        ok &= np.isfinite(x).all(axis=1)
        F, G, Kf = law_from_solution(
            list(x.T), list(th[:, 3:].T), self.dF, self.integral, self._T1
        )
        return ok, list(F), list(G), np.asarray(Kf, dtype=np.float64)

    def _new_references(
        self, rows: NDArray[np.intp], M: FloatArray, c: FloatArray
    ) -> BoolArray:
        """Tiers 2 and 3 for a stack; set the references of the accepted rows."""
        X, good = _solve_stack(M, np.broadcast_to(self._eye, M.shape))
        ok, smax, smin = inverse_reference(M, X, self.accept)
        ok &= good
        hard = np.flatnonzero(~ok)
        if hard.size:  # the exact test of design_pole_placement: cond by SVD
            self.n_svd += hard.size
            sv = np.linalg.svd(M[hard], compute_uv=False)
            s0, s1 = sv[:, 0], sv[:, -1]
            with np.errstate(divide="ignore", invalid="ignore"):
                fine = (s1 > 0.0) & (s0 / s1 <= self.cond_max) & good[hard]
            ok[hard] = fine
            smax[hard], smin[hard] = s0, s1
        acc = rows[ok]
        self._ref_c[acc] = c[ok]
        self._ref_smax[acc] = smax[ok]
        self._ref_smin[acc] = smin[ok]
        return ok
