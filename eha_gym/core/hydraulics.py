"""``EHA-Physical-v1``: the rig as a hydraulics engineer would model it.

A single-rod cylinder (40 mm bore, 25 mm rod, 150 mm stroke; Ghazali et al. 2011,
Section V) driven by an NG6 proportional valve from a fixed-displacement pump, after
Merritt (1967) and Jelali & Kroll (2003). Every default has a physical counterpart
and a stated range (:class:`HydraulicParams`, ``docs/PHYSICAL.md``); there is no
calibration spring and no slow amplifier (the retired ``EHA-Physical-v0`` had both:
its poles came from them, not from the rig).

State (``NX = 7``, index: meaning, unit)::

    0  y    rod position (0 = fully retracted; the stops are at 0 and L)  m
    1  v    rod velocity                                                  m/s
    2  m_a  oil in the cap-side chamber, as volume at atmospheric pressure m^3
    3  m_b  oil in the rod-side chamber, likewise                         m^3
    4  s    spool position, normalised (+-1 full opening)                 -
    5  z    output of the valve's hysteresis (play operator), normalised  -
    6  y_f  position signal after the anti-aliasing filter                m

Equations (gauge pressures; ``P0`` atmospheric; ``o_PA = max(s - lap, 0)``,
``o_AT = max(-s - lap, 0)`` and likewise for B; ``r(x) = x (x^2 + delta^2)^(-1/4)``)::

    c = clip((u - u_null) / u_rated, -1, 1)            command at the spool
    z = clip(z, c - w/2, c + w/2)                      hysteresis of width w
    s' = clip((z - s) / tau_v, -R, R)                  spool lag, rate limit R
    Q_a = min(K_v o_PA r(P_s - p_a), Q_pump) - K_v o_AT r(p_a - P_t)
          + G_n (P_s - 2 p_a + P_t)                    metering edges + null leakage
    Q_b = likewise with o_PB = o_AT, o_BT = o_PA
    Q_r = G_r (max(p_a - p_b - P_r, 0) - max(p_b - p_a - P_r, 0))  cross-port relief
    m_a' = Q_a - C_i (p_a - p_b) - Q_r,  m_b' = Q_b + C_i (p_a - p_b) + Q_r
    p = max(P(ln(m / V)), P_vap) - P0                  chamber pressure (below)
    M v' = p_a A_a - p_b A_b - M g - F_ext - B v - F_f(v) + F_stop(y, v),  y' = v

The oil is mineral oil of bulk modulus ``beta`` (hoses included) carrying a volume
fraction ``x0`` of free air at ``P0`` (isothermal): ``1/beta_eff(P) = 1/beta +
x0 P0 / P^2``. The density relative to ``P0`` is ``exp(Phi(P))`` with
``Phi(P) = (P - P0)/beta + x0 P0 (1/P0 - 1/P)``, so a chamber of volume ``V`` holding
``m`` has ``Phi(P) = ln(m / V)``: a quadratic in ``P`` solved in closed form. Because
the state is the oil itself, the oil balance is kept exactly: no clamp creates or
destroys oil. At low pressure the air expands (gaseous cavitation) and the pressure
approaches zero absolute without reaching it; the vapour-pressure floor ``P_vap``
only acts for air-free oil, where the chamber then holds vapour while the oil
volume ``m`` is still tracked. The rod side may exceed the supply pressure
(intensification); the cross-port relief valves bound the pressure difference.

Friction (Stribeck curve; Jelali & Kroll 2003, sec. 3.5)::

    F_f(v) = (F_c + (F_s - F_c) exp(-(v/v_s)^2)) tanh(v / v_eps)

End stops: a spring-damper contact ``F_stop = max(k_s d - c_s d', 0)`` for a
penetration ``d`` beyond either stop. Episode end (:class:`PlantFailure`): an impact
on a stop faster than ``max_impact_velocity`` (an uncushioned cylinder's limit) or a
chamber pressure above ``pressure_rating``.

Numerics: the mechanical-hydraulic part ``(y, v, m_a, m_b)`` is integrated with the
L-stable ROS2 Rosenbrock method (Verwer et al. 1999) with the analytic Jacobian
(``y`` eliminated, a 3x3 solve in closed form), :data:`DEFAULT_SUBSTEPS` sub-steps
per control period; the spool's rate-limited lag is advanced exactly. Accuracy
against 400 sub-steps is stated in :data:`ACCURACY` and tested.

The physics (:func:`_rates`, :func:`_substep`) is plain arithmetic over a backend of
elementwise functions: Python floats for the single env, numpy arrays of any shape
for batches (:func:`step_batch`, and :func:`step_rows`, the kernel of the vector env
:class:`eha_gym.physical_vector_env.HydraulicVectorEnv`), and, where numba is
installed, the same functions compiled, row by row on floats
(:mod:`eha_gym.core.compiled`: what :func:`step_batch`, :func:`step_rows` and
:meth:`HydraulicPlant.step` run then, bit for bit the float path's arithmetic);
the backend, the 3x3 solve of ROS2 and the checks are :mod:`eha_gym.core.rig`'s,
shared with what batches and checks the rig.

References
----------
.. [1] H. E. Merritt, *Hydraulic Control Systems*, Wiley, 1967.
.. [2] M. Jelali and A. Kroll, *Hydraulic Servo-systems: Modelling, Identification
   and Control*, Springer, 2003.
.. [3] J. G. Verwer et al., SIAM J. Sci. Comput. 20(4), 1999 (ROS2).
.. [4] R. Ghazali et al., IJSSIS 4(2), 2011 (the rig, model H).

Examples
--------
>>> plant = HydraulicPlant(HydraulicParams())
>>> plant.reset()
0.075
>>> y = [plant.step(1.0) for _ in range(4)]
>>> bool(y[-1] > 0.076)
True
>>> plant.time
0.2
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields, replace
from functools import lru_cache
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from eha_gym.core import compiled, rig
from eha_gym.core.arx_fit import fit_arx3
from eha_gym.core.rig import MATH, NUMPY, Backend, FloatArray

__all__ = [
    "ACCURACY",
    "DEFAULT_SUBSTEPS",
    "NX",
    "RANGES",
    "HydraulicParams",
    "HydraulicPlant",
    "PlantFailure",
    "chamber_pressures",
    "default_schedule",
    "identification_experiment",
    "initial_state",
    "oil_volumes",
    "reference_arx",
    "sensor_reading",
    "step_batch",
    "step_rows",
]

DEFAULT_SUBSTEPS = 8
"""ROS2 sub-steps per 50 ms control period (6.25 ms): the fewest that meet
:data:`ACCURACY` with margin (measured 2.5e-5 m, 0.40 bar; 10 give 1.6e-5 m,
0.29 bar at 1.25 times the cost)."""

ACCURACY = {"position": 5e-5, "pressure": 1.0e5, "oil": 1e-12}
"""Stated accuracy of :data:`DEFAULT_SUBSTEPS` against 400 sub-steps over 10 s of
random +-3 V commands: max position error (m), max chamber-pressure error (Pa), and
the drift of the oil volume of a closed chamber (valve closed, no leakage) relative
to its content (-). Measured values are in ``docs/PHYSICAL.md``."""

NX = 7
"""Number of states of the v1 rig (rod, chambers, spool, hysteresis, filter)."""

CONTACT_REFINE = 20
"""Sub-step refinement of a sub-step that enters an end stop's contact."""

FLOAT_REFINE_ROWS = 16
"""A batch refines up to this many rows on Python floats, row by row (each ~0.4 ms;
a numpy refinement costs ~20 sub-steps of call overhead, ~5-10 ms at any N)."""

_P0 = 101_325.0  # atmospheric pressure, Pa absolute


class PlantFailure(FloatingPointError):
    """The rig was driven beyond what it survives (ends the episode).

    Attributes
    ----------
    reason : str
        ``"end_stop_impact"`` or ``"overpressure"``.
    """

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


#: Stated range of every parameter (low, high), in the field's unit: where a catalogue
#: or textbook puts it for this rig. Every default lies inside (tested);
#: ``HydraulicParams`` accepts values outside (faults and scenarios go beyond a
#: catalogue) and rejects only what the model cannot represent.
RANGES: dict[str, tuple[float, float]] = {
    "bore_diameter": (0.040, 0.040),
    "rod_diameter": (0.025, 0.025),
    "stroke": (0.150, 0.150),
    "dead_volume_a": (2e-5, 3e-4),
    "dead_volume_b": (2e-5, 3e-4),
    "bulk_modulus": (5e8, 1.8e9),
    "air_fraction": (0.0, 0.1),
    "vapour_pressure": (1e2, 1e4),
    "mass": (3.0, 500.0),
    "gravity": (0.0, 9.81),
    "viscous_friction": (100.0, 3000.0),
    "coulomb_friction": (20.0, 300.0),
    "static_friction": (20.0, 450.0),
    "stribeck_velocity": (1e-3, 2e-2),
    "friction_velocity": (5e-5, 1e-3),
    "load_force": (-2000.0, 2000.0),
    "supply_pressure": (1e6, 2.1e7),
    "tank_pressure": (0.0, 5e5),
    "pump_flow": (1e-5, 2e-3),
    "rated_flow": (6.7e-5, 6.7e-4),
    "rated_pressure_drop": (1e6, 3.5e6),
    "pressure_smoothing": (1e4, 2e5),
    "null_leakage": (0.0, 1e-11),
    "lap": (-0.05, 0.2),
    "null_shift": (-1.0, 1.0),
    "hysteresis": (0.0, 0.1),
    "valve_time_constant": (3e-3, 6e-2),
    "spool_rate_limit": (10.0, 1000.0),
    "rated_voltage": (10.0, 10.0),
    "internal_leakage": (0.0, 5e-11),
    "relief_pressure": (2e6, 3e7),
    "relief_conductance": (1e-11, 1e-9),
    "stop_stiffness": (1e6, 1e8),
    "stop_damping": (1e3, 1e5),
    "max_impact_velocity": (0.05, 0.5),
    "pressure_rating": (1e7, 3.5e7),
    "sensor_bias": (-5e-3, 5e-3),
    "sensor_drift": (-1e-4, 1e-4),
    "sensor_gain": (0.95, 1.05),
    "sensor_resolution": (0.0, 1e-3),
    "sensor_time_constant": (0.0, 0.16),
}


@dataclass(frozen=True)
class HydraulicParams(rig.Cylinder):
    """Parameters of the v1 rig (SI units; ranges in :data:`RANGES`).

    Sources by name: the paper (geometry), Merritt (1967), Jelali & Kroll (2003),
    NG6 proportional-valve data sheets (Bosch Rexroth 4WREE 6, Parker D1FB, Atos
    DHZO: flow classes, step response, hysteresis, leakage), ISO 6020/2 cylinder
    catalogues (pressure rating, impact speed without cushioning), seal makers'
    friction data (Hallite, Trelleborg). ``docs/PHYSICAL.md`` gives the table.

    Raises
    ------
    ValueError
        Naming the field and value, when a value is not finite, not positive where
        it must be, or outside what the model can represent.

    Examples
    --------
    >>> p = HydraulicParams()
    >>> round(p.piston_area * 1e4, 3), round(p.annulus_area * 1e4, 3)
    (12.566, 7.658)
    >>> HydraulicParams(lap=0.7)
    Traceback (most recent call last):
    ...
    ValueError: lap must lie in [-0.5, 0.5] (normalised spool travel), got 0.7
    """

    bore_diameter: float = 0.040
    """Piston diameter, m (paper)."""
    rod_diameter: float = 0.025
    """Rod diameter, m (paper)."""
    stroke: float = 0.150
    """Stroke L, m (paper); the stops are at 0 and L."""
    dead_volume_a: float = 8.0e-5
    """Cap-side volume at y = 0 (valve manifold, ~0.6 m of 1/2-inch hose at
    1.27e-4 m^3/m, cylinder port), m^3."""
    dead_volume_b: float = 8.0e-5
    """Rod-side volume at y = L, m^3 (as the cap side)."""
    bulk_modulus: float = 1.0e9
    """Bulk modulus of oil and hose walls, air excluded, Pa. Mineral oil ISO VG 46:
    1.4-1.8e9; hoses lower the effective value (Merritt sec. 2.6; Jelali & Kroll:
    0.7-1.4e9)."""
    air_fraction: float = 0.005
    """Free (entrained) air, volume fraction at atmospheric pressure, -. A bled
    system: 0.1-1 %; a badly bled or foaming one: up to 10 %."""
    vapour_pressure: float = 2.0e3
    """Absolute pressure floor (vapour / air release pressure of mineral oil), Pa."""
    mass: float = 100.0
    """Moving mass (piston, rod, the load on top of the rod), kg. The paper gives
    none; a 40 mm piston with a 25 mm rod weighs ~2.5 kg, the rest is the load.
    100 kg is the load whose weight balances the area ratio at 40 bar,
    ``M g = (A_a - A_b) P_s / 2``: extension and retraction then have equal gains
    and a zero-lap valve holds the rod at null. A lighter load makes the rig
    asymmetric (retraction 20 % slower at 20 kg) and the open-loop fit of a linear
    model collapses (``docs/PHYSICAL.md``)."""
    gravity: float = 9.81
    """Gravity along the rod (vertical rig, load on top: Fig. 1), m/s^2."""
    viscous_friction: float = 1500.0
    """Viscous friction B, N s/m (Jelali & Kroll: 10^2-10^4 for small cylinders;
    seal friction of a 40 mm piston rises ~1-3 kN per m/s). It must exceed the
    Stribeck curve's steepest negative slope (1.3 kN s/m here), or the hydraulic
    mode self-excites at low speed (stick-slip)."""
    coulomb_friction: float = 60.0
    """Coulomb (sliding) friction F_c, N (seal makers: 30-150 N for a 40 mm
    piston + 25 mm rod seal at 40 bar)."""
    static_friction: float = 75.0
    """Breakaway (static) friction F_s >= F_c, N (typically 1.2-2 F_c)."""
    stribeck_velocity: float = 1.0e-2
    """Stribeck velocity v_s, m/s (1-20 mm/s for hydraulic seals)."""
    friction_velocity: float = 2.0e-4
    """Velocity v_eps of the tanh regularisation of the friction sign, m/s: below
    breakaway the rod creeps at < v_eps (the stick phase)."""
    load_force: float = 0.0
    """External force on the rod, positive pushing it in, N (disturbance)."""
    supply_pressure: float = 4.0e6
    """Pump relief setting P_s, Pa (a bench power pack's 40 bar)."""
    tank_pressure: float = 0.0
    """Return-line pressure P_t, Pa gauge."""
    pump_flow: float = 6.0e-4
    """Fixed-displacement pump delivery, m^3/s (36 L/min, above the valve's
    full-open demand of ~28 L/min: no limit nominally). A P-edge cannot pass more."""
    rated_flow: float = 2.667e-4
    """Flow of one fully open edge at ``rated_pressure_drop``, m^3/s: 16 L/min at
    10 bar (NG6 proportional valve flow classes 8/16/32 L/min at 10 bar per edge,
    i.e. 30 L/min at 35 bar per edge)."""
    rated_pressure_drop: float = 1.0e6
    """Pressure drop per edge at which ``rated_flow`` is rated, Pa."""
    pressure_smoothing: float = 5.0e4
    """Pressure scale delta of the regularised square root (laminar below), Pa."""
    null_leakage: float = 5.0e-13
    """Laminar leakage conductance of each metering edge at null, m^3/(s Pa):
    0.3 L/min P->T at 100 bar (data sheets: 0.1-0.6 L/min for NG6 zero-lap)."""
    lap: float = 0.0
    """Spool lap, normalised travel: > 0 overlap (dead band ``lap u_rated`` V),
    < 0 underlap. Zero-lap servo spool by default."""
    null_shift: float = 0.0
    """Valve null shift, V: the command at which the spool is centred."""
    hysteresis: float = 0.002
    """Hysteresis width, fraction of full command (data sheets: < 0.1-0.5 % with
    spool position feedback)."""
    valve_time_constant: float = 0.024
    """First-order time constant of the spool's position loop, s: 0-90 % in
    55 ms (NG6 proportional valves: 0-100 % in 25-60 ms)."""
    spool_rate_limit: float = 100.0
    """Maximum spool speed, full strokes per second, 1/s (solenoid force limit);
    nominally above what the lag asks (2 / tau = 83 1/s)."""
    rated_voltage: float = 10.0
    """Command for full spool stroke, V (+-10 V card input)."""
    internal_leakage: float = 1.0e-13
    """Cross-piston leakage C_i, m^3/(s Pa) (new seal: 0.06 L/min at 100 bar)."""
    relief_pressure: float = 8.0e6
    """Cracking pressure difference of the cross-port relief valves, Pa."""
    relief_conductance: float = 3.0e-10
    """Relief flow per Pa above cracking, m^3/(s Pa) (20 L/min at 11 bar
    override)."""
    stop_stiffness: float = 2.0e7
    """Contact stiffness of the end stops (cylinder head and mounting), N/m."""
    stop_damping: float = 1.0e4
    """Contact damping of the end stops, N s/m."""
    max_impact_velocity: float = 0.2
    """Largest speed at which the piston may hit a stop, m/s (catalogues of
    cylinders without end cushioning: 0.1-0.3 m/s); faster ends the episode."""
    pressure_rating: float = 1.6e7
    """Nominal pressure of the cylinder, Pa (ISO 6020/2: 160 bar); above it the
    episode ends."""
    sensor_bias: float = 0.0
    """Position sensor offset, m."""
    sensor_drift: float = 0.0
    """Position sensor offset drift, m/s (added ``sensor_drift * t``)."""
    sensor_gain: float = 1.0
    """Position sensor gain, -."""
    sensor_resolution: float = 0.0
    """Position sensor quantisation step, m (0: none; 12 bits over 0.2 m: 5e-5)."""
    sensor_time_constant: float = 0.151
    """Time constant of the first-order analogue anti-aliasing filter in front of
    the position sampling, s (0: none). Sampled at 50 ms, the Nyquist frequency is
    10 Hz; a first-order filter attenuates it by 20 dB only with its corner at
    1.0 Hz (tau = 0.16 s), the upper end of the range; 0.151 s (1.05 Hz, 19.6 dB)
    puts the identified pole at H's 0.7185."""

    def __post_init__(self) -> None:
        rig.coerce_real_fields(self, finite=True)
        signed = {"load_force", "null_shift", "lap", "sensor_bias", "sensor_drift"}
        zero_ok = {
            "air_fraction",
            "gravity",
            "viscous_friction",
            "coulomb_friction",
            "static_friction",
            "tank_pressure",
            "null_leakage",
            "hysteresis",
            "internal_leakage",
            "stop_damping",
            "sensor_resolution",
            "sensor_time_constant",
        }
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in signed:
                continue
            if f.name in zero_ok and v < 0.0:
                raise ValueError(f"{f.name} must be >= 0, got {v!r}")
            if f.name not in zero_ok and v <= 0.0:
                raise ValueError(f"{f.name} must be positive, got {v!r}")
        self._check_relations()

    def _check_relations(self) -> None:
        rig.check_cylinder(self)
        if not -0.5 <= self.lap <= 0.5:
            raise ValueError(
                f"lap must lie in [-0.5, 0.5] (normalised spool travel), got {self.lap}"
            )
        if self.static_friction < self.coulomb_friction:
            raise ValueError(
                "static_friction must be >= coulomb_friction "
                f"({self.coulomb_friction:g} N), got {self.static_friction:g}"
            )
        if self.air_fraction >= 0.5:
            raise ValueError(f"air_fraction must be below 0.5, got {self.air_fraction}")
        if self.hysteresis >= 1.0:
            raise ValueError(f"hysteresis must be below 1, got {self.hysteresis}")
        if self.vapour_pressure >= _P0:
            raise ValueError(
                f"vapour_pressure must be below atmospheric ({_P0} Pa), "
                f"got {self.vapour_pressure}"
            )


# --------------------------------------------------------------------------- backend


class _C(NamedTuple):
    """Flattened HydraulicParams: the numbers of :func:`_rates` (floats or arrays)."""

    # geometry: areas (m^2), stroke (m), dead volumes (m^3)
    Aa: Any
    Ab: Any
    L: Any
    V0a: Any
    V0b: Any
    ib: Any  # 1 / beta
    xp: Any  # x0 * P0
    k0: Any  # P0 / beta - x0
    q0: Any  # 4 x0 P0 / beta
    hb: Any  # beta / 2
    Pv: Any
    Minv: Any
    W: Any  # weight + external force
    Bv: Any
    Fc: Any
    dF: Any  # F_s - F_c
    ivs2: Any  # 1 / v_s^2
    ive: Any  # 1 / v_eps
    Ps: Any
    Pt: Any
    Qp: Any
    Kv: Any
    d2: Any
    Gn: Any
    lap: Any
    Ci: Any
    Pr: Any
    Gr: Any
    ks: Any
    cs: Any


@lru_cache(maxsize=256)
def _coeffs(p: HydraulicParams) -> _C:
    return _C(
        *p.geometry(),
        ib=1.0 / p.bulk_modulus,
        xp=p.air_fraction * _P0,
        k0=_P0 / p.bulk_modulus - p.air_fraction,
        q0=4.0 * p.air_fraction * _P0 / p.bulk_modulus,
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
        Qp=p.pump_flow,
        Kv=p.rated_flow / math.sqrt(p.rated_pressure_drop),
        d2=p.pressure_smoothing**2,
        Gn=p.null_leakage,
        lap=p.lap,
        Ci=p.internal_leakage,
        Pr=p.relief_pressure,
        Gr=p.relief_conductance,
        ks=p.stop_stiffness,
        cs=p.stop_damping,
    )


def _blend(c0: _C, c1: _C, w: float) -> _C:
    """Coefficients a fraction ``w`` of the way from ``c0`` to ``c1`` (a drift)."""
    return _C(*(a + w * (b - a) for a, b in zip(c0, c1, strict=True)))


# --------------------------------------------------------------------------- physics


def _pressure(c: _C, ops: Backend, m: Any, V: Any) -> tuple[Any, Any]:
    """Gauge pressure of ``m`` oil in volume ``V`` (Pa) and ``beta_eff`` (Pa).

    The root of ``P/beta - x0 P0 / P = ln(m/V) + P0/beta - x0`` (absolute ``P``):
    ``P = (k + sqrt(k^2 + 4 x0 P0 / beta)) beta / 2``, which is 0 for air-free oil
    in tension; the floor ``P_vap`` then holds, with zero slope.
    """
    k = ops.log(m / V) + c.k0
    P = (k + ops.sqrt(k * k + c.q0)) * c.hb
    P = ops.maximum(P, c.Pv)
    return P - _P0, (P > c.Pv) / (c.ib + c.xp / (P * P))


def _rates(
    c: _C, ops: Backend, y: Any, v: Any, ma: Any, mb: Any, s: Any, jac: bool
) -> tuple[Any, ...]:
    """Rates of ``(y, v, m_a, m_b)`` at spool ``s`` (the one physics).

    Returns ``(v, F/M, q_a, q_b)`` and, if ``jac``, the Jacobian pieces: the
    derivatives of ``F`` by ``(y, v, m_a, m_b)``, of ``q_a`` and ``q_b`` by
    ``(y, m_a, m_b, s)``, and the higher chamber pressure (Pa gauge).
    """
    # one unpacking instead of ~45 attribute reads (~2 us of ~10 per call)
    Aa, Ab, L, V0a, V0b, ib, xp, k0, q0, hb, Pv, Minv, W, Bv, Fc = c[:15]
    dF, ivs2, ive, Ps, Pt, Qp, Kv, d2, Gn, lap, Ci, Pr, Gr, ks, cs = c[15:]
    Va = V0a + Aa * y
    Vb = V0b + Ab * (L - y)
    # _pressure's law, inlined (two calls cost ~10 % of this function)
    ka = ops.log(ma / Va) + k0
    Pa = ops.maximum((ka + ops.sqrt(ka * ka + q0)) * hb, Pv)
    kb = ops.log(mb / Vb) + k0
    Pb = ops.maximum((kb + ops.sqrt(kb * kb + q0)) * hb, Pv)
    pa, pb = Pa - _P0, Pb - _P0
    # metering edges: turbulent orifices Q = K_v o r(dp) (Merritt sec. 3.3), with
    # the regularised root r(x) = x (x^2 + delta^2)^(-1/4) (laminar near 0)
    oPA = ops.maximum(s - lap, 0.0)  # P->A and B->T open
    oAT = ops.maximum(-s - lap, 0.0)  # P->B and A->T open
    xPA, xAT, xPB, xBT = Ps - pa, pa - Pt, Ps - pb, pb - Pt
    # the roots of closed edges are multiplied by 0: skip them (~15 % of a call)
    wPA = wBT = wAT = wPB = 0.0 * s
    if ops.any(oPA):
        wPA, wBT = (xPA * xPA + d2) ** -0.25, (xBT * xBT + d2) ** -0.25
    if ops.any(oAT):
        wAT, wPB = (xAT * xAT + d2) ** -0.25, (xPB * xPB + d2) ** -0.25
    qPA = Kv * oPA * (xPA * wPA)
    qPB = Kv * oAT * (xPB * wPB)
    dpr = pa - pb
    cross = Ci * dpr  # seal leakage, and the relief valves when one is open
    if ops.any(abs(dpr) > Pr):
        cross = cross + Gr * (ops.maximum(dpr - Pr, 0.0) - ops.maximum(-dpr - Pr, 0.0))
    # the pump delivers at most Q_pump: a P-edge asking more passes Q_pump
    qa = ops.minimum(qPA, Qp) - Kv * oAT * (xAT * wAT) + Gn * (xPA - xAT) - cross
    qb = ops.minimum(qPB, Qp) - Kv * oPA * (xBT * wBT) + Gn * (xPB - xBT) + cross
    # friction (Stribeck) and the end stops' spring-damper contacts
    e = ops.exp(-(v * v) * ivs2)
    th = ops.tanh(v * ive)
    fs = Fc + dF * e
    flo = ops.maximum(-ks * y - cs * v, 0.0)
    fhi = ops.maximum(ks * (y - L) + cs * v, 0.0)
    F = pa * Aa - pb * Ab - W - Bv * v - fs * th + flo - fhi
    if not jac:
        return v, F * Minv, qa, qb
    lA = qPA < Qp
    lB = qPB < Qp
    kx = Ci + Gr * ((dpr > Pr) + (dpr < -Pr))
    gPA = (0.5 * xPA * xPA + d2) * wPA**5
    gAT = (0.5 * xAT * xAT + d2) * wAT**5
    gPB = (0.5 * xPB * xPB + d2) * wPB**5
    gBT = (0.5 * xBT * xBT + d2) * wBT**5
    qa_pa = -Kv * (lA * oPA * gPA + oAT * gAT) - 2.0 * Gn - kx
    qb_pb = -Kv * (lB * oAT * gPB + oPA * gBT) - 2.0 * Gn - kx
    qa_s = Kv * ((oPA > 0.0) * lA * (xPA * wPA) + (oAT > 0.0) * (xAT * wAT))
    qb_s = -Kv * ((oAT > 0.0) * lB * (xPB * wPB) + (oPA > 0.0) * (xBT * wBT))
    contact = ((flo > 0.0) + (fhi > 0.0)) * 1.0
    Fy = -contact * ks
    Fv = -Bv - fs * (1.0 - th * th) * ive + 2.0 * dF * e * v * ivs2 * th
    Fv = Fv - contact * cs
    # dp/dm = beta_eff / m, dp/dy = -+ beta_eff A / V
    ba = (Pa > Pv) / (ib + xp / (Pa * Pa))  # beta_eff, as _pressure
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
        ops.maximum(pa, pb),
    )


def _substep(
    c: _C, ops: Backend, x: tuple[Any, Any, Any, Any], s0: Any, s1: Any, h: float
) -> tuple[Any, Any, Any, Any, Any]:
    """One ROS2 step of ``(y, v, m_a, m_b)`` while the spool moves ``s0 -> s1``.

    Returns the new ``(y, v, m_a, m_b)`` and the higher chamber pressure at the
    start (Pa gauge).

    ``W = I - gamma h J``; the row ``k_y - gamma h k_v = f_y`` is eliminated, which
    leaves a 3x3 system in ``(k_v, k_a, k_b)`` solved by cofactors::

        W k1 = f(x0) + gamma h f_t,  W k2 = f(x0 + h k1) - gamma h f_t - 2 k1,
        x1 = x0 + 1.5 h k1 + 0.5 h k2.
    """
    y, v, ma, mb = x
    fy, fv, fa, fb, jv, ja, jb, peak = _rates(c, ops, y, v, ma, mb, s0, True)
    g = rig.GAMMA * h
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
    m = rig.inverse3(w11, w12, w13, w21, w22, w23, w31, w32, w33)
    # right-hand sides with the y row folded in (g J_iy f_y)
    r1 = fv + g * jv[0] * Mi * fy
    r2 = fa + fta + g * ja[0] * fy
    r3 = fb + ftb + g * jb[0] * fy
    k1v, k1a, k1b = rig.solve3(m, r1, r2, r3)
    k1y = fy + g * k1v
    gy, gv, ga, gb = _rates(
        c, ops, y + h * k1y, v + h * k1v, ma + h * k1a, mb + h * k1b, s1, False
    )
    gy = gy - 2.0 * k1y
    r1 = gv - 2.0 * k1v + g * jv[0] * Mi * gy
    r2 = ga - fta - 2.0 * k1a + g * ja[0] * gy
    r3 = gb - ftb - 2.0 * k1b + g * jb[0] * gy
    k2v, k2a, k2b = rig.solve3(m, r1, r2, r3)
    k2y = gy + g * k2v
    y1, v1, ma1, mb1 = rig.ros2_update(x, (k1y, k1v, k1a, k1b), (k2y, k2v, k2a, k2b), h)
    return y1, v1, ma1, mb1, peak


class _Sensor(NamedTuple):
    """Position sensor constants: gain, bias (m), drift (m/s), resolution (m)."""

    gain: float
    bias: float
    drift: float
    resolution: float


def _sensor(p: HydraulicParams) -> _Sensor:
    return _Sensor(p.sensor_gain, p.sensor_bias, p.sensor_drift, p.sensor_resolution)


class _Valve(NamedTuple):
    """Per-period valve constants (floats or arrays)."""

    inv_ur: Any
    null: Any
    half_w: Any
    tau: Any
    rate: Any
    tau_f: Any  # the position filter's time constant, s


def _valve(p: HydraulicParams) -> _Valve:
    return _Valve(
        1.0 / p.rated_voltage,
        p.null_shift,
        0.5 * p.hysteresis,
        p.valve_time_constant,
        p.spool_rate_limit,
        p.sensor_time_constant,
    )


def _spool_step(ops: Backend, vl: _Valve, s: Any, z: Any, h: float) -> Any:
    """Exact step of ``s' = clip((z - s)/tau, -R, R)`` over ``h`` (z constant)."""
    e = z - s
    band = vl.rate * vl.tau  # |e| above it: rate limited
    ae = ops.maximum(e, -e)
    sg = ops.where(e >= 0.0, 1.0, -1.0)
    t1 = (ae - band) / vl.rate  # time spent rate limited
    lin = s + sg * vl.rate * h
    rest = ops.maximum(h - ops.maximum(t1, 0.0), 0.0)
    exp_part = z - sg * ops.minimum(ae, band) * ops.exp(-rest / vl.tau)
    return ops.where(t1 >= h, lin, exp_part)


def _take(t: Any, rows: Any) -> Any:
    """The NamedTuple ``t`` with its array fields (broadcast) restricted to ``rows``."""
    return type(t)(
        *(np.broadcast_to(f, rows.shape)[rows] if np.ndim(f) else f for f in t)
    )


def _refine(
    c: _C, vl: _Valve, ops: Backend, x: tuple[Any, ...], s: Any, z: Any, h: float
) -> tuple[tuple[Any, Any, Any, Any], Any]:
    """A sub-step of ``h`` from ``x`` redone in CONTACT_REFINE parts: ``(x1, peak)``."""
    hf = h / CONTACT_REFINE
    peak = 0.0 * x[0] - math.inf
    for _ in range(CONTACT_REFINE):
        s2 = _spool_step(ops, vl, s, z, hf)
        y1, v1, ma1, mb1, pk = _substep(c, ops, x, s, s2, hf)
        x = (y1, v1, ma1, mb1)
        peak = ops.maximum(peak, pk)
        s = s2
    return (x[0], x[1], x[2], x[3]), peak


def _refine_floats(
    c: _C, vl: _Valve, x: tuple[Any, ...], s: Any, z: Any, h: float
) -> tuple[tuple[Any, Any, Any, Any], Any]:
    """:func:`_refine` of a few rows, one at a time on Python floats (MATH).

    The single plant's own arithmetic (from the same state, a row's refinement is
    its single plant's bit for bit); a numpy refinement costs ~20 sub-steps of
    call overhead whatever the number of rows, so for a few rows floats are ~10x
    cheaper.
    """
    n = int(x[0].size)

    def columns(t: Any) -> list[list[float]]:
        return [f.tolist() if np.ndim(f) else [float(f)] * n for f in t]

    cc, vv, xx = columns(c), columns(vl), columns(x)
    ss, zz = s.tolist(), z.tolist()
    out = np.empty((4, n))
    peak = np.empty(n)
    for j in range(n):
        xj, pj = _refine(
            _C(*(f[j] for f in cc)),
            _Valve(*(f[j] for f in vv)),
            MATH,
            tuple(f[j] for f in xx),
            ss[j],
            zz[j],
            h,
        )
        out[:, j] = xj
        peak[j] = pj
    return (out[0], out[1], out[2], out[3]), peak


def _period(
    c: _C, vl: _Valve, ops: Backend, state: tuple[Any, ...], u: Any, n: int, h: float
) -> tuple[tuple[Any, ...], Any, Any]:
    """Advance ``state`` by ``n`` sub-steps of ``h`` seconds with ``u`` held.

    Returns the new state, the largest speed (m/s) at which a sub-step entered
    an end stop's contact (0 if none), and the highest chamber pressure (Pa gauge)
    at the start of any sub-step (the end state's is the caller's to check).
    """
    y, v, ma, mb, s, z, yf = state
    # the position filter, exact for y linear over a sub-step:
    # y_f1 = a y_f0 + (1 - a) y0 + (1 - b) (y1 - y0), a = exp(-h/tau_f),
    # b = tau_f (1 - a) / h; tau_f = 0 gives a = b = 0 (y_f = y)
    fa = ops.exp(-h / ops.maximum(vl.tau_f, 1e-300))
    fb = 1.0 - vl.tau_f * (1.0 - fa) / h
    fc = 1.0 - fa
    decay = ops.exp(-h / vl.tau)  # the spool lag's decay over a sub-step
    band = vl.rate * vl.tau  # errors above it are rate limited
    cmd = (u - vl.null) * vl.inv_ur
    cmd = ops.minimum(ops.maximum(cmd, -1.0), 1.0)
    z = ops.minimum(ops.maximum(z, cmd - vl.half_w), cmd + vl.half_w)
    x = (y, v, ma, mb)
    impact = 0.0 * y
    peak = 0.0 * y - math.inf
    for _ in range(n):
        x0y = x[0]
        if ops.any(abs(z - s) > band):
            s1 = _spool_step(ops, vl, s, z, h)
        else:  # the same value as _spool_step's, without its rate-limit branch
            s1 = z - (z - s) * decay
        y1, v1, ma1, mb1, pk = _substep(c, ops, x, s, s1, h)
        x1 = (y1, v1, ma1, mb1)
        peak = ops.maximum(peak, pk)
        # does the sub-step enter a stop's contact (at its end, or at the explicit
        # predictor y + h v its second stage evaluates)?
        yp = ops.minimum(x1[0], x[0] + h * x[1])
        yq = ops.maximum(x1[0], x[0] + h * x[1])
        enter = ((yp < 0.0) > (x[0] < 0.0)) + ((yq > c.L) > (x[0] > c.L))
        if ops.any(enter):
            # The contact (~1000 rad/s) is not resolved by h: redo this sub-step
            # in CONTACT_REFINE parts (measured: the impact of a 10 V extension
            # then matches 400 sub-steps within 0.1 mm instead of bouncing off).
            # In a batch only the rows that enter are redone (the others keep
            # x1, as each row's single plant does).
            impact = ops.maximum(impact, enter * abs(x[1]))
            if isinstance(enter, np.ndarray) and enter.ndim:
                rows = enter > 0
                cr, vr = _take(c, rows), _take(vl, rows)
                xs, sr, zr = tuple(e[rows] for e in x), s[rows], z[rows]
                if xs[0].size <= FLOAT_REFINE_ROWS:
                    xr, pr = _refine_floats(cr, vr, xs, sr, zr, h)
                else:
                    xr, pr = _refine(cr, vr, ops, xs, sr, zr, h)
                for e1, er in zip(x1, xr, strict=True):
                    e1[rows] = er
                peak[rows] = ops.maximum(peak[rows], pr)
            else:
                x1, pr = _refine(c, vl, ops, x, s, z, h)
                peak = ops.maximum(peak, pr)
        yf = fa * yf + fc * x0y + fb * (x1[0] - x0y)
        x = x1
        s = s1
    return (*x, s, z, yf), impact, peak


#: The physics :mod:`eha_gym.core.compiled` compiles into the batch kernel, by the
#: global names through which the functions call each other.
KERNEL_PARTS: dict[str, Any] = {
    "_rates": _rates,
    "_substep": _substep,
    "_spool_step": _spool_step,
    "_refine": _refine,
    "_period": _period,
    "_pressure": _pressure,
    "_C": _C,
    "_Valve": _Valve,
}


# --------------------------------------------------------------------------- public


def chamber_pressures(params: HydraulicParams, x: ArrayLike) -> FloatArray:
    """Gauge chamber pressures ``[p_a, p_b]`` (Pa) of state(s) ``x`` (..., 7)."""
    c = _coeffs(params)
    xa = _as_state(x)
    Va = c.V0a + c.Aa * xa[..., 0]
    Vb = c.V0b + c.Ab * (c.L - xa[..., 0])
    pa, _ = _pressure(c, NUMPY, xa[..., 2], Va)
    pb, _ = _pressure(c, NUMPY, xa[..., 3], Vb)
    return np.stack(np.broadcast_arrays(pa, pb), axis=-1).astype(np.float64)


def oil_volumes(
    params: HydraulicParams, position: float, pa: float, pb: float
) -> tuple[float, float]:
    """Oil ``(m_a, m_b)`` (m^3 at atmospheric pressure) at gauge pressures ``pa, pb``.

    The inverse of the pressure law: ``m = V exp(Phi(P))`` with ``Phi`` of the
    module docstring.
    """
    c = _coeffs(params)

    def phi(p_gauge: float) -> float:
        P = p_gauge + _P0
        return (P - _P0) * c.ib + (c.xp / _P0) * (1.0 - _P0 / P)

    Va = c.V0a + c.Aa * position
    Vb = c.V0b + c.Ab * (c.L - position)
    return Va * math.exp(phi(pa)), Vb * math.exp(phi(pb))


def _friction(p: HydraulicParams, v: float) -> float:
    """Stribeck friction force at velocity ``v`` (N), for :func:`initial_state`."""
    fs = p.coulomb_friction + (p.static_friction - p.coulomb_friction) * math.exp(
        -((v / p.stribeck_velocity) ** 2)
    )
    return fs * math.tanh(v / p.friction_velocity)


def initial_state(params: HydraulicParams, position: float = 0.075) -> FloatArray:
    """Quasi-steady state at ``position`` with the valve at null.

    A zero-lap valve at null is a bridge of four laminar leaks ``G_n``; with a
    single-rod cylinder it holds the rod still only if the load balances the
    pressure force of equal chamber pressures, ``(P_s/2) (A_a - A_b)``; otherwise
    the rod creeps. The state returned is that creep, from the chambers' flow
    balance and the force balance (friction by fixed-point iteration)::

        A_a v = G_n (P_s - 2 p_a + P_t) - C_i (p_a - p_b)
       -A_b v = G_n (P_s - 2 p_b + P_t) + C_i (p_a - p_b)
        p_a A_a - p_b A_b = M g + F_ext + B v + F_f(v)

    Defaults (the 100 kg load balances 982 N): ``p_a = p_b = 20.0 bar``,
    ``v = +0.3 um/s``; with 20 kg: 15.7 and 22.3 bar, ``v = +0.39 mm/s``.

    Parameters
    ----------
    params : HydraulicParams
    position : float
        Rod position, m, in ``[0, stroke]``.

    Returns
    -------
    ndarray, shape (7,)
        ``[y, v, m_a, m_b, 0, 0, y]``.
    """
    pos = rig.check_position(position, params.stroke)
    p = params
    Aa, Ab, Gn, Ci = p.piston_area, p.annulus_area, p.null_leakage, p.internal_leakage
    ssum = p.supply_pressure + p.tank_pressure
    F0 = p.mass * p.gravity + p.load_force
    # sealed chambers (no leakage): any split holds the load; take p_a + p_b = sum
    pa = (F0 + ssum * Ab) / (Aa + Ab)
    pb, v = ssum - pa, 0.0
    if Gn > 0.0:
        M = np.array([[2 * Gn + Ci, -Ci, Aa], [-Ci, 2 * Gn + Ci, -Ab], [Aa, -Ab, 0.0]])
        for _ in range(30):
            F = F0 + p.viscous_friction * v + _friction(p, v)
            sol = np.linalg.solve(M, np.array([Gn * ssum, Gn * ssum, F]))
            v = 0.5 * v + 0.5 * float(sol[2])
        pa, pb = float(sol[0]), float(sol[1])
    ma, mb = oil_volumes(p, pos, pa, pb)
    return np.array([pos, v, ma, mb, 0.0, 0.0, pos])


def sensor_reading(
    params: HydraulicParams | Sequence[HydraulicParams],
    x: ArrayLike,
    noise: ArrayLike = 0.0,
    t: ArrayLike = 0.0,
) -> FloatArray:
    """The position sensor's reading of state(s) ``x``, m (batches of states).

    ``Q(gain (y_f + noise) + bias + drift t)`` with ``y_f = x[..., 6]`` the filtered
    position, ``Q`` the rounding to ``sensor_resolution``: what
    :meth:`HydraulicPlant.measure` returns for the plant's own state.

    Parameters
    ----------
    params : HydraulicParams or sequence of HydraulicParams (one per row)
    x : array_like, shape (..., 7)
    noise : array_like
        White measurement noise added at the converter, m (broadcast).
    t : array_like
        Time since reset, s (for the drift; broadcast).

    Examples
    --------
    >>> p = HydraulicParams(sensor_bias=1e-3)
    >>> round(float(sensor_reading(p, initial_state(p, 0.05))), 12)
    0.051
    """
    xa = _as_state(x)
    if isinstance(params, HydraulicParams):
        sn = _sensor(params)
    else:
        sn = rig.stack_rows(
            _Sensor, [_sensor(p) for p in rig.param_list(params, HydraulicParams)]
        )
    ym = sn.gain * (xa[..., 6] + np.asarray(noise)) + sn.bias + sn.drift * np.asarray(t)
    q = sn.resolution
    rounded = q * np.floor(ym / np.where(q > 0.0, q, 1.0) + 0.5)
    return np.asarray(np.where(q > 0.0, rounded, ym), dtype=np.float64)


def _as_state(x: ArrayLike) -> FloatArray:
    return rig.as_state(x, NX)


def step_rows(
    c: _C, vl: _Valve, x: FloatArray, u: FloatArray, substeps: int, h: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """One control period of the rows ``x`` (n, 7) under ``u`` (n,), no checks.

    ``c`` and ``vl`` are compiled constants (:func:`_coeffs`, :func:`_valve`, or a
    blend of them), scalars for every row or arrays of shape (n,). The kernel of
    :func:`step_batch` and of the v1 vector env; :meth:`HydraulicPlant.step` runs
    the same :func:`_period` on floats. Where numba is installed (and
    ``EHA_GYM_NUMBA`` is not ``0``) it runs the compiled :func:`_period`
    (:mod:`eha_gym.core.compiled`), row by row on floats: the single plant's
    results bit for bit; otherwise :func:`_period` on numpy arrays.

    Returns
    -------
    x1 : ndarray, shape (n, 7)
    impact : ndarray, shape (n,)
        The largest speed (m/s) at which a sub-step entered a stop's contact.
    peak : ndarray, shape (n,)
        The highest chamber pressure at a sub-step's start (Pa gauge).
    pressures : ndarray, shape (n, 2)
        The gauge chamber pressures ``p_a, p_b`` of ``x1`` (Pa), as the single
        plant's failure check computes them (NaN-free only where ``x1`` is finite).
    """
    if compiled.enabled():  # the same _period, compiled (eha_gym.core.compiled)
        tab, key = compiled.row_table((c, vl), (x.shape[0],))
        xc = np.ascontiguousarray(x, dtype=np.float64)
        uc = np.ascontiguousarray(np.broadcast_to(u, x.shape[:1]), dtype=np.float64)
        return compiled.hydraulic_rows(tab, key, xc, uc, substeps, h)
    state = tuple(x[:, i] for i in range(NX))
    n = x.shape[0]
    x1 = np.empty((n, NX))
    pressures = np.empty((n, 2))
    with np.errstate(all="ignore"):  # a diverging row: the caller's test
        out, impact, peak = _period(c, vl, NUMPY, state, u, substeps, h)
        for i, col in enumerate(out):
            x1[:, i] = col
        y1 = x1[:, 0]
        pressures[:, 0] = _pressure(c, NUMPY, x1[:, 2], c.V0a + c.Aa * y1)[0]
        pressures[:, 1] = _pressure(c, NUMPY, x1[:, 3], c.V0b + c.Ab * (c.L - y1))[0]
    return x1, impact, peak, pressures


def step_batch(
    params: HydraulicParams | Sequence[HydraulicParams],
    x: ArrayLike,
    u: ArrayLike,
    dt: float = 0.05,
    substeps: int = DEFAULT_SUBSTEPS,
) -> FloatArray:
    """Advance a batch of states by one control period, the command held.

    Parameters
    ----------
    params : HydraulicParams or sequence of HydraulicParams
        One set for all rows, or one per row (length ``n``).
    x : array_like, shape (n, 7)
    u : array_like, shape (n,)
        Valve voltages, V.
    dt, substeps
        Control period (s) and ROS2 sub-steps.

    Returns
    -------
    ndarray, shape (n, 7)
        No failure checks (the single plant raises :class:`PlantFailure`).

    Examples
    --------
    >>> p = HydraulicParams()
    >>> x0 = np.stack([initial_state(p)] * 2)
    >>> x1 = step_batch(p, x0, [1.0, -1.0])
    >>> bool(x1[0, 0] > 0.075 > x1[1, 0])
    True
    """
    c: Any
    vl: Any
    if isinstance(params, HydraulicParams):  # floats: no (1,)-shaped broadcasts
        c, vl = _coeffs(params), _valve(params)
    else:
        plist = rig.param_list(params, HydraulicParams)
        c = rig.stack_rows(_C, [_coeffs(p) for p in plist])
        vl = rig.stack_rows(_Valve, [_valve(p) for p in plist])
    if compiled.enabled():  # the same _period, compiled (eha_gym.core.compiled)
        return compiled.batch_step(
            compiled.hydraulic_rows, (c, vl), x, u, NX, dt, substeps
        )

    def advance(st: tuple[Any, ...], ua: FloatArray, n: int, h: float) -> Any:
        return _period(c, vl, NUMPY, st, ua, n, h)[0]

    return rig.batch_step(advance, x, u, NX, dt, substeps)


# --------------------------------------------------------------------------- plant

Schedule = Sequence[
    tuple[float, HydraulicParams] | tuple[float, HydraulicParams, float]
]


def normalise_schedule(
    schedule: HydraulicParams | Schedule,
) -> list[tuple[float, HydraulicParams, float]]:
    """Check a schedule; return ``[(t_i, p_i, ramp_i), ...]``.

    Parameters
    ----------
    schedule : HydraulicParams or sequence of (t, params) or (t, params, ramp)
        ``p_i`` is reached at ``t_i + ramp_i``: from ``t_i`` the coefficients move
        linearly from those of ``p_{i-1}`` to ``p_i`` over ``ramp_i`` seconds (a
        drift; ``ramp_i = 0``, the default, is a step). The first entry is at 0.

    Raises
    ------
    ValueError
        Naming the bad entry.
    """
    if isinstance(schedule, HydraulicParams):
        return [(0.0, schedule, 0.0)]
    out: list[tuple[float, HydraulicParams, float]] = []
    try:
        entries = list(schedule)
    except TypeError as e:
        raise ValueError(
            "schedule must be HydraulicParams or a sequence of (time, HydraulicParams"
            f"[, ramp]) entries, got {schedule!r}"
        ) from e
    for entry in entries:
        if not isinstance(entry, tuple) or len(entry) not in (2, 3):
            raise ValueError(
                f"schedule entry must be (time, HydraulicParams[, ramp]), got {entry!r}"
            )
        t, p = float(entry[0]), entry[1]
        ramp = float(entry[2]) if len(entry) == 3 else 0.0
        if not isinstance(p, HydraulicParams):
            raise ValueError(f"schedule entry at t={t:g} is not HydraulicParams: {p!r}")
        if not (math.isfinite(ramp) and ramp >= 0.0):
            raise ValueError(f"ramp at t={t:g} must be finite and >= 0, got {ramp!r}")
        out.append((t, p, ramp))
    if not out:
        raise ValueError("schedule must not be empty")
    times = [t for t, _, _ in out]
    if times[0] != 0.0:
        raise ValueError(f"schedule must start at time 0.0, got {times[0]!r}")
    ends = [t + r for t, _, r in out]
    if any(not math.isfinite(t) for t in times) or any(
        b < a for a, b in zip(ends[:-1], times[1:], strict=True)
    ):
        raise ValueError(
            f"schedule times must be finite, increasing, and each ramp must end "
            f"before the next entry, got {[(t, r) for t, _, r in out]}"
        )
    return out


class HydraulicPlant(rig.RigPlant):
    """The v1 rig as a sampled plant: valve voltage in, rod position out.

    Parameters
    ----------
    schedule : HydraulicParams or sequence of (t, params[, ramp])
        See :func:`normalise_schedule`: steps and drifts of any parameter.
    dt : float
        Control period, s.
    substeps : int
        ROS2 sub-steps per period.
    initial_position : float
        Position of the quasi-steady start (:func:`initial_state`), m.

    Notes
    -----
    ``step(u)`` integrates ``[k dt, (k+1) dt]`` with the coefficients in force at
    ``(k+1) dt`` (as the ARX plants compute ``y(k+1)`` with ``theta(k+1)``). It
    returns the true position; :meth:`measure` is the position sensor (bias, drift,
    gain, quantisation), applied by the env to the noisy reading.

    Raises
    ------
    PlantFailure
        From :meth:`step`, when the piston hits a stop faster than
        ``max_impact_velocity`` or a chamber exceeds ``pressure_rating``.
    """

    def __init__(
        self,
        schedule: HydraulicParams | Schedule,
        *,
        dt: float = 0.05,
        substeps: int = DEFAULT_SUBSTEPS,
        initial_position: float = 0.075,
    ) -> None:
        self._init_timing(dt, substeps)
        self._schedule = normalise_schedule(schedule)
        p0 = self._schedule[0][1]
        self.position_limits: tuple[float, float] = (0.0, p0.stroke)
        self.initial_position = float(initial_position)
        self._x0 = tuple(float(e) for e in initial_state(p0, initial_position))
        self._compiled = [
            (_coeffs(p), _valve(p), _sensor(p)) for _, p, _ in self._schedule
        ]
        self._k = 0
        self._index = 0
        self._state = self._x0
        self._cv = self._compiled[0]
        # the compiled kernel's row of the constants in force, and whose they are
        self._tab: np.ndarray | None = None
        self._tab_of: _C | None = None
        self._row: compiled.OneRow | None = None  # its buffers, made on first use
        pa0, pb0 = chamber_pressures(p0, np.array(self._x0))
        self._p0 = (float(pa0), float(pb0))
        self._pressures = self._p0

    def _at(self, t: float) -> tuple[int, tuple[_C, _Valve, _Sensor]]:
        """Index of the entry in force at time ``t`` and its (blended) constants."""
        i = 0
        for j, (tj, _, _) in enumerate(self._schedule):
            if tj <= t + 1e-9 * self.dt:
                i = j
        cv = self._compiled[i]
        t_i, _, ramp = self._schedule[i]
        if i > 0 and ramp > 0.0 and t < t_i + ramp:
            w = (t - t_i) / ramp
            c0, v0, s0 = self._compiled[i - 1]
            c, vl, sn = cv
            cv = (
                _blend(c0, c, w),
                _Valve(*(a + w * (b - a) for a, b in zip(v0, vl, strict=True))),
                _Sensor(*(a + w * (b - a) for a, b in zip(s0, sn, strict=True))),
            )
        return i, cv

    @property
    def params(self) -> HydraulicParams:
        """The parameters of the entry in force (the target of a running drift)."""
        return self._schedule[self._index][1]

    @property
    def initial_pressures(self) -> tuple[float, float]:
        """Gauge chamber pressures ``(p_a, p_b)`` of the initial state, Pa."""
        return self._p0

    def constants_at(self, k: int) -> tuple[int, Any, bool]:
        """What :meth:`step` integrates the period ending at sample ``k`` with.

        Returns
        -------
        index : int
            The schedule entry in force (its parameters: ``schedule[index][1]``).
        constants : tuple
            The compiled ``(coefficients, valve, sensor)`` constants of
            :func:`step_rows` and of the sensor; for ``k = 0`` those of the reset.
        drifting : bool
            Whether they are a blend of two entries (inside a ramp).
        """
        if k <= 0 or len(self._schedule) == 1:
            return 0, self._compiled[0], False
        i, cv = self._at(k * self.dt)
        return i, cv, cv is not self._compiled[i]

    @property
    def schedule(self) -> list[tuple[float, HydraulicParams, float]]:
        """The normalised schedule ``[(t_i, p_i, ramp_i), ...]`` (a copy)."""
        return list(self._schedule)

    def reset(self, rng: np.random.Generator | None = None) -> float:
        """Back to the initial state; return the true position (m). ``rng`` unused."""
        del rng
        self._k = 0
        self._index = 0
        self._cv = self._compiled[0]
        self._state = self._x0
        self._pressures = self._p0
        return self._state[0]

    def step(self, u: float) -> float:
        """Apply ``u`` volts for one period; return the true position y(k+1), m."""
        uf = self._command(u)
        if len(self._schedule) > 1:
            self._index, self._cv = self._at(self._k * self.dt)
        c, vl, _ = self._cv
        if compiled.enabled():  # the same _period, compiled: the same bits
            tab = self._tab
            if tab is None or self._tab_of is not c:  # (a drift: new constants)
                tab = self._tab = compiled.row_table((c, vl), (1,))[0]
                self._tab_of = c
            if self._row is None:
                self._row = compiled.OneRow(NX)
            st, impact, peak = self._row.hydraulic(
                tab, self._state, uf, self.substeps, self._h
            )
        else:
            st, impact, peak = _period(
                c, vl, MATH, self._state, uf, self.substeps, self._h
            )
        self._accept(st, uf)
        self._check_failure(c, impact, peak)
        return st[0]

    def _check_failure(self, c: _C, impact: float, peak: float) -> None:
        """Raise PlantFailure on a hard impact or a chamber above its rating.

        The rating is checked at every sub-step boundary of the period just
        integrated (``peak``: its start and inner boundaries; the end state's
        pressures are computed here and kept for :meth:`state_info`).
        """
        y = self._state[0]
        p = self.params
        Va = c.V0a + c.Aa * y
        Vb = c.V0b + c.Ab * (c.L - y)
        pa = _pressure(c, MATH, self._state[2], Va)[0]
        pb = _pressure(c, MATH, self._state[3], Vb)[0]
        self._pressures = (pa, pb)  # (those of the new state, a failure's too)
        if impact > p.max_impact_velocity:
            raise PlantFailure(
                "end_stop_impact",
                f"piston hit an end stop at {impact:.3g} m/s "
                f"(max_impact_velocity {p.max_impact_velocity:g} m/s)",
            )
        peak = max(pa, pb, peak)
        if peak > p.pressure_rating:
            raise PlantFailure(
                "overpressure",
                f"chamber pressure {peak / 1e5:.4g} bar above the rating "
                f"{p.pressure_rating / 1e5:g} bar",
            )

    def measure(self, y_noisy: float, k: int) -> float:
        """Position sensor at sample ``k``: ``Q(gain (y_f + n) + bias + drift t)``, m.

        ``y_f`` is the filtered position (state 6), ``n = y_noisy - y`` the
        reading's noise (added after the filter, at the converter); ``Q`` rounds to
        the resolution; the constants are those of the current step (blended
        during a drift).
        """
        sn = self._cv[2]
        y_f = self._state[6] + (y_noisy - self._state[0])
        ym = sn.gain * y_f + sn.bias + sn.drift * k * self.dt
        q = sn.resolution
        return q * math.floor(ym / q + 0.5) if q > 0.0 else ym

    @property
    def theta(self) -> FloatArray:
        """Reference ARX ``[a1, a2, a3, b1, b2, b3]`` of the entry in force."""
        return reference_arx(self.params, self.dt)

    def state_info(self) -> dict[str, float]:
        """Physical state in SI units.

        Returns
        -------
        dict
            ``position`` (m), ``velocity`` (m/s), ``pressure_a``, ``pressure_b``
            and ``load_pressure`` (``p_a - p_b A_b / A_a``), Pa gauge,
            ``spool_position`` (-) and ``filtered_position`` (m).
        """
        y, v, _, _, s, _, y_f = self._state
        p = self.params
        # the pressures _check_failure computed (the numpy path costs ~40 % of a step)
        pa, pb = self._pressures
        return {
            "position": y,
            "velocity": v,
            "pressure_a": float(pa),
            "pressure_b": float(pb),
            "load_pressure": float(pa - pb * p.annulus_area / p.piston_area),
            "spool_position": s,
            "filtered_position": y_f,
        }


# ------------------------------------------------------------------ identification


def identification_experiment(
    params: HydraulicParams,
    *,
    dt: float = 0.05,
    n_samples: int = 1000,
    amplitude: float = 2.0,
    hold: int = 2,
    feedback_gain: float = 30.0,
    position: float = 0.075,
    substeps: int = DEFAULT_SUBSTEPS,
    seed: int = 0,
) -> tuple[FloatArray, FloatArray]:
    """The paper's offline identification experiment on the v1 rig (50 s at 50 ms).

    ``u(k) = amplitude e(k) - feedback_gain (y(k) - position)``, ``e`` a random
    +-1 sequence switching with probability 1/2 every ``hold`` samples, seeded by
    ``seed``; the weak position feedback keeps the integrating rod inside the
    stroke (the paper's "regulator in the EHA system"); ``substeps`` as
    :class:`HydraulicPlant`'s.

    Returns
    -------
    u : ndarray, shape (N,)
        Valve voltage over ``[k dt, (k+1) dt)``, V.
    y : ndarray, shape (N,)
        Measured rod position (:meth:`HydraulicPlant.measure`, no noise) at ``k dt``, m.
    """
    plant = HydraulicPlant(params, dt=dt, substeps=substeps, initial_position=position)
    prbs = (n_samples, amplitude, hold, seed)
    u_max = params.rated_voltage
    return rig.identification_loop(
        plant, prbs, position, feedback_gain, u_max, measure=plant.measure
    )


@lru_cache(maxsize=64)
def _reference_arx_cached(params: HydraulicParams, dt: float) -> tuple[float, ...]:
    u, y = identification_experiment(params, dt=dt)
    return tuple(float(t) for t in fit_arx3(u, y))


def reference_arx(params: HydraulicParams, dt: float = 0.05) -> FloatArray:
    """Third-order ARX ``[a1, a2, a3, b1, b2, b3]`` identified from ``params``.

    :func:`eha_gym.core.arx_fit.fit_arx3` on :func:`identification_experiment`
    (cached per ``(params, dt)``; ~0.3 s the first time).
    """
    rig.check_substeps(dt, 1)
    return np.array(_reference_arx_cached(params, float(dt)))


def default_schedule() -> list[tuple[float, HydraulicParams, float]]:
    """Default schedule of ``EHA-Physical-v1``: nominal, then a supply drop at 25 s.

    The supply pressure falls from 40 to 25 bar (a worn pump or a drifting relief
    valve): the identified model's 1 s step response changes by 22 %
    (``docs/PHYSICAL.md``).
    """
    nominal = HydraulicParams()
    return [(0.0, nominal, 0.0), (25.0, replace(nominal, supply_pressure=2.5e6), 0.0)]


def env_schedule(
    schedule: Any, change_time: Any, duration: float, dt: float = 0.05
) -> tuple[list[Any], Any]:
    """The env's physical schedule for ``EHA-Physical-v1`` and its reference models.

    Parameters
    ----------
    schedule : None, HydraulicParams or sequence of (t, params[, ramp])
        None: :func:`default_schedule` (its change at ``change_time``; none if
        ``change_time`` is None).
    change_time : float or None
        Time of the default change, s (only with ``schedule=None``).
    duration : float
        Episode length, s (the change must fall inside).
    dt : float
        Sampling period, s.

    Returns
    -------
    entries : list of (float, HydraulicParams, float)
    models : eha_gym.core.models.ModelSchedule
        The identified ARX model (:func:`reference_arx`) of each entry, in force
        from the entry's time (a drift's model is its target's).
    """
    if schedule is None:
        entries = default_schedule()
        if change_time is None:
            entries = entries[:1]
        else:
            t = float(change_time)
            if not (math.isfinite(t) and 0.0 < t < duration):
                raise ValueError(
                    f"change time {change_time!r} s lies outside the episode "
                    f"(0, {duration}) s"
                )
            entries = [entries[0], (t, entries[1][1], 0.0)]
    else:
        entries = normalise_schedule(schedule)
    models = rig.reference_schedule(
        entries, reference_arx, dt, "identified ARX of the v1 rig"
    )
    return entries, models


#: Physical change families: name -> (what changes, the changed parameters of a
#: nominal set). ``docs/PHYSICAL.md`` gives each one's change of the identified
#: third-order ARX model (:func:`model_change`).
SCENARIO_FAMILIES: dict[
    str, tuple[str, Callable[[HydraulicParams], HydraulicParams]]
] = {
    "supply_pressure_drop": (
        "supply 40 -> 25 bar (worn pump, drifting relief valve)",
        lambda p: replace(p, supply_pressure=2.5e6),
    ),
    "entrained_air": (
        "free air 0.5 -> 10 % (a badly bled, foaming system)",
        lambda p: replace(p, air_fraction=0.10),
    ),
    "seal_wear": (
        "cross-piston leakage 1e-13 -> 3e-11 m^3/(s Pa) (worn piston seal)",
        lambda p: replace(p, internal_leakage=3e-11),
    ),
    "load_mass": (
        "moving mass 100 -> 200 kg (payload doubled)",
        lambda p: replace(p, mass=200.0),
    ),
    "valve_wear": (
        "eroded metering edges: 3 % underlap, null leakage x10",
        lambda p: replace(p, lap=-0.03, null_leakage=5e-12),
    ),
    "pump_flow_loss": (
        "pump delivery 36 -> 2.5 L/min (worn pump, no accumulator)",
        lambda p: replace(p, pump_flow=4.2e-5),
    ),
}


def model_change(theta0: ArrayLike, theta1: ArrayLike, n: int = 20) -> float:
    """Relative change of an ARX model's step response over ``n`` samples.

    ``||s1 - s0|| / ||s0||`` with ``s`` the response of
    ``y(k) = -a1 y(k-1) - a2 y(k-2) - a3 y(k-3) + b1 u(k-1) + b2 u(k-2) + b3 u(k-3)``
    to a unit step (1 s at 50 ms for ``n = 20``). Unlike ``||theta1 - theta0||``,
    dominated by the A coefficients of the near-integrator, it moves with the gain
    a controller designed on the model sees.

    Examples
    --------
    >>> th = [-1.0, 0.0, 0.0, 0.01, 0.0, 0.0]  # an integrator
    >>> model_change(th, [-1.0, 0.0, 0.0, 0.011, 0.0, 0.0])  # 10 % more gain
    0.1
    """
    responses = []
    for th in (theta0, theta1):
        t = np.asarray(th, dtype=np.float64)
        if t.shape != (6,) or not np.all(np.isfinite(t)):
            raise ValueError(f"theta must be 6 finite numbers, got {th!r}")
        y = [0.0, 0.0, 0.0]
        b = float(t[3] + t[4] + t[5])
        for _ in range(n):
            y.append(-t[0] * y[-1] - t[1] * y[-2] - t[2] * y[-3] + b)
        responses.append(np.array(y[3:]))
    s0, s1 = responses
    return round(float(np.linalg.norm(s1 - s0) / np.linalg.norm(s0)), 12)
