"""Polynomial (RST) pole-placement design for ARX plants in z^-1.

The plant is ``A(z^-1) y(k) = B(z^-1) u(k)`` with A monic and B carrying at
least one sample of delay (``B[0] = 0``). The controller is the two-degree-of-
freedom law of the paper (Eq. 11)::

    F(z^-1) u(k) = K_f r(k) - G(z^-1) y(k)

with F monic. The closed loop is ``y/r = K_f B / (A F + B G)``; choosing F and
G so that ``A F + B G = T`` (the Diophantine equation, Eqs. 12-14) places the
closed-loop poles at the roots of T, and ``K_f = T(1) / B(1)`` makes the static
gain one.

References
----------
.. [1] R. Ghazali, Y. M. Sam, M. F. Rahmat, K. Jusoff, Zulfatman and
   A. W. I. M. Hashim, "Self-tuning control of an electro-hydraulic actuator
   system", Int. J. Smart Sensing and Intelligent Systems 4(2), 2011.
.. [2] K. J. Astrom and B. Wittenmark, *Adaptive Control*, 2nd ed.,
   Addison-Wesley, 1995, Ch. 3 (indirect self-tuning, Diophantine equation).
.. [3] K. J. Astrom and B. Wittenmark, *Computer-Controlled Systems*, 3rd ed.,
   Prentice Hall, 1997, Secs. 5.2 and 9.4 (RST design, anti-windup).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from baselines.design.polynomials import as_poly, sylvester_matrix, trim_trailing

__all__ = [
    "DEFAULT_T1",
    "NotCoprimeError",
    "PolePlacementDesign",
    "RSTCoefficients",
    "anti_windup_polynomial",
    "design_pole_placement",
    "desired_polynomial",
    "feedforward_gain",
    "rst_step",
    "solve_diophantine",
]

FloatArray = npt.NDArray[np.float64]

#: The paper's desired closed-loop polynomial coefficient: T = 1 - 0.8 z^-1.
DEFAULT_T1: float = -0.8

_MONIC_TOL = 1e-12
_B1_MIN = 1e-12


class NotCoprimeError(ValueError):
    """A and B are (nearly) not coprime: the Diophantine system is ill-posed.

    Parameters
    ----------
    message : str
        Human-readable description, including the condition number.
    condition_number : float
        2-norm condition number of the Sylvester matrix (``inf`` if singular), kept
        as the attribute of that name.
    """

    def __init__(self, message: str, condition_number: float) -> None:
        super().__init__(message)
        self.condition_number = float(condition_number)


def _check_monic(p: FloatArray, name: str) -> None:
    if abs(p[0] - 1.0) > _MONIC_TOL:
        raise ValueError(f"{name} must be monic, got {name}[0]={float(p[0])!r}")


def _degree(p: FloatArray) -> int:
    return int(trim_trailing(p).size - 1)


def _roots(p: FloatArray) -> npt.NDArray[np.complex128]:
    """z-plane roots of ``p`` in z^-1 (leading zeros, a delay, stripped first)."""
    nz = np.flatnonzero(p)
    if nz.size == 0:
        raise ValueError(f"p must not be identically zero, got {p.tolist()}")
    return np.asarray(np.roots(p[nz[0] :]), dtype=np.complex128)


def _check_diophantine(
    A: npt.ArrayLike, B: npt.ArrayLike, T: npt.ArrayLike, cond_max: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Validate the Diophantine equation's data (ValueError naming the bad value)."""
    A_ = as_poly(A, "A")
    B_ = as_poly(B, "B")
    T_ = as_poly(T, "T")
    _check_monic(A_, "A")
    _check_monic(T_, "T")
    if A_.size < 2:
        raise ValueError(f"A must have degree >= 1, got A={A_.tolist()}")
    if B_[0] != 0.0:
        raise ValueError(
            "B must carry at least one sample of delay (B[0] == 0), "
            f"got B[0]={float(B_[0])!r}"
        )
    if not np.any(B_ != 0.0):
        raise ValueError(f"B must not be identically zero, got B={B_.tolist()}")
    if not (np.isfinite(cond_max) and cond_max >= 1.0):
        raise ValueError(f"cond_max must be finite and >= 1, got {cond_max!r}")
    return A_, B_, T_


def _solve_diophantine(
    A: npt.ArrayLike,
    B: npt.ArrayLike,
    T: npt.ArrayLike,
    cond_max: float,
) -> tuple[FloatArray, FloatArray, float]:
    """Solve ``A F + B G = T``; also return cond(M). See solve_diophantine."""
    A_, B_, T_ = _check_diophantine(A, B, T, cond_max)
    n, m = A_.size - 1, B_.size - 1
    dF, dG = m - 1, n - 1
    M = sylvester_matrix(A_, B_, dF, dG)
    N = M.shape[0]
    deg_T = _degree(T_)
    if deg_T > N:
        raise ValueError(
            f"deg T = {deg_T} is too high: the design can place at most "
            f"deg A + deg F = {N} poles (T={T_.tolist()})"
        )
    rhs = np.zeros(N)
    rhs[: min(N, T_.size - 1)] += T_[1 : N + 1]
    rhs[: min(N, n)] -= A_[1 : N + 1]

    try:
        cond = float(np.linalg.cond(M))
    except np.linalg.LinAlgError as e:  # pragma: no cover - SVD failure
        raise NotCoprimeError(
            f"A and B are (nearly) not coprime: cond(Sylvester) could not be "
            f"computed ({e})",
            float("inf"),
        ) from e
    if not np.isfinite(cond) or cond > cond_max:
        raise NotCoprimeError(
            "A and B are (nearly) not coprime: "
            f"cond(Sylvester) = {cond:.3g} exceeds {cond_max:.3g}",
            cond,
        )
    try:
        x = np.linalg.solve(M, rhs)
    except np.linalg.LinAlgError as e:
        raise NotCoprimeError(
            f"A and B are (nearly) not coprime: cond(Sylvester) = {cond:.3g}, "
            f"solve failed ({e})",
            cond,
        ) from e
    F = np.concatenate(([1.0], x[:dF]))
    G = np.array(x[dF:], dtype=np.float64)
    return F, G, cond


def solve_diophantine(
    A: npt.ArrayLike,
    B: npt.ArrayLike,
    T: npt.ArrayLike,
    *,
    cond_max: float = 1e10,
) -> tuple[FloatArray, FloatArray]:
    """Solve the Diophantine equation ``A F + B G = T`` with F monic.

    Parameters
    ----------
    A : array_like, shape (n + 1,)
        Plant denominator in z^-1, monic (``A[0] == 1`` within 1e-12), n >= 1.
    B : array_like, shape (m + 1,)
        Plant numerator in z^-1 including its delay: ``B[0] == 0``. Its degree
        m counts the delay (``B = [0, b1, b2, b3]`` has m = 3).
    T : array_like, shape (p + 1,)
        Desired closed-loop characteristic polynomial, monic, with
        ``p <= deg A + deg F``. Roots not given by T are placed at the origin.
    cond_max : float, default 1e10
        Largest accepted 2-norm condition number of the Sylvester matrix.

    Returns
    -------
    F : numpy.ndarray of float64, shape (m,)
        ``[1, f1, ..., f_{m-1}]`` (the minimum-degree solution).
    G : numpy.ndarray of float64, shape (n,)
        ``[g0, g1, ..., g_{n-1}]``.

    Raises
    ------
    NotCoprimeError
        If cond(M) exceeds ``cond_max`` or M is singular: A and B share (nearly)
        a root. The condition number is in the message and in
        ``.condition_number``.
    ValueError
        If A or T is not monic, B has no delay or is zero, a coefficient is not
        finite, or T's degree is too high.

    Notes
    -----
    Writing ``F = 1 + f1 z^-1 + ...`` the equation becomes linear,
    ``M [f1..f_degF, g0..g_degG]' = T - A`` (coefficients of z^-1..z^-N), with
    M the Sylvester matrix of :func:`baselines.design.polynomials.sylvester_matrix`,
    square of size ``n + m - 1`` and singular exactly when A and B have a common
    root [2]_. For the paper's
    plant this is the 5x5 system of Eq. 14, with the ``b1`` entry of its third
    row that the paper drops (see docs/PAPER_NOTES.md).

    References
    ----------
    .. [1] Ghazali et al. (2011), Eqs. 12-14.
    .. [2] Astrom and Wittenmark, *Adaptive Control*, 2nd ed., Sec. 3.2.

    Examples
    --------
    >>> A = [1, -1.841, 0.9311, -0.08952]
    >>> B = [0, 0.01176, -0.01463, 0.00589]
    >>> F, G = solve_diophantine(A, B, [1, -0.8])
    >>> np.round(F, 4)
    array([ 1.    , -3.1728,  2.3199])
    >>> np.round(G, 2)
    array([ 358.31, -327.38,   35.26])
    """
    F, G, _ = _solve_diophantine(A, B, T, cond_max)
    return F, G


def feedforward_gain(B: npt.ArrayLike, T: npt.ArrayLike) -> float:
    """Feedforward gain ``K_f = T(1) / B(1)`` for unit closed-loop static gain.

    Parameters
    ----------
    B : array_like, shape (m + 1,)
        Plant numerator in z^-1.
    T : array_like, shape (p + 1,)
        Closed-loop characteristic polynomial.

    Returns
    -------
    float
        K_f (units of command per unit of reference; V/m here).

    Raises
    ------
    ValueError
        If ``|B(1)| < 1e-12`` (the plant has no static gain to invert).

    Notes
    -----
    With ``A F + B G = T`` the closed loop is ``y/r = K_f B / T``, whose value
    at z = 1 is one for this K_f (paper, after Eq. 12).

    Examples
    --------
    >>> round(feedforward_gain([0, 0.01176, -0.01463, 0.00589], [1, -0.8]), 3)
    66.225
    """
    B_ = as_poly(B, "B")
    T_ = as_poly(T, "T")
    B1 = float(np.sum(B_))
    if abs(B1) < _B1_MIN:
        raise ValueError(
            f"B(1) = {float(B1)!r} is too close to zero (|B(1)| < {_B1_MIN:g}): "
            "no finite feedforward gain T(1)/B(1)"
        )
    return float(np.sum(T_)) / B1


def desired_polynomial(t1: float = DEFAULT_T1) -> FloatArray:
    """Desired closed-loop polynomial ``T = 1 + t1 z^-1``.

    Parameters
    ----------
    t1 : float, default -0.8
        The paper's choice: one pole at 0.8, the rest at the origin.

    Returns
    -------
    numpy.ndarray of float64, shape (2,)

    Raises
    ------
    ValueError
        If ``t1`` is not finite or ``|t1| >= 1``.

    Examples
    --------
    >>> desired_polynomial()
    array([ 1. , -0.8])
    """
    t1f = float(t1)
    if not (np.isfinite(t1f) and abs(t1f) < 1.0):
        raise ValueError(
            f"t1 must be finite with |t1| < 1 (a stable pole), got {t1f!r}"
        )
    return np.array([1.0, t1f])


class RSTCoefficients(NamedTuple):
    """Plain-float coefficients of ``F u(k) = K_f r(k) - G y(k)`` for :func:`rst_step`.

    Attributes
    ----------
    F : tuple of float
        ``(1, f1, ..., f_degF)``.
    G : tuple of float
        ``(g0, ..., g_degG)``.
    Kf : float
        Feedforward gain.
    """

    F: tuple[float, ...]
    G: tuple[float, ...]
    Kf: float


def _readonly(a: npt.ArrayLike, name: str) -> FloatArray:
    arr = as_poly(a, name).copy()
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class PolePlacementDesign:
    """An RST pole-placement design ``F u = K_f r - G y`` for the model (A, B).

    Parameters
    ----------
    A, B, T : array_like
        Design model (A monic, B with its delay) and desired closed-loop
        polynomial (monic).
    F : array_like
        Monic controller denominator; ``F = (1 - z^-1) F1`` when ``integral``.
    G : array_like
        Feedback polynomial.
    Kf : float
        Feedforward gain ``T(1) / B(1)``.
    integral : bool
        Whether F contains the integrator ``1 - z^-1``.
    condition_number : float, default 1.0
        cond of the Sylvester matrix that was solved (for supervision).

    Notes
    -----
    Arrays are stored as read-only float64 copies. Build designs with
    :func:`design_pole_placement`.
    """

    A: FloatArray
    B: FloatArray
    T: FloatArray
    F: FloatArray
    G: FloatArray
    Kf: float
    integral: bool
    condition_number: float = field(default=1.0)

    def __post_init__(self) -> None:
        for name in ("A", "B", "T", "F", "G"):
            object.__setattr__(self, name, _readonly(getattr(self, name), name))
        kf = float(self.Kf)
        if not np.isfinite(kf):
            raise ValueError(f"Kf must be finite, got {kf!r}")
        object.__setattr__(self, "Kf", kf)
        object.__setattr__(self, "integral", bool(self.integral))
        object.__setattr__(self, "condition_number", float(self.condition_number))
        _check_monic(self.F, "F")

    def control_law_coefficients(self) -> RSTCoefficients:
        """Coefficients as plain floats, ready for :func:`rst_step`.

        Returns
        -------
        RSTCoefficients
            ``(F, G, Kf)``, so ``rst_step(*design.control_law_coefficients(), ...)``.
        """
        return RSTCoefficients(
            tuple(float(c) for c in self.F), tuple(float(c) for c in self.G), self.Kf
        )


def design_pole_placement(
    A: npt.ArrayLike,
    B: npt.ArrayLike,
    T: npt.ArrayLike | None = None,
    *,
    integral: bool = False,
    cond_max: float = 1e10,
) -> PolePlacementDesign:
    """Pole-placement (RST) design for the model ``A y = B u``.

    Parameters
    ----------
    A : array_like, shape (n + 1,)
        Model denominator in z^-1, monic.
    B : array_like, shape (m + 1,)
        Model numerator in z^-1 with ``B[0] == 0`` (delay).
    T : array_like, optional
        Desired closed-loop polynomial, monic. Default ``[1, -0.8]`` (the
        paper: t1 = -0.8).
    integral : bool, default False
        Impose ``F = (1 - z^-1) F1`` (integral action).
    cond_max : float, default 1e10
        Passed to :func:`solve_diophantine`.

    Returns
    -------
    PolePlacementDesign

    Raises
    ------
    NotCoprimeError
        If A and B (with integral action: ``A (1 - z^-1)`` and B, i.e. also
        when B(1) = 0) are nearly not coprime.
    ValueError
        As :func:`solve_diophantine` and :func:`feedforward_gain`.

    Notes
    -----
    Without integral action: ``A F + B G = T`` with deg F = m - 1,
    deg G = n - 1 (5x5 for the paper's plant, Eq. 14 corrected), and
    ``K_f = T(1)/B(1)``.

    With integral action: solve ``(A (1 - z^-1)) F1 + B G = T`` with
    deg F1 = m - 1 and deg G = n (6x6 here), then ``F = (1 - z^-1) F1``. Since
    F(1) = 0, ``K_f = T(1)/B(1) = G(1)`` and the static gain is one on any plant
    the loop stabilises. The extra closed-loop pole is placed at the origin unless
    T specifies it.

    References
    ----------
    .. [1] Ghazali et al. (2011), Eqs. 11-14.
    .. [2] Astrom and Wittenmark, *Computer-Controlled Systems*, 3rd ed.,
       Sec. 5.2 (integral action through the Diophantine equation).

    Examples
    --------
    >>> d = design_pole_placement([1, -1.841, 0.9311, -0.08952],
    ...                           [0, 0.01176, -0.01463, 0.00589])
    >>> round(d.Kf, 3)
    66.225
    >>> d_i = design_pole_placement([1, -1.841, 0.9311, -0.08952],
    ...                             [0, 0.01176, -0.01463, 0.00589], integral=True)
    >>> abs(float(np.sum(d_i.F))) < 1e-9
    True
    """
    A_ = as_poly(A, "A")
    B_ = as_poly(B, "B")
    T_ = desired_polynomial() if T is None else as_poly(T, "T")
    _check_monic(A_, "A")
    if integral:
        A_int = np.convolve(A_, [1.0, -1.0])
        F1, G, cond = _solve_diophantine(A_int, B_, T_, cond_max)
        F = np.convolve([1.0, -1.0], F1)
    else:
        F, G, cond = _solve_diophantine(A_, B_, T_, cond_max)
    Kf = feedforward_gain(B_, T_)
    return PolePlacementDesign(
        A=A_, B=B_, T=T_, F=F, G=G, Kf=Kf, integral=integral, condition_number=cond
    )


def anti_windup_polynomial(
    design: PolePlacementDesign, A_aw: npt.ArrayLike | None = None
) -> FloatArray:
    """Anti-windup polynomial ``A_aw`` for :func:`rst_step`, validated.

    Parameters
    ----------
    design : PolePlacementDesign
        The design whose F fixes the degree.
    A_aw : array_like, shape (deg F + 1,), optional
        Monic, stable (all z-plane roots strictly inside the unit circle), of
        F's degree. Default ``[1, 0, ..., 0]`` (all roots at the origin).

    Returns
    -------
    numpy.ndarray of float64, shape (deg F + 1,)

    Raises
    ------
    ValueError
        If ``A_aw`` is not monic, has the wrong length, or is not stable.

    Notes
    -----
    The law ``A_aw v = K_f r - G y + (A_aw - F) u``, ``u = sat(v)`` equals
    ``F u = K_f r - G y`` when nothing saturates, for any monic A_aw [1]_.
    The default, the deadbeat observer (the paper's observer poles are all at the
    origin), reduces the law to ``v(k) = K_f r(k) - G y(k) - sum_i f_i u(k-i)``
    over the *applied* commands, so v stays bounded whenever y does (docs/DESIGN.md
    compares other roots).

    References
    ----------
    .. [1] Astrom and Wittenmark, *Computer-Controlled Systems*, 3rd ed.,
       Sec. 9.4 (anti-windup for the general RST controller).

    Examples
    --------
    >>> d = design_pole_placement([1, -1.841, 0.9311, -0.08952],
    ...                           [0, 0.01176, -0.01463, 0.00589])
    >>> anti_windup_polynomial(d)
    array([1., 0., 0.])
    """
    nF = design.F.size
    if A_aw is None:
        out = np.zeros(nF)
        out[0] = 1.0
        return out
    P = as_poly(A_aw, "A_aw")
    _check_monic(P, "A_aw")
    if P.size != nF:
        raise ValueError(
            f"A_aw must have F's degree {nF - 1} (length {nF}), got length {P.size}"
        )
    if P.size > 1:
        r = np.abs(_roots(P))
        if r.size and np.max(r) >= 1.0:
            raise ValueError(
                f"A_aw must be stable (all roots inside the unit circle), got root "
                f"moduli {np.round(r, 6).tolist()} for A_aw={P.tolist()}"
            )
    return P


#: Floats, or arrays whose first axis is the coefficient index (one column per env).
Columns = Sequence[Any] | npt.NDArray[np.float64]


def rst_step(
    F: Columns,
    G: Columns,
    Kf: Any,
    r: Any,
    y_hist: Columns,
    u_hist: Columns,
    v_hist: Columns,
    *,
    u_max: float | None = None,
    A_aw: Sequence[float] | None = None,
) -> tuple[Any, Any]:
    """One sample of the RST law, plain or in anti-windup form.

    Every argument is indexed on its first axis only, so each entry may be a float
    (one controller) or an array of shape (n,) (n controllers, one column each, as
    :func:`eha_gym.core.dynamics.arx_output`): one law for single and batched use.

    Parameters
    ----------
    F : sequence, length nF + 1
        Monic controller denominator ``(1, f1, ..., f_nF)``.
    G : sequence, length nG + 1
        Feedback polynomial ``(g0, ..., g_nG)``.
    Kf : float or ndarray
        Feedforward gain.
    r : float or ndarray
        Reference r(k) [m].
    y_hist : sequence, length >= nG + 1
        ``[y(k), y(k-1), ...]`` (measured output [m], newest first).
    u_hist : sequence, length >= nF (only read when ``A_aw`` is given)
        ``[u(k-1), u(k-2), ...]``: past *applied* (saturated) commands [V].
    v_hist : sequence, length >= nF
        ``[v(k-1), v(k-2), ...]``: past controller outputs before saturation.
    u_max : float, optional
        Saturation limit, ``|u| <= u_max`` [V]; None for none.
    A_aw : sequence of float, length nF + 1, optional
        Monic, stable anti-windup polynomial (see :func:`anti_windup_polynomial`;
        not re-validated here, for speed).

    Returns
    -------
    u : float or ndarray
        Applied command ``sat(v(k))``.
    v : float or ndarray
        Controller output before saturation, v(k).

    Notes
    -----
    Plain form (``A_aw`` None): ``F v = K_f r - G y``, ``u = sat(v)`` (the
    anti-windup form with ``A_aw = F``); anti-windup form: see
    :func:`anti_windup_polynomial`.

    Examples
    --------
    >>> rst_step((1.0, -0.5), (2.0,), 1.0, 1.0, [0.25], [0.0], [0.5])
    (0.75, 0.75)
    """
    acc = Kf * r
    for j in range(len(G)):
        acc = acc - G[j] * y_hist[j]
    if A_aw is None:
        for i in range(1, len(F)):
            acc = acc - F[i] * v_hist[i - 1]
    else:
        for i in range(1, len(F)):
            acc = acc + ((A_aw[i] - F[i]) * u_hist[i - 1] - A_aw[i] * v_hist[i - 1])
    lo = None if u_max is None else -u_max
    return _saturate(acc, lo, u_max), (
        acc if isinstance(acc, np.ndarray) else float(acc)
    )


def _saturate(v: Any, lo: float | None, hi: float | None) -> Any:
    """``v`` clipped to ``[lo, hi]`` (None: no bound); a float or an array."""
    if isinstance(v, np.ndarray):
        return np.clip(v, lo, hi)
    u = float(v)
    if hi is not None and u > hi:
        return float(hi)
    if lo is not None and u < lo:
        return float(lo)
    return u
