"""The physics of ``EHA-Physical-v1``: pure functions on floats, compiled by numba.

State (``NX = 7``, index: meaning, unit)::

    0  y    rod position (0 = fully retracted; the stops are at 0 and L)  m
    1  v    rod velocity                                                  m/s
    2  m_a  oil in the cap-side chamber, as volume at atmospheric pressure m^3
    3  m_b  oil in the rod-side chamber, likewise                         m^3
    4  s    spool position, normalised (+-1 full opening)                 -
    5  z    output of the valve's hysteresis (play operator), normalised  -
    6  y_f  position signal after the anti-aliasing filter                m

The equations (valve, chambers by mass continuity, relief valves, rod with Stribeck
friction and end stops, sensor filter) and the numerics (ROS2 with the analytic
Jacobian on a grid of ``substeps`` error-controlled sub-steps against :data:`TOL_Y`,
:data:`TOL_V`, :data:`TOL_P`) are those of docs/PHYSICAL.md ("Model", "Numerics").

Code: plain functions of floats and NamedTuples of floats, decorated with
:func:`eha_gym.core.jit.njit` (compiled where numba is installed, the same bits either
way: docs/DESIGN.md, "numba as written"). :func:`step` is one plant's period (the
single env calls it); :func:`rows` is the loop over the rows of a batch calling it (the
vector env and :func:`step_batch`), each row with the constants of its row of a table.

References
----------
.. [1] H. E. Merritt, *Hydraulic Control Systems*, Wiley, 1967.
.. [2] M. Jelali and A. Kroll, *Hydraulic Servo-systems: Modelling, Identification
   and Control*, Springer, 2003.
.. [3] J. G. Verwer, E. J. Spee, J. G. Blom and W. Hundsdorfer, "A second-order
   Rosenbrock method applied to photochemical dispersion problems", SIAM J. Sci.
   Comput. 20(4), 1999, pp. 1456-1480 (ROS2).

Examples
--------
>>> from eha_gym.core.hydraulics import HydraulicParams, initial_state
>>> p = HydraulicParams()
>>> c, vl = coefficients(p), valve(p)
>>> x = tuple(initial_state(p).tolist())  # at rest at 75 mm, 20 bar each side
>>> x1, impact, peak, pa, pb = step(c, vl, x, 1.0, 8, 0.05 / 8)  # 1 V for 50 ms
>>> bool(x1[0] > x[0]), impact  # the rod extends, far from the stops
(True, 0.0)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import lru_cache
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from eha_gym.core import jit
from eha_gym.core.hydraulic_params import P0, HydraulicParams
from eha_gym.core.jit import njit

__all__ = [
    "DEFAULT_SUBSTEPS",
    "GAMMA",
    "MAX_DEPTH",
    "NX",
    "Coefficients",
    "Forces",
    "Inverse3",
    "Valve",
    "blend",
    "chamber_pressures",
    "coefficients",
    "forces",
    "inverse3",
    "period",
    "pressure",
    "rates",
    "rates_jacobian",
    "ros2_update",
    "rows",
    "solve3",
    "spool_step",
    "step",
    "check_substeps",
    "step_batch",
    "step_rows",
    "substep",
    "TOL_P",
    "TOL_V",
    "TOL_Y",
    "table",
    "unpack",
    "valve",
]

NX = 7
"""Number of states of the rig (rod, chambers, spool, hysteresis, filter)."""

DEFAULT_SUBSTEPS = 8
"""ROS2 sub-steps per 50 ms control period (6.25 ms), each error-controlled
(:func:`period`); their accuracy: docs/PHYSICAL.md ("Numerics")."""

MAX_DEPTH = 8
"""Deepest halving of a sub-step by the error control (``h / 256``)."""

TOL_Y = 3e-5
"""Local error tolerance of the rod position per step, m."""

TOL_V = 3e-2
"""Local error tolerance of the rod velocity per step, m/s."""

TOL_P = 1.5e5
"""Local error tolerance of the chamber pressures per step, Pa (as the oil's error
``dm / m`` times the oil's bulk modulus)."""

GAMMA = 1.0 + 1.0 / math.sqrt(2.0)
"""ROS2's ``gamma = 1 + 1/sqrt(2)`` (Verwer et al. 1999): the L-stable choice."""


# --------------------------------------------------------------------------- constants


FloatArray = NDArray[np.float64]


def _as_state(x: ArrayLike) -> FloatArray:
    """``x`` as a finite float array of shape ``(..., NX)``; ValueError otherwise."""
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim < 1 or arr.shape[-1] != NX:
        raise ValueError(f"x must have shape (..., {NX}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"x must be finite, got {arr!r}")
    return arr


def _batch_inputs(x: ArrayLike, u: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """States ``x`` (..., NX) and commands ``u`` broadcast to ``x[..., 0]``, checked."""
    xa = _as_state(x)
    ua = np.asarray(u, dtype=np.float64)
    if not np.all(np.isfinite(ua)):
        raise ValueError(f"u must be finite, got {ua!r}")
    try:
        ua = np.broadcast_to(ua, xa.shape[:-1])
    except ValueError as e:
        raise ValueError(
            f"u of shape {ua.shape} does not broadcast to the batch {xa.shape[:-1]}"
        ) from e
    return xa, ua


def _param_list(params: Any) -> list[HydraulicParams]:
    """``[params]`` or ``list(params)`` (non-empty, all HydraulicParams)."""
    if isinstance(params, HydraulicParams):
        return [params]
    plist = list(params)
    if not plist or not all(isinstance(p, HydraulicParams) for p in plist):
        raise ValueError(
            "params must be a HydraulicParams or a non-empty sequence of them, "
            f"got {params!r}"
        )
    return plist


def check_substeps(dt: float, substeps: int) -> None:
    """Check a control period ``dt`` (s, finite > 0) and a sub-step count (int >= 1)."""
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt must be a finite positive number, got {dt!r}")
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)):
        raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
    if substeps < 1:
        raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")


class Coefficients(NamedTuple):
    """Flattened HydraulicParams: the numbers of :func:`rates` (floats)."""

    # geometry: areas (m^2), stroke (m), dead volumes (m^3)
    Aa: float
    Ab: float
    L: float
    V0a: float
    V0b: float
    ib: float  # 1 / beta
    xp: float  # x0 * P0
    k0: float  # P0 / beta - x0
    q0: float  # 4 x0 P0 / beta
    hb: float  # beta / 2
    Pv: float
    Minv: float
    W: float  # weight + external force
    Bv: float
    Fc: float
    dF: float  # F_s - F_c
    ivs2: float  # 1 / v_s^2
    ive: float  # 1 / v_eps
    Ps: float
    Pt: float
    Qp: float  # the pump's delivery as the P-edges' nominal flow K_v o r(dp)
    Kv: float
    d2: float
    Gn: float
    lap: float
    Ci: float
    Pr: float
    Gr: float
    ks: float
    cs: float
    # mass flow per nominal flow K_v o r(dp) of an edge fed from supply / tank,
    # sqrt(e^x0 rho(P) / rho(P0)) (see forces); e^x0
    rs: float
    rt: float
    ex: float


class Valve(NamedTuple):
    """Per-period valve constants (floats)."""

    inv_ur: float
    null: float
    half_w: float
    tau: float
    rate: float
    tau_f: float  # the position filter's time constant, s


@lru_cache(maxsize=256)
def coefficients(p: HydraulicParams) -> Coefficients:
    """The :class:`Coefficients` of ``p`` (cached per parameter set)."""
    ex = math.exp(p.air_fraction)
    return Coefficients(
        p.piston_area,
        p.annulus_area,
        p.stroke,
        p.dead_volume_a,
        p.dead_volume_b,
        ib=1.0 / p.bulk_modulus,
        xp=p.air_fraction * P0,
        k0=P0 / p.bulk_modulus - p.air_fraction,
        q0=4.0 * p.air_fraction * P0 / p.bulk_modulus,
        hb=0.5 * p.bulk_modulus,
        Pv=p.vapour_pressure,
        Minv=1.0 / p.mass,
        W=p.mass * p.gravity + p.load_force,
        Bv=p.viscous_friction,
        Fc=p.coulomb_friction,
        dF=p.static_friction - p.coulomb_friction,
        ivs2=1.0 / p.stribeck_velocity**2,
        ive=1.0 / p.friction_velocity,
        Ps=p.supply_pressure,
        Pt=p.tank_pressure,
        Qp=p.pump_flow * math.sqrt(_density(p, p.supply_pressure) / ex),
        Kv=p.rated_flow / math.sqrt(p.rated_pressure_drop),
        d2=p.pressure_smoothing**2,
        Gn=p.null_leakage,
        lap=p.lap,
        Ci=p.internal_leakage,
        Pr=p.relief_pressure,
        Gr=p.relief_conductance,
        ks=p.stop_stiffness,
        cs=p.stop_damping,
        rs=math.sqrt(ex * _density(p, p.supply_pressure)),
        rt=math.sqrt(ex * _density(p, p.tank_pressure)),
        ex=ex,
    )


def _density(p: HydraulicParams, gauge: float) -> float:
    """The oil's density at ``gauge`` pressure relative to atmospheric, ``exp(Phi)``."""
    P = gauge + P0
    return math.exp(gauge / p.bulk_modulus + p.air_fraction * (1.0 - P0 / P))


def valve(p: HydraulicParams) -> Valve:
    """The :class:`Valve` constants of ``p``."""
    return Valve(
        1.0 / p.rated_voltage,
        p.null_shift,
        0.5 * p.hysteresis,
        p.valve_time_constant,
        p.spool_rate_limit,
        p.sensor_time_constant,
    )


def blend(t0: Any, t1: Any, w: float) -> Any:
    """The NamedTuple a fraction ``w`` of the way from ``t0`` to ``t1`` (a drift)."""
    return type(t0)(*(a + w * (b - a) for a, b in zip(t0, t1, strict=True)))


def table(consts: Sequence[tuple[Coefficients, Valve]]) -> np.ndarray:
    """The rows of :func:`rows`' table: the fields of each ``(c, vl)``, in order."""
    return np.array([[*c, *vl] for c, vl in consts], dtype=np.float64)


@njit
def unpack(r: Any) -> tuple[Coefficients, Valve]:
    """The ``(Coefficients, Valve)`` of a row of :func:`table`."""
    c = Coefficients(
        r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8], r[9],
        r[10], r[11], r[12], r[13], r[14], r[15], r[16], r[17], r[18], r[19],
        r[20], r[21], r[22], r[23], r[24], r[25], r[26], r[27], r[28], r[29],
        r[30], r[31], r[32],
    )  # fmt: skip
    return c, Valve(r[33], r[34], r[35], r[36], r[37], r[38])


# --------------------------------------------------------------------------- physics


@njit
def pressure(c: Coefficients, m: float, V: float) -> tuple[float, float]:
    """Gauge pressure of ``m`` oil in volume ``V`` (Pa) and ``beta_eff`` (Pa).

    The root of ``P/beta - x0 P0 / P = ln(m/V) + P0/beta - x0`` (absolute ``P``):
    ``P = (k + sqrt(k^2 + 4 x0 P0 / beta)) beta / 2``, which is 0 for air-free oil
    in tension; the floor ``P_vap`` then holds, with zero slope.
    """
    k = math.log(m / V) + c.k0
    P = (k + math.sqrt(k * k + c.q0)) * c.hb
    P = max(P, c.Pv)
    return P - P0, (P > c.Pv) / (c.ib + c.xp / (P * P))


class Forces(NamedTuple):
    """What :func:`rates` and :func:`rates_jacobian` share: pressures, edges, forces."""

    Va: float
    Vb: float
    Pa: float  # absolute chamber pressures, Pa
    Pb: float
    oPA: float  # openings of P->A (and B->T), of P->B (and A->T)
    oAT: float
    xPA: float  # pressure drops of the four edges
    xAT: float
    xPB: float
    xBT: float
    wPA: float  # (x^2 + delta^2)^(-1/4) of each edge (0 when closed)
    wAT: float
    wPB: float
    wBT: float
    qPA: float  # nominal flows K_v o r(dp) of the P-edges, the pump's share
    qPB: float
    kp: float  # the pump's share (1: not limiting)
    uPA: float  # mass per nominal flow of the four edges (upstream density)
    uAT: float
    uPB: float
    uBT: float
    ucr: float  # rho_up / rho_0 of the cross-piston flow, squared root
    dpr: float  # p_a - p_b
    qa: float
    qb: float
    e: float  # exp(-(v/v_s)^2)
    th: float  # tanh(v / v_eps)
    fs: float
    flo: float  # the stops' contact forces
    fhi: float
    F: float  # the force on the rod, N


@njit(inline=True)  # (a call returning 25 floats costs ~20 % of a period)
def forces(
    c: Coefficients, y: float, v: float, ma: float, mb: float, s: float
) -> Forces:
    """Pressures, flows and the rod's force at ``(y, v, m_a, m_b)``, spool ``s``."""
    # one unpacking instead of ~45 attribute reads (~2 us of ~10 per call)
    Aa, Ab, L, V0a, V0b, ib, xp, k0, q0, hb, Pv, Minv, W, Bv, Fc = c[:15]
    dF, ivs2, ive, Ps, Pt, Qp, Kv, d2, Gn, lap, Ci, Pr, Gr, ks, cs = c[15:30]
    rs, rt, ex = c[30:]
    Va = V0a + Aa * y
    Vb = V0b + Ab * (L - y)
    # pressure's law, inlined (two calls cost ~10 % of this function)
    ka = math.log(ma / Va) + k0
    Pa = max((ka + math.sqrt(ka * ka + q0)) * hb, Pv)
    kb = math.log(mb / Vb) + k0
    Pb = max((kb + math.sqrt(kb * kb + q0)) * hb, Pv)
    pa, pb = Pa - P0, Pb - P0
    # metering edges: turbulent orifices Q = K_v o r(dp) (Merritt sec. 3.3), with
    # the regularised root r(x) = x (x^2 + delta^2)^(-1/4) (laminar near 0)
    oPA = max(s - lap, 0.0)  # P->A and B->T open
    oAT = max(-s - lap, 0.0)  # P->B and A->T open
    xPA, xAT, xPB, xBT = Ps - pa, pa - Pt, Ps - pb, pb - Pt
    # the roots of closed edges are multiplied by 0: skip them (~15 % of a call)
    wPA = wBT = wAT = wPB = 0.0 * s
    if oPA:
        wPA, wBT = (xPA * xPA + d2) ** -0.25, (xBT * xBT + d2) ** -0.25
    if oAT:
        wAT, wPB = (xAT * xAT + d2) ** -0.25, (xPB * xPB + d2) ** -0.25
    # mass continuity (the state is oil mass, as volume at P0): an edge passes the
    # mass sqrt(rho_N rho_up) K_v o r(dp) / rho_0 (Cd A sqrt(2 rho_up dp) with
    # Cd A from the rating with air-free oil, rho_N = e^x0 rho_0), u the factor of
    # its upstream side: supply, tank, or the chamber (rho_up / rho_0 = m / V);
    # the laminar leaks pass rho_up / rho_0 times their volume flow
    ua = math.sqrt(ex * ma / Va)
    ub = math.sqrt(ex * mb / Vb)
    uPA = rs if xPA >= 0.0 else ua
    uAT = ua if xAT >= 0.0 else rt
    uPB = rs if xPB >= 0.0 else ub
    uBT = ub if xBT >= 0.0 else rt
    qPA = Kv * oPA * (xPA * wPA)
    qPB = Kv * oAT * (xPB * wPB)
    # the pump delivers at most Q_pump in all: the P-edges share it
    qP = max(qPA, 0.0) + max(qPB, 0.0)
    kp = Qp / qP if qP > Qp else 1.0
    qPA = kp * qPA
    qPB = kp * qPB
    dpr = pa - pb
    cross = Ci * dpr  # seal leakage, and the relief valves when one is open
    if abs(dpr) > Pr:
        cross = cross + Gr * (max(dpr - Pr, 0.0) - max(-dpr - Pr, 0.0))
    ucr = ua if dpr >= 0.0 else ub
    cross = cross * (ucr * ucr / ex)
    iex = 1.0 / ex
    qa = uPA * qPA - uAT * Kv * oAT * (xAT * wAT) - cross
    qa = qa + Gn * iex * (uPA * uPA * xPA - uAT * uAT * xAT)
    qb = uPB * qPB - uBT * Kv * oPA * (xBT * wBT) + cross
    qb = qb + Gn * iex * (uPB * uPB * xPB - uBT * uBT * xBT)
    # friction (Stribeck) and the end stops' spring-damper contacts
    e = math.exp(-(v * v) * ivs2)
    th = math.tanh(v * ive)
    fs = Fc + dF * e
    flo = max(-ks * y - cs * v, 0.0)
    fhi = max(ks * (y - L) + cs * v, 0.0)
    F = pa * Aa - pb * Ab - W - Bv * v - fs * th + flo - fhi
    return Forces(
        Va, Vb, Pa, Pb, oPA, oAT, xPA, xAT, xPB, xBT, wPA, wAT, wPB, wBT,
        qPA, qPB, kp, uPA, uAT, uPB, uBT, ucr, dpr, qa, qb, e, th, fs, flo, fhi, F,
    )  # fmt: skip


@njit
def rates(
    c: Coefficients, y: float, v: float, ma: float, mb: float, s: float
) -> tuple[float, float, float, float]:
    """Rates ``(v, F/M, q_a, q_b)`` of ``(y, v, m_a, m_b)`` at spool ``s``."""
    f = forces(c, y, v, ma, mb, s)
    return v, f.F * c.Minv, f.qa, f.qb


@njit
def rates_jacobian(
    c: Coefficients, y: float, v: float, ma: float, mb: float, s: float
) -> tuple[Any, ...]:
    """:func:`rates` and the pieces of their Jacobian.

    Returns ``(v, F/M, q_a, q_b)``, then the derivatives of ``F`` by ``(y, v, m_a,
    m_b)``, of ``q_a`` and ``q_b`` by ``(y, m_a, m_b, s)``, and the higher chamber
    pressure (Pa gauge).
    """
    f = forces(c, y, v, ma, mb, s)
    Aa, Ab, L, V0a, V0b, ib, xp, k0, q0, hb, Pv, Minv, W, Bv, Fc = c[:15]
    dF, ivs2, ive, Ps, Pt, Qp, Kv, d2, Gn, lap, Ci, Pr, Gr, ks, cs = c[15:30]
    ex = c[32]
    Va, Vb, Pa, Pb, oPA, oAT, xPA, xAT, xPB, xBT, wPA, wAT, wPB, wBT = f[:14]
    qPA, qPB, kp, uPA, uAT, uPB, uBT, ucr, dpr, qa, qb, e, th, fs, flo, fhi, F = f[14:]
    # the densities' own slopes (dp / beta relative) are left out: ROS2 keeps its
    # order with any approximate Jacobian (Verwer et al. 1999); so is the pump's
    # share's slope (its edges' flows then do not move with the pressures)
    lA = uPA * (kp == 1.0)
    lB = uPB * (kp == 1.0)
    kx = (Ci + Gr * ((dpr > Pr) + (dpr < -Pr))) * (ucr * ucr / ex)
    ga_ = Gn * (uPA * uPA + uAT * uAT) / ex
    gb_ = Gn * (uPB * uPB + uBT * uBT) / ex
    gPA = (0.5 * xPA * xPA + d2) * wPA**5.0
    gAT = (0.5 * xAT * xAT + d2) * wAT**5.0
    gPB = (0.5 * xPB * xPB + d2) * wPB**5.0
    gBT = (0.5 * xBT * xBT + d2) * wBT**5.0
    qa_pa = -Kv * (lA * oPA * gPA + uAT * oAT * gAT) - ga_ - kx
    qb_pb = -Kv * (lB * oAT * gPB + uBT * oPA * gBT) - gb_ - kx
    qa_s = Kv * ((oPA > 0.0) * lA * (xPA * wPA) + (oAT > 0.0) * uAT * (xAT * wAT))
    qb_s = -Kv * ((oAT > 0.0) * lB * (xPB * wPB) + (oPA > 0.0) * uBT * (xBT * wBT))
    contact = ((flo > 0.0) + (fhi > 0.0)) * 1.0
    Fy = -contact * ks
    Fv = -Bv - fs * (1.0 - th * th) * ive + 2.0 * dF * e * v * ivs2 * th
    Fv = Fv - contact * cs
    # dp/dm = beta_eff / m, dp/dy = -+ beta_eff A / V
    ba = (Pa > Pv) / (ib + xp / (Pa * Pa))  # beta_eff, as pressure
    bb = (Pb > Pv) / (ib + xp / (Pb * Pb))
    pa_m, pb_m = ba / ma, bb / mb
    pa_y, pb_y = -ba * Aa / Va, bb * Ab / Vb
    return (
        v,
        F * Minv,
        qa,
        qb,
        (Fy + Aa * pa_y - Ab * pb_y, Fv, Aa * pa_m, -Ab * pb_m),
        (qa_pa * pa_y + kx * pb_y, qa_pa * pa_m, kx * pb_m, qa_s),
        (kx * pa_y + qb_pb * pb_y, kx * pa_m, qb_pb * pb_m, qb_s),
        max(Pa - P0, Pb - P0),
    )


# --------------------------------------------------------------------------- ROS2


class Inverse3(NamedTuple):
    """Cofactors ``m_ij`` and ``1/det`` of a 3x3 matrix: ``W^-1 = M * idet``."""

    m11: float
    m12: float
    m13: float
    m21: float
    m22: float
    m23: float
    m31: float
    m32: float
    m33: float
    idet: float


@njit
def inverse3(
    w11: float,
    w12: float,
    w13: float,
    w21: float,
    w22: float,
    w23: float,
    w31: float,
    w32: float,
    w33: float,
) -> Inverse3:
    """Inverse of ``W = [[w11, w12, w13], [w21, ...], ...]`` by cofactors.

    Examples
    --------
    >>> m = inverse3(2.0, 0.0, 0.0, 0.0, 4.0, 0.0, 0.0, 0.0, 5.0)
    >>> solve3(m, 2.0, 2.0, 10.0)
    (1.0, 0.5, 2.0)
    """
    m11 = w22 * w33 - w23 * w32
    m12 = w13 * w32 - w12 * w33
    m13 = w12 * w23 - w13 * w22
    m21 = w23 * w31 - w21 * w33
    m22 = w11 * w33 - w13 * w31
    m23 = w13 * w21 - w11 * w23
    m31 = w21 * w32 - w22 * w31
    m32 = w12 * w31 - w11 * w32
    m33 = w11 * w22 - w12 * w21
    idet = 1.0 / (w11 * m11 + w12 * m21 + w13 * m31)
    return Inverse3(m11, m12, m13, m21, m22, m23, m31, m32, m33, idet)


@njit
def solve3(m: Inverse3, r1: float, r2: float, r3: float) -> tuple[float, float, float]:
    """``W^-1 r`` with ``m = inverse3(W)``."""
    # tuple unpacking: ~3x cheaper than 10 attribute reads (on Python floats)
    m11, m12, m13, m21, m22, m23, m31, m32, m33, idet = m
    return (
        (m11 * r1 + m12 * r2 + m13 * r3) * idet,
        (m21 * r1 + m22 * r2 + m23 * r3) * idet,
        (m31 * r1 + m32 * r2 + m33 * r3) * idet,
    )


@njit
def ros2_update(
    x: tuple[float, float, float, float],
    k1: tuple[float, float, float, float],
    k2: tuple[float, float, float, float],
    h: float,
) -> tuple[float, float, float, float]:
    """ROS2's new state ``x1 = x0 + 1.5 h k1 + 0.5 h k2`` of the 4 integrated states.

    Examples
    --------
    >>> x, k1, k2 = (0.0, 0.0, 0.0, 1.0), (2.0, 0.0, 0.0, 0.0), (0.0, 4.0, 0.0, 0.0)
    >>> ros2_update(x, k1, k2, 1.0)
    (3.0, 2.0, 0.0, 1.0)
    """
    hh = 0.5 * h
    return (
        x[0] + hh * (3.0 * k1[0] + k2[0]),
        x[1] + hh * (3.0 * k1[1] + k2[1]),
        x[2] + hh * (3.0 * k1[2] + k2[2]),
        x[3] + hh * (3.0 * k1[3] + k2[3]),
    )


@njit
def substep(
    c: Coefficients,
    x: tuple[float, float, float, float],
    s0: float,
    s1: float,
    h: float,
) -> tuple[float, float, float, float, float, float]:
    """One ROS2 step of ``(y, v, m_a, m_b)`` while the spool moves ``s0 -> s1``.

    Returns the new ``(y, v, m_a, m_b)``, the higher chamber pressure at the
    start (Pa gauge) and the local error estimate relative to the tolerances
    (:data:`TOL_Y`, :data:`TOL_V`, :data:`TOL_P`; above 1: too long a step).

    ``W = I - gamma h J``; the row ``k_y - gamma h k_v = f_y`` is eliminated, which
    leaves a 3x3 system in ``(k_v, k_a, k_b)`` solved by cofactors::

        W k1 = f(x0) + gamma h f_t,  W k2 = f(x0 + h k1) - gamma h f_t - 2 k1,
        x1 = x0 + 1.5 h k1 + 0.5 h k2.
    """
    y, v, ma, mb = x
    fy, fv, fa, fb, jv, ja, jb, peak = rates_jacobian(c, y, v, ma, mb, s0)
    g = GAMMA * h
    sdot = (s1 - s0) / h
    fta = g * ja[3] * sdot
    ftb = g * jb[3] * sdot
    Mi = c.Minv
    # rows after eliminating k_y = f_y + g k_v: coefficient of k_v gains -g^2 J_iy
    w11 = 1.0 - g * jv[1] * Mi - g * g * jv[0] * Mi
    w12 = -g * jv[2] * Mi
    w13 = -g * jv[3] * Mi
    w21 = -g * g * ja[0]
    w22 = 1.0 - g * ja[1]
    w23 = -g * ja[2]
    w31 = -g * g * jb[0]
    w32 = -g * jb[1]
    w33 = 1.0 - g * jb[2]
    m = inverse3(w11, w12, w13, w21, w22, w23, w31, w32, w33)
    # right-hand sides with the y row folded in (g J_iy f_y)
    r1 = fv + g * jv[0] * Mi * fy
    r2 = fa + fta + g * ja[0] * fy
    r3 = fb + ftb + g * jb[0] * fy
    k1v, k1a, k1b = solve3(m, r1, r2, r3)
    k1y = fy + g * k1v
    gy, gv, ga, gb = rates(c, y + h * k1y, v + h * k1v, ma + h * k1a, mb + h * k1b, s1)
    gy = gy - 2.0 * k1y
    r1 = gv - 2.0 * k1v + g * jv[0] * Mi * gy
    r2 = ga - fta - 2.0 * k1a + g * ja[0] * gy
    r3 = gb - ftb - 2.0 * k1b + g * jb[0] * gy
    k2v, k2a, k2b = solve3(m, r1, r2, r3)
    k2y = gy + g * k2v
    y1, v1, ma1, mb1 = ros2_update(x, (k1y, k1v, k1a, k1b), (k2y, k2v, k2a, k2b), h)
    # ROS2's embedded first-order estimate x1 - (x0 + h k1) = h (k1 + k2) / 2,
    # scaled by the tolerances (the oil's as a pressure error, dp = beta dm / m)
    hh = 0.5 * h
    err = max(
        abs(hh * (k1y + k2y)) * (1.0 / TOL_Y),
        abs(hh * (k1v + k2v)) * (1.0 / TOL_V),
        abs(hh * (k1a + k2a)) / (ma * c.ib * TOL_P),
        abs(hh * (k1b + k2b)) / (mb * c.ib * TOL_P),
    )
    return y1, v1, ma1, mb1, peak, err


# --------------------------------------------------------------------------- period


@njit
def spool_step(vl: Valve, s: float, z: float, h: float) -> float:
    """Exact step of ``s' = clip((z - s)/tau, -R, R)`` over ``h`` (z constant)."""
    e = z - s
    band = vl.rate * vl.tau  # |e| above it: rate limited
    ae = max(e, -e)
    sg = 1.0 if e >= 0.0 else -1.0
    t1 = (ae - band) / vl.rate  # time spent rate limited
    lin = s + sg * vl.rate * h
    rest = max(h - max(t1, 0.0), 0.0)
    exp_part = z - sg * min(ae, band) * math.exp(-rest / vl.tau)
    return lin if t1 >= h else exp_part


@njit
def period(
    c: Coefficients, vl: Valve, state: tuple[float, ...], u: float, n: int, h: float
) -> tuple[tuple[float, ...], float, float]:
    """Advance ``state`` by ``n`` sub-steps of ``h`` seconds with ``u`` held.

    Each sub-step is error-controlled: a ROS2 step whose local error estimate
    exceeds the tolerances is redone as two halves, down to ``h / 2**MAX_DEPTH``;
    after a step well inside them the length doubles again (on the grid of halves,
    so every sub-step ends where it would). The rod entering or leaving an end
    stop's contact, a valve reversal at full flow, the hydraulic mode excited at
    ``omega_h h > 1``: the step shortens there and only there.

    Returns the new state, the largest speed (m/s) at which a step entered an end
    stop's contact (0 if none), and the highest chamber pressure (Pa gauge) at the
    start of any step (the end state's is :func:`step`'s).
    """
    y, v, ma, mb, s, z, yf = state
    # the position filter, exact for y linear over a step of length hl:
    # y_f1 = a y_f0 + (1 - a) y0 + (1 - b) (y1 - y0), a = exp(-hl/tau_f),
    # b = tau_f (1 - a) / hl; tau_f = 0 gives a = b = 0 (y_f = y)
    tf = max(vl.tau_f, 1e-300)
    fa = math.exp(-h / tf)
    fb = 1.0 - vl.tau_f * (1.0 - fa) / h
    decay = math.exp(-h / vl.tau)  # the spool lag's decay over a sub-step
    band = vl.rate * vl.tau  # errors above it are rate limited
    cmd = (u - vl.null) * vl.inv_ur
    cmd = min(max(cmd, -1.0), 1.0)
    z = min(max(z, cmd - vl.half_w), cmd + vl.half_w)
    x = (y, v, ma, mb)
    impact = 0.0 * y
    peak = 0.0 * y - math.inf
    full = 1 << MAX_DEPTH  # a sub-step in units of its finest part
    d = 0  # the current step is h / 2**d (kept from one sub-step to the next)
    for _ in range(n):
        pos = 0  # progress through the sub-step, in units of h / full
        while pos < full:
            hl = h * 0.5**d
            if d == 0 and abs(z - s) <= band:
                s1 = z - (z - s) * decay  # spool_step's value, no rate-limit branch
            else:
                s1 = spool_step(vl, s, z, hl)
            y1, v1, ma1, mb1, pk, err = substep(c, x, s, s1, hl)
            if err > 1.0 and d < MAX_DEPTH:
                d += 1
                continue
            # does the step enter a stop's contact (at its end, or at the
            # explicit predictor y + hl v its second stage evaluates)?
            yp = min(y1, x[0] + hl * x[1])
            yq = max(y1, x[0] + hl * x[1])
            enter = ((yp < 0.0) > (x[0] < 0.0)) + ((yq > c.L) > (x[0] > c.L))
            impact = max(impact, enter * abs(x[1]))
            peak = max(peak, pk)
            if d == 0:
                ga, gb = fa, fb
            else:
                ga = math.exp(-hl / tf)
                gb = 1.0 - vl.tau_f * (1.0 - ga) / hl
            yf = ga * yf + (1.0 - ga) * x[0] + gb * (y1 - x[0])
            x = (y1, v1, ma1, mb1)
            s = s1
            pos += full >> d
            # well inside the tolerances, on the grid of the coarser step: double
            if d > 0 and err < 0.25 and pos % (full >> (d - 1)) == 0:
                d -= 1
    return (x[0], x[1], x[2], x[3], s, z, yf), impact, peak


@njit
def step(
    c: Coefficients, vl: Valve, state: tuple[float, ...], u: float, n: int, h: float
) -> tuple[tuple[float, ...], float, float, float, float]:
    """One plant's control period: :func:`period` and the end state's pressures.

    Returns ``(state, impact, peak, p_a, p_b)``: :func:`period`'s three results and
    the gauge chamber pressures (Pa) of the new state, which the plant checks
    against its rating.
    """
    x1, impact, peak = period(c, vl, state, u, n, h)
    y1 = x1[0]
    pa = pressure(c, x1[2], c.V0a + c.Aa * y1)[0]
    pb = pressure(c, x1[3], c.V0b + c.Ab * (c.L - y1))[0]
    return x1, impact, peak, pa, pb


@njit
def rows(
    tab: Any,
    key: Any,
    x: Any,
    u: Any,
    n: int,
    h: float,
    out: np.ndarray,
    impact: np.ndarray,
    peak: np.ndarray,
    press: np.ndarray,
) -> None:
    """:func:`step` of every row ``j``: ``x[j]`` with the constants ``tab[key[j]]``.

    Writes the new states into ``out`` (N, 7), the impact speeds and peak pressures
    into ``impact`` and ``peak`` (N,), the end pressures into ``press`` (N, 2).
    ``tab``, ``key``, ``x`` and ``u`` are C-contiguous float64 arrays (``key``
    intp) where numba compiles this loop, Python lists (of floats) where it does
    not: either way each row is stepped on floats.
    """
    for j in range(len(key)):
        c, vl = unpack(tab[key[j]])
        xj = x[j]
        st = (xj[0], xj[1], xj[2], xj[3], xj[4], xj[5], xj[6])
        x1, imp, pk, pa, pb = step(c, vl, st, u[j], n, h)
        for i in range(NX):
            out[j, i] = x1[i]
        impact[j] = imp
        peak[j] = pk
        press[j, 0] = pa
        press[j, 1] = pb


# --------------------------------------------------------------------------- batches


def step_rows(
    tab: np.ndarray, key: np.ndarray, x: np.ndarray, u: np.ndarray, n: int, h: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`rows` of a batch: ``(x1, impact, peak, pressures)``, no checks.

    Parameters
    ----------
    tab : ndarray, shape (m, 39)
        :func:`table` of the constants in use.
    key : ndarray of intp, shape (N,)
        Row ``j`` steps with ``tab[key[j]]``.
    x : ndarray, shape (N, 7)
    u : ndarray, shape (N,)
        Valve voltages, V.
    n, h
        Sub-steps and their length, s.

    Returns
    -------
    x1 : ndarray, shape (N, 7)
    impact : ndarray, shape (N,)
        The largest speed (m/s) at which a sub-step entered a stop's contact.
    peak : ndarray, shape (N,)
        The highest chamber pressure at a sub-step's start (Pa gauge).
    pressures : ndarray, shape (N, 2)
        The gauge chamber pressures ``p_a, p_b`` of ``x1`` (Pa).
    """
    N = len(key)
    out, impact, peak = np.empty((N, NX)), np.empty(N), np.empty(N)
    press = np.empty((N, 2))
    data: list[Any]
    if jit.ENABLED:  # C-contiguous arrays: the one compiled signature
        data = [np.ascontiguousarray(a, dtype=np.float64) for a in (tab, x, u)]
        data.insert(1, np.ascontiguousarray(key, dtype=np.intp))
    else:  # Python floats, as the single plant steps them
        data = [np.asarray(a).tolist() for a in (tab, key, x, u)]
    tab_, key_, x_, u_ = data
    rows(tab_, key_, x_, u_, int(n), float(h), out, impact, peak, press)
    return out, impact, peak, press


def step_batch(
    params: HydraulicParams | Sequence[HydraulicParams],
    x: ArrayLike,
    u: ArrayLike,
    dt: float = 0.05,
    substeps: int = DEFAULT_SUBSTEPS,
) -> np.ndarray:
    """Advance a batch of states by one control period, the command held.

    Parameters
    ----------
    params : HydraulicParams or sequence of HydraulicParams
        One set for all rows, or one per row (of the flattened batch).
    x : array_like, shape (..., 7)
    u : array_like, broadcastable to ``x.shape[:-1]``
        Valve voltages, V.
    dt, substeps
        Control period (s) and ROS2 sub-steps.

    Returns
    -------
    ndarray, same shape as ``x``
        No failure checks (the single plant raises ``PlantFailure``).

    Raises
    ------
    ValueError
        If ``x`` or ``u`` is not finite, ``u`` does not broadcast, ``x`` is not of
        shape (..., 7), or ``dt``/``substeps`` are bad.

    Examples
    --------
    >>> from eha_gym.core.hydraulics import initial_state
    >>> p = HydraulicParams()
    >>> x0 = np.stack([initial_state(p)] * 2)
    >>> x1 = step_batch(p, x0, [1.0, -1.0])
    >>> bool(x1[0, 0] > 0.075 > x1[1, 0])
    True
    """
    check_substeps(dt, substeps)
    xa, ua = _batch_inputs(x, u)
    lead = xa.shape[:-1]
    N = math.prod(lead)
    plist = _param_list(params)
    if len(plist) not in (1, N):
        raise ValueError(
            f"params must be one set or {N} (one per row), got {len(plist)}"
        )
    tab = table([(coefficients(p), valve(p)) for p in plist])
    key = np.zeros(N, np.intp) if len(plist) == 1 else np.arange(N, dtype=np.intp)
    x1 = step_rows(tab, key, xa.reshape(N, NX), ua.reshape(N), substeps, dt / substeps)
    return x1[0].reshape(xa.shape)


def chamber_pressures(params: HydraulicParams, x: ArrayLike) -> np.ndarray:
    """Gauge chamber pressures ``[p_a, p_b]`` (Pa) of state(s) ``x`` (..., 7).

    Raises
    ------
    ValueError
        If ``x`` is not finite or not of shape (..., 7).
    """
    c = coefficients(params)
    xa = _as_state(x)
    flat = xa.reshape(-1, NX).tolist()
    out = np.empty((len(flat), 2))
    for j, xj in enumerate(flat):
        y = xj[0]
        out[j, 0] = pressure(c, xj[2], c.V0a + c.Aa * y)[0]
        out[j, 1] = pressure(c, xj[3], c.V0b + c.Ab * (c.L - y))[0]
    return out.reshape(xa.shape[:-1] + (2,))
