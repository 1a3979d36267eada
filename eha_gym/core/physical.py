"""Physics-based nonlinear plant of the rig: a valve-controlled single-rod cylinder.

The rig of Ghazali et al. (2011), Section V: a single-ended, double-acting cylinder
(40 mm bore, 25 mm rod, 150 mm stroke) driven by a proportional valve, with a wire
displacement sensor on the rod. This module models it from first principles
(Merritt 1967, chs. 5 and 6) and calibrates it so that the third-order ARX model a
least-squares fit identifies from it is close to the paper's identified model H.

State (``NX = 6``, index: meaning, unit)::

    0  y    rod position (0 = fully retracted)     m
    1  v    rod velocity                           m/s
    2  p_a  piston (cap) side chamber pressure     Pa (gauge)
    3  p_b  rod (annulus) side chamber pressure    Pa (gauge)
    4  s    spool position, normalised to [-1, 1]  -
    5  c    amplifier / solenoid output, [-1, 1]   -

Input: valve voltage ``u`` (V); ``u_rated`` volts give full spool stroke, beyond that
the amplifier saturates (spool saturation).

Equations (``A_a``, ``A_b`` piston and annulus areas, ``s+ = max(s, 0)``,
``s- = max(-s, 0)``, ``r(x) = x / (x^2 + delta^2)^(1/4)`` the regularised signed
square root of Modelica's ``regRoot``)::

    tau_a c' = sat(u / u_rated) - c                     amplifier + solenoid lag
    tau_s s' = c - s                                    spool lag
    Q_a = K_v (s+ r(P_s - p_a) - s- r(p_a - P_t))       metering edges P->A, A->T
    Q_b = K_vB (s- r(P_s - p_b) - s+ r(p_b - P_t))      metering edges P->B, B->T
    V_a = V_0a + A_a y,   V_b = V_0b + A_b (L - y)
    p_a' = beta_e / V_a (Q_a - A_a v - C_i (p_a - p_b) - C_e (p_a - P_t))
    p_b' = beta_e / V_b (Q_b + A_b v + C_i (p_a - p_b) - C_e (p_b - P_t))
    M v' = p_a A_a - p_b A_b - M g - F_load - k (y - y_k) - B v - F_c tanh(v / v_c)
    y'   = v

with the end stops ``0 <= y <= L`` enforced by projection after every sub-step
(position clamped, the velocity component into the stop set to zero: a perfectly
inelastic stop) and the pressures clamped into ``[P_t, P_s]`` (cavitation below the
tank pressure and pressures above the relief setting are not modelled).

Which physical element gives which pole of H (``a3`` negative, poles 0.9976, 0.7185,
0.1249, i.e. s = -0.047, -6.61, -41.6 rad/s):

* s = -41.6 rad/s: the spool's first-order lag, ``tau_spool`` (1/38 s: the fit
  places the pole slightly faster than the lag itself).
* s = -6.61 rad/s: the amplifier card and solenoid (the card's command filter /
  ramp and the solenoid's force build-up), ``tau_amplifier``.
* s = -0.047 rad/s: the near-integrator (flow -> position) is made slightly leaky by a
  weak load spring ``k`` acting against the flow-pressure coefficient ``K_c`` of the
  open valve (the leakage ``C_tp`` is two orders smaller): pole ~
  ``-k (K_c + C_tp) / A_p^2``, so it depends on the excitation's amplitude.
* The hydraulic mode (``omega_n`` ~ 365 rad/s for the defaults) is far above the
  Nyquist frequency of the 50 ms loop (62.8 rad/s); it only shapes the response
  within a sample.
* The load's weight (vertical rig, 100 kg at 40 bar) balances the extend and retract
  velocity gains of the single-rod cylinder with its symmetric valve; without it they
  differ by sqrt(A_a/A_b) = 1.28 and an ARX fit's third pole moves to ~0.27.

Calibration result (``reference_arx(PhysicalParams())``, the standard experiment of
:func:`identification_experiment`): poles 0.9978, 0.7209, 0.1284 (s = -0.045,
-6.54, -41.1 rad/s; H: 0.9976, 0.7185, 0.1249), near-integrator gain 0.242 m/s per
volt (H: 0.243), ``theta = [-1.8471, 0.93997, -0.092347, 7.13e-4, 1.953e-3,
2.82e-4]``. B differs from H's ``[0.01176, -0.01463, 0.00589]`` (whose complex zeros
nearly cancel the 0.7185 pole): a chain of lags before an integrator cannot give H's
large b1; only the poles and the DC structure were calibrated. Excitation seeds 1 and
2 give poles within 0.003, 0.01, 0.03 of H's.

Default mid-episode change (:func:`default_physical_schedule`): at 25 s half of the
load is removed (100 kg -> 50 kg). The identified poles move to 0.9995, 0.7057,
0.2095 and ``||theta' - theta|| / ||theta||`` = 7.3 % (5.2-7.3 % over excitation
seeds), as H -> H' moves the paper's model by 6.0 %. (H' itself, with a pole at
1.22 or a complex unstable pair, has no physical counterpart here.)

Flow gain: H's 0.243 m/s per volt means 18 L/min per volt into the 40 mm bore,
2.4 m/s at 10 V; the calibrated valve (216 L/min per edge at 35 bar) is far larger
than a 40 mm cylinder would normally get. The paper's units may differ
(docs/PAPER_NOTES.md).

Integration: the valve states are linear with ``u`` held over the control period and
are advanced exactly (the matrix exponential of the two cascaded lags). The
mechanical-hydraulic part ``(y, v, p_a, p_b)`` is stiff (the hydraulic mode, the
friction slope ``F_c / v_c`` and, near zero pressure drop, the slope of ``r``), so it
is integrated with the second-order, L-stable, linearly implicit Rosenbrock method
ROS2 of Verwer et al. (1999), with ``gamma = 1 + 1/sqrt(2)`` and an analytic
Jacobian of the ``(v, p_a, p_b)`` block (a 3x3 solve in closed form per sub-step).
ROS2 is a W-method: it stays second order when the matrix is only an approximation of
the Jacobian (here the weak ``y`` couplings are left out). ``DEFAULT_SUBSTEPS = 10``
sub-steps of 5 ms per 50 ms period: halving the sub-step changes a 50 s trajectory
under random commands by less than ``CONVERGENCE_TOLERANCE`` = 0.05 mm (see the
tests). Because the spool moves within a sub-step, the ``df/dt = df/ds s'`` term of
the non-autonomous Rosenbrock form is included: without it ROS2 lags a stiff
quasi-static state by ~0.7 h its rate and the method drops to first order.
Measured speed on the project's 2-core machine: ~10,000-15,000 control steps per
second single-env (Python floats), ~60,000 env-steps per second batched (n = 256).

The physics is written once (:func:`_rates`, :func:`_period`) in plain arithmetic
over a small backend of elementwise functions, so that the same code runs on Python
floats (the single-environment hot path, ~10x faster than numpy on 0-d arrays) and
on numpy arrays of any leading shape (:func:`step_batch`, :func:`derivatives`);
where numba is installed :func:`step_batch` and :meth:`PhysicalPlant.step` run the
same functions compiled, row by row on floats (:mod:`eha_gym.core.compiled`: the
float path's results bit for bit; a period ~3 us instead of ~67 us). The backend, the
3x3 solve of ROS2 and the checks are :mod:`eha_gym.core.rig`'s, shared with
``EHA-Physical-v1``.

References
----------
.. [1] H. E. Merritt, *Hydraulic Control Systems*, Wiley, 1967 (chs. 3, 5, 6:
   orifice flow, valve coefficients, bulk modulus, the linearised actuator).
.. [2] R. Ghazali et al., "Self-tuning control of an electro-hydraulic actuator
   system", IJSSIS 4(2), 2011 (Section V: the rig; Table 2 and Eq. 15: model H).
.. [3] J. G. Verwer, E. J. Spee, J. G. Blom and W. Hundsdorfer, "A second-order
   Rosenbrock method applied to photochemical dispersion problems", SIAM J. Sci.
   Comput. 20(4), 1999, pp. 1456-1480 (ROS2).
.. [4] Modelica Standard Library, ``Modelica.Fluid.Utilities.regRoot`` (the
   regularised square root).
.. [5] Moog D633/D634 series data sheet (rated flow at 35 bar pressure drop per
   metering land), Bosch Rexroth 4WRE data sheet (proportional valve step response).

Examples
--------
>>> import numpy as np
>>> from eha_gym.core.physical import PhysicalPlant, PhysicalParams
>>> plant = PhysicalPlant(PhysicalParams())
>>> plant.reset(np.random.default_rng(0))
0.075
>>> y = [plant.step(1.0) for _ in range(10)]
>>> bool(y[-1] > 0.075)
True
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import lru_cache
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from eha_gym.core import compiled
from eha_gym.core.arx_fit import arx_least_squares
from eha_gym.core.rig import (
    GAMMA,
    MATH,
    NUMPY,
    NX,
    Backend,
    Cylinder,
    FloatArray,
    RigPlant,
    as_state,
    batch_step,
    check_cylinder,
    check_position,
    check_substeps,
    clip_array,
    coerce_real_fields,
    identification_loop,
    inverse3,
    param_list,
    ros2_update,
    solve3,
    stack_rows,
    timed_pairs,
)

__all__ = [
    "CONVERGENCE_TOLERANCE",
    "DEFAULT_SENSOR_NOISE_STD",
    "DEFAULT_SUBSTEPS",
    "NX",
    "STATE_NAMES",
    "MerrittModel",
    "PhysicalParams",
    "PhysicalPlant",
    "default_physical_schedule",
    "derivatives",
    "fit_arx3",
    "identification_experiment",
    "initial_state",
    "jacobian",
    "linearize",
    "merritt_model",
    "physical_schedule",
    "reference_arx",
    "step_batch",
]

STATE_NAMES = (
    "position",
    "velocity",
    "pressure_a",
    "pressure_b",
    "spool_position",
    "amplifier_output",
)
"""Names of the state components, in order."""

DEFAULT_SUBSTEPS = 10
"""ROS2 sub-steps per control period (5 ms at Ts = 50 ms)."""

CONVERGENCE_TOLERANCE = 5e-5
"""Max |y| difference (m) over a 50 s trajectory between ``DEFAULT_SUBSTEPS`` and twice
as many (random +-1 V commands held for 1-4 samples plus a 30 V/m position feedback;
measured 2.9e-5 to 3.5e-5 m over three seeds, 7e-6 to 1e-5 m for 20 vs 40: second
order). Below the sensor noise :data:`DEFAULT_SENSOR_NOISE_STD`."""

DEFAULT_SENSOR_NOISE_STD = 5e-5
"""Recommended measurement noise std (m) of the wire displacement sensor.

A draw-wire potentiometer sensor of 150-250 mm range (e.g. ASM WS10, Celesco SP1) is
specified with ~0.1 % of full scale linearity, resolution "essentially infinite"
(potentiometric) and repeatability of +-0.05-0.1 mm; read through a 12-bit DAQ over
~0.2 m the quantisation alone is 0.05 mm / sqrt(12) ~ 1.5e-5 m. 5e-5 m (0.05 mm) is
the white-noise std this suggests. It is well below the paper's one-step prediction
error (Table 1: loss 1.03e-7 m^2, std ~3e-4 m), which also holds model error.
"""


def _positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be a finite positive number, got {value!r}")


def _nonnegative(name: str, value: float) -> None:
    if not (math.isfinite(value) and value >= 0.0):
        raise ValueError(f"{name} must be a finite non-negative number, got {value!r}")


@dataclass(frozen=True)
class PhysicalParams(Cylinder):
    """Parameters of the valve-controlled single-rod cylinder (SI units).

    Each field's docstring gives its unit and its source. Defaults describe the
    paper's rig (Section V) and are calibrated so that a third-order ARX fit of the
    plant's response to :func:`identification_experiment` has poles close to those
    of H (see :func:`reference_arx` and the module docstring).

    Raises
    ------
    ValueError
        In ``__post_init__``, naming the field and the value, when a value is not
        finite, not positive where it must be, the rod is not thinner than the bore,
        the tank pressure is not below the supply pressure, or the spring's neutral
        position lies outside the stroke.

    Examples
    --------
    >>> p = PhysicalParams()
    >>> round(p.piston_area * 1e4, 3), round(p.annulus_area * 1e4, 3)
    (12.566, 7.658)
    >>> PhysicalParams(rod_diameter=0.05)
    Traceback (most recent call last):
    ...
    ValueError: rod_diameter must be smaller than bore_diameter (0.04 m), got 0.05
    """

    bore_diameter: float = 0.040
    """Piston (bore) diameter, m. Paper, Section V: 40 mm."""
    rod_diameter: float = 0.025
    """Rod diameter, m. Paper, Section V: 25 mm."""
    stroke: float = 0.150
    """Stroke length L, m; end stops at 0 and L. Paper, Section V: 150 mm."""
    dead_volume_a: float = 3.0e-5
    """Cap-side dead volume (cylinder end cap, ports, valve-to-cylinder hose), m^3.
    Assumed: ~1 m of 1/4-inch hose (3.2e-5 m^3/m) less fittings."""
    dead_volume_b: float = 3.0e-5
    """Rod-side dead volume, m^3. Assumed as ``dead_volume_a``."""
    bulk_modulus: float = 6.9e8
    """Effective bulk modulus beta_e of oil, hoses and entrained air, Pa. Merritt
    (1967, sec. 2.6) recommends 100,000 psi = 6.9e8 Pa for design."""
    mass: float = 100.0
    """Moving mass M_t (piston, rod, attached load), kg. Assumed (the paper gives
    none). Its weight ``M_t g`` near ``(A_a - A_b) P_s / 2`` (981 N here) balances
    the extend and retract velocity gains of the single-rod cylinder (with no load
    they differ by sqrt(A_a/A_b) = 1.28, which biases an ARX fit's third pole to
    ~0.27 and makes it excitation dependent). It sets the hydraulic mode (~350
    rad/s), far above the loop's bandwidth."""
    viscous_friction: float = 1000.0
    """Viscous friction coefficient B_p, N s/m. Assumed; typical of a 40 mm cylinder
    with elastomer seals."""
    coulomb_friction: float = 40.0
    """Coulomb (seal) friction force F_c, N. Assumed; ~0.8 % of the stall force
    at 40 bar, in line with seal manufacturers' figures for a 40 mm piston."""
    coulomb_velocity: float = 1.0e-3
    """Velocity scale v_c of the tanh smoothing of Coulomb friction, m/s."""
    spring_stiffness: float = 4.5e3
    """Stiffness k of the weak load spring acting on the rod, N/m. Calibration:
    with the valve's flow-pressure coefficient and the leakage it makes the near
    integrator leak like H's pole at 0.9976 (s = -0.047 rad/s)."""
    spring_neutral_position: float = 0.075
    """Rod position y_k at which the load spring is relaxed, m (mid-stroke)."""
    gravity: float = 9.81
    """Component of the gravitational acceleration along the rod, m/s^2, positive
    pushing the rod in. The paper's rig is vertical with the load on top of the rod
    (Fig. 1: "M_t is the mass attached at the top of cylinder rod"): 9.81. Use 0 for
    a horizontal cylinder."""
    load_force: float = 0.0
    """Additional constant external force on the rod, N, positive pushing it in."""
    supply_pressure: float = 4.0e6
    """Supply pressure P_s (relief valve setting), Pa. Assumed 40 bar, a bench rig's
    setting (the paper's pressure gauge reading is not given)."""
    tank_pressure: float = 0.0
    """Tank (return) pressure P_t, Pa (gauge); pressures are clamped at it."""
    rated_flow: float = 3.6e-3
    """Flow through one fully open metering edge at ``rated_pressure_drop``, m^3/s
    (3.6e-3 m^3/s = 216 L/min). Calibration: sets the flow gain so that the rod
    velocity per volt matches H's near-integrator gain (0.243 m/s per V)."""
    valve_flow_ratio: float = 1.0
    """Flow coefficient of the B-port edges (P->B, B->T) relative to the A-port edges
    (P->A, A->T), -. 1.0: the symmetric 4/3 valve of the rig. Values < 1 model the
    spools that data sheets offer for differential cylinders (e.g. Q_A : Q_B = 2 : 1);
    they equalise the chamber pressures of both directions, not the velocities."""
    rated_pressure_drop: float = 3.5e6
    """Pressure drop per metering edge at which ``rated_flow`` is specified, Pa
    (35 bar per land, the usual data-sheet rating, e.g. Moog D633/D634)."""
    pressure_smoothing: float = 1.0e5
    """Pressure scale delta of the regularised square root r(x), Pa (1 bar): below
    it the orifice flow turns laminar-like (linear in x) so the integrator is
    well-behaved at zero pressure drop."""
    internal_leakage: float = 2.0e-13
    """Cross-piston (internal) leakage coefficient C_i, m^3/(s Pa). Merritt's
    C_ip; 2e-12 is 0.12 L/min at 10 bar, a new piston seal."""
    external_leakage: float = 1.0e-15
    """External leakage coefficient C_e of each chamber to tank, m^3/(s Pa)."""
    rated_voltage: float = 10.0
    """Valve command for full spool stroke, V (the +-10 V input of a proportional
    valve's amplifier card). Beyond it the amplifier (and so the spool) saturates."""
    tau_amplifier: float = 1.0 / 6.61
    """Time constant of the amplifier card's command filter and the solenoid, s.
    Calibration: gives H's pole at 0.7185 (s = -6.6 rad/s)."""
    tau_spool: float = 1.0 / 38.0
    """Time constant of the spool's position loop, s. Calibration: gives H's pole at
    0.1249 (s = -41.6 rad/s); 24 ms is a typical proportional-valve step response
    (e.g. Bosch Rexroth 4WRE, 0-100 % in 25-60 ms)."""

    def __post_init__(self) -> None:
        coerce_real_fields(self, finite=False)
        for name in (
            "bore_diameter",
            "rod_diameter",
            "stroke",
            "dead_volume_a",
            "dead_volume_b",
            "bulk_modulus",
            "mass",
            "coulomb_velocity",
            "supply_pressure",
            "rated_flow",
            "valve_flow_ratio",
            "rated_pressure_drop",
            "pressure_smoothing",
            "rated_voltage",
            "tau_amplifier",
            "tau_spool",
        ):
            _positive(name, getattr(self, name))
        for name in (
            "viscous_friction",
            "coulomb_friction",
            "spring_stiffness",
            "tank_pressure",
            "internal_leakage",
            "external_leakage",
        ):
            _nonnegative(name, getattr(self, name))
        for name in ("load_force", "gravity"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)!r}")
        check_cylinder(self)
        if not 0.0 <= self.spring_neutral_position <= self.stroke:
            raise ValueError(
                f"spring_neutral_position must lie in [0, stroke={self.stroke:g}] m, "
                f"got {self.spring_neutral_position:g}"
            )

    @property
    def flow_coefficient(self) -> float:
        """Orifice coefficient K_v = Q_N / sqrt(dp_N), m^3/(s sqrt(Pa)).

        One metering edge at full spool (Merritt's C_d w sqrt(2/rho) x_v,max).
        """
        return self.rated_flow / math.sqrt(self.rated_pressure_drop)


# --------------------------------------------------------------------------- backend


class _Coeffs(NamedTuple):
    """Parameters flattened into the numbers the equations use (floats or arrays)."""

    Aa: Any
    Ab: Any
    L: Any
    V0a: Any
    V0b: Any
    Vmin_a: Any
    Vmin_b: Any
    beta: Any
    Minv: Any
    Bv: Any
    Fc: Any
    vc_inv: Any
    k: Any
    yk: Any
    F: Any
    Kv: Any
    KvB: Any
    Ps: Any
    Pt: Any
    d2: Any
    Ci: Any
    Ce: Any
    inv_ur: Any
    tau_a: Any
    tau_s: Any


@lru_cache(maxsize=256)
def _coeffs(p: PhysicalParams) -> _Coeffs:
    return _Coeffs(
        *p.geometry(),
        Vmin_a=0.1 * p.dead_volume_a,
        Vmin_b=0.1 * p.dead_volume_b,
        beta=p.bulk_modulus,
        Minv=1.0 / p.mass,
        Bv=p.viscous_friction,
        Fc=p.coulomb_friction,
        vc_inv=1.0 / p.coulomb_velocity,
        k=p.spring_stiffness,
        yk=p.spring_neutral_position,
        F=p.load_force + p.mass * p.gravity,
        Kv=p.flow_coefficient,
        KvB=p.flow_coefficient * p.valve_flow_ratio,
        Ps=p.supply_pressure,
        Pt=p.tank_pressure,
        d2=p.pressure_smoothing**2,
        Ci=p.internal_leakage,
        Ce=p.external_leakage,
        inv_ur=1.0 / p.rated_voltage,
        tau_a=p.tau_amplifier,
        tau_s=p.tau_spool,
    )


def _coeffs_any(params: PhysicalParams | Sequence[PhysicalParams]) -> _Coeffs:
    if isinstance(params, PhysicalParams):
        return _coeffs(params)
    plist = param_list(params, PhysicalParams)
    return stack_rows(_Coeffs, [_coeffs(p) for p in plist])


class _ValveCoeffs(NamedTuple):
    ea: Any  # exp(-h / tau_a)
    es: Any  # exp(-h / tau_s)
    g: Any  # coupling of c into s over one sub-step


def _valve_coeffs(c: _Coeffs, h: float) -> _ValveCoeffs:
    """Exact one-sub-step transition of the two cascaded lags (u held constant)."""
    ta = np.asarray(c.tau_a, dtype=np.float64)
    ts = np.asarray(c.tau_s, dtype=np.float64)
    ea = np.exp(-h / ta)
    es = np.exp(-h / ts)
    close = np.abs(ta - ts) <= 1e-9 * ts
    denom = np.where(close, 1.0, ta - ts)
    # s(h) = T + (s0 - T) e^{-h/ts} + (c0 - T) g with
    # g = ta / (ta - ts) (e^{-h/ta} - e^{-h/ts}), limit (h/ts) e^{-h/ts}
    g = np.where(close, (h / ts) * es, ta / denom * (ea - es))
    if ea.ndim == 0:
        return _ValveCoeffs(float(ea), float(es), float(g))
    return _ValveCoeffs(ea, es, g)


# --------------------------------------------------------------------------- physics


def _rates(
    c: _Coeffs,
    ops: Backend,
    y: Any,
    v: Any,
    pa: Any,
    pb: Any,
    s: Any,
    jac: bool,
) -> tuple[Any, ...]:
    """Rates of ``(y, v, p_a, p_b)`` at spool position ``s`` (the one physics).

    Returns ``(y', v', p_a', p_b')`` and, if ``jac``, also the Jacobian pieces
    ``(jvv, ca, cb, Ka, Kb, dQa_ds, dQb_ds, Va, Vb)`` where ``ca = beta/V_a``,
    ``Ka = -dQ_a/dp_a``, ``Kb = -dQ_b/dp_b`` and ``jvv = dv'/dv``.
    """
    sp = 0.5 * (s + abs(s))  # s+ (edges P->A and B->T open)
    sn = sp - s  # s-  (edges P->B and A->T open)
    d2 = c.d2
    xas = c.Ps - pa  # drop P->A
    xat = pa - c.Pt  # drop A->T
    xbs = c.Ps - pb  # drop P->B
    xbt = pb - c.Pt  # drop B->T
    was = (xas * xas + d2) ** -0.25
    wat = (xat * xat + d2) ** -0.25
    wbs = (xbs * xbs + d2) ** -0.25
    wbt = (xbt * xbt + d2) ** -0.25
    Kv = c.Kv
    KvB = c.KvB
    # turbulent orifice flow Q = K sqrt(dp) (Merritt sec. 3.3), with the regularised
    # signed root r(x) = x w(x) so that dQ/dp stays finite at zero drop
    Qa = Kv * (sp * (xas * was) - sn * (xat * wat))
    Qb = KvB * (sn * (xbs * wbs) - sp * (xbt * wbt))
    leak_i = c.Ci * (pa - pb)  # Merritt's C_ip: cross-piston
    Va = ops.maximum(c.V0a + c.Aa * y, c.Vmin_a)
    Vb = ops.maximum(c.V0b + c.Ab * (c.L - y), c.Vmin_b)
    ca = c.beta / Va
    cb = c.beta / Vb
    dpa = ca * (Qa - c.Aa * v - leak_i - c.Ce * (pa - c.Pt))
    dpb = cb * (Qb + c.Ab * v + leak_i - c.Ce * (pb - c.Pt))
    th = ops.tanh(v * c.vc_inv)
    acc = c.Minv * (
        pa * c.Aa - pb * c.Ab - c.F - c.k * (y - c.yk) - c.Bv * v - c.Fc * th
    )
    if not jac:
        return v, acc, dpa, dpb
    # r'(x) = (x^2/2 + delta^2) (x^2 + delta^2)^(-5/4) = (x^2/2 + delta^2) w^5
    ras = (0.5 * xas * xas + d2) * was**5
    rat = (0.5 * xat * xat + d2) * wat**5
    rbs = (0.5 * xbs * xbs + d2) * wbs**5
    rbt = (0.5 * xbt * xbt + d2) * wbt**5
    Ka = Kv * (sp * ras + sn * rat)
    Kb = KvB * (sn * rbs + sp * rbt)
    jvv = -c.Minv * (c.Bv + c.Fc * c.vc_inv * (1.0 - th * th))
    # d s+/ds = (1 + sign s)/2 (1/2 at s = 0: the mean of both one-sided slopes)
    hp = 0.5 + 0.5 * ops.where(s > 0, 1.0, ops.where(s < 0, -1.0, 0.0))
    hn = 1.0 - hp
    dQa_ds = Kv * (hp * (xas * was) + hn * (xat * wat))
    dQb_ds = -KvB * (hn * (xbs * wbs) + hp * (xbt * wbt))
    return v, acc, dpa, dpb, jvv, ca, cb, Ka, Kb, dQa_ds, dQb_ds, Va, Vb


def _ros2_substep(
    c: _Coeffs,
    ops: Backend,
    x: tuple[Any, Any, Any, Any],
    s0: Any,
    s1: Any,
    sdot: Any,
    h: float,
) -> tuple[Any, Any, Any, Any]:
    """One ROS2 step of ``(y, v, p_a, p_b)``; the spool moves from ``s0`` to ``s1``.

    ``W = I - gamma h J`` with ``J`` the analytic Jacobian of the ``(v, p_a, p_b)``
    block (``y`` explicit)::

        W k1 = f(x0),  W k2 = f(x0 + h k1) - 2 k1,  x1 = x0 + 1.5 h k1 + 0.5 h k2.
    """
    y, v, pa, pb = x
    (fy, fv, fa, fb, jvv, ca, cb, Ka, Kb, dQa_ds, dQb_ds, _, _) = _rates(
        c, ops, y, v, pa, pb, s0, True
    )
    gh = GAMMA * h
    # the moving spool makes f depend on t: df/dt = df/ds s'
    fta = gh * ca * dQa_ds * sdot
    ftb = gh * cb * dQb_ds * sdot
    Ci, Ce = c.Ci, c.Ce
    # W = I - gamma h J, J = [[jvv, Aa/M, -Ab/M],
    #                         [-ca Aa, -ca (Ka+Ci+Ce), ca Ci],
    #                         [cb Ab, cb Ci, -cb (Kb+Ci+Ce)]]
    w11 = 1.0 - gh * jvv
    w12 = -gh * c.Aa * c.Minv
    w13 = gh * c.Ab * c.Minv
    w21 = gh * ca * c.Aa
    w22 = 1.0 + gh * ca * (Ka + Ci + Ce)
    w23 = -gh * ca * Ci
    w31 = -gh * cb * c.Ab
    w32 = -gh * cb * Ci
    w33 = 1.0 + gh * cb * (Kb + Ci + Ce)
    m = inverse3(w11, w12, w13, w21, w22, w23, w31, w32, w33)
    k1y = fy
    k1v, k1a, k1b = solve3(m, fv, fa + fta, fb + ftb)
    gy, gv, ga, gb = _rates(
        c, ops, y + h * k1y, v + h * k1v, pa + h * k1a, pb + h * k1b, s1, False
    )
    gy = gy - 2.0 * k1y
    gv = gv - 2.0 * k1v
    ga = ga - fta - 2.0 * k1a
    gb = gb - ftb - 2.0 * k1b
    k2v, k2a, k2b = solve3(m, gv, ga, gb)
    y1, v1, pa1, pb1 = ros2_update(
        (y, v, pa, pb), (k1y, k1v, k1a, k1b), (gy, k2v, k2a, k2b), h
    )
    return y1, v1, pa1, pb1


def _period(
    c: _Coeffs,
    vc: _ValveCoeffs,
    ops: Backend,
    state: tuple[Any, ...],
    u: Any,
    n: int,
    h: float,
) -> tuple[Any, ...]:
    """Advance ``state`` by ``n`` sub-steps of ``h`` seconds with ``u`` held."""
    y, v, pa, pb, s, a = state
    target = ops.clip(u * c.inv_ur, -1.0, 1.0)  # amplifier saturation
    ea, es, g = vc
    lo, L, Pt, Ps = 0.0, c.L, c.Pt, c.Ps
    for _ in range(n):
        # exact update of the two cascaded lags (target constant over the period)
        da = a - target
        s_new = target + (s - target) * es + da * g
        sdot = (a - s) / c.tau_s
        a = target + da * ea
        y, v, pa, pb = _ros2_substep(c, ops, (y, v, pa, pb), s, s_new, sdot, h)
        s = s_new
        # end stops: perfectly inelastic, the rod cannot pass them
        v = ops.where(y <= lo, ops.maximum(v, 0.0), v)
        v = ops.where(y >= L, ops.minimum(v, 0.0), v)
        y = ops.clip(y, lo, L)
        pa = ops.clip(pa, Pt, Ps)
        pb = ops.clip(pb, Pt, Ps)
    return y, v, pa, pb, s, a


#: The physics :mod:`eha_gym.core.compiled` compiles into the batch kernel, by the
#: global names through which the functions call each other.
KERNEL_PARTS: dict[str, Any] = {
    "_rates": _rates,
    "_ros2_substep": _ros2_substep,
    "_period": _period,
    "_Coeffs": _Coeffs,
    "_ValveCoeffs": _ValveCoeffs,
}


# --------------------------------------------------------------------------- public


def _as_state(x: ArrayLike, name: str = "x") -> FloatArray:
    return as_state(x, NX, name)


def derivatives(
    params: PhysicalParams | Sequence[PhysicalParams], x: ArrayLike, u: ArrayLike
) -> FloatArray:
    """Time derivative of the state, ``x' = f(x, u)`` (end stops not included).

    Parameters
    ----------
    params : PhysicalParams or sequence of PhysicalParams
        One parameter set, or one per leading row of ``x`` (shape ``(n,)``).
    x : array_like, shape (..., 6)
        State ``[y (m), v (m/s), p_a (Pa), p_b (Pa), s (-), c (-)]``.
    u : array_like, shape (...)
        Valve voltage, V (broadcast against ``x[..., 0]``).

    Returns
    -------
    ndarray, shape (..., 6)
        ``[y', v', p_a', p_b', s', c']`` in SI units per second.

    Notes
    -----
    The equations are those of the module docstring. The end stops are a
    projection applied by the integrator (:func:`step_batch`), not a force.

    Examples
    --------
    >>> p = PhysicalParams(gravity=0.0)  # no static load: rest is an equilibrium
    >>> dx = derivatives(p, initial_state(p, 0.075), 0.0)
    >>> bool(np.all(dx == 0.0))
    True
    """
    c = _coeffs_any(params)
    xa = _as_state(x)
    ua = np.asarray(u, dtype=np.float64)
    y, v, pa, pb, s, a = (xa[..., i] for i in range(NX))
    fy, fv, fa, fb = _rates(c, NUMPY, y, v, pa, pb, s, False)
    target = clip_array(ua * c.inv_ur, -1.0, 1.0)
    fa_ = (target - a) / c.tau_a
    fs = (a - s) / c.tau_s
    out = np.stack(np.broadcast_arrays(fy, fv, fa, fb, fs, fa_), axis=-1)
    return np.asarray(out, dtype=np.float64)


def jacobian(
    params: PhysicalParams, x: ArrayLike, u: float
) -> tuple[FloatArray, FloatArray]:
    """Analytic Jacobians ``df/dx`` (6x6) and ``df/du`` (6x1) at one state.

    Parameters
    ----------
    params : PhysicalParams
    x : array_like, shape (6,)
        Operating state.
    u : float
        Operating valve voltage, V.

    Returns
    -------
    A : ndarray, shape (6, 6)
    B : ndarray, shape (6, 1)

    Notes
    -----
    At ``s = 0`` the critical-centre flow has a kink; the slope used there is the
    mean of the two one-sided slopes (what a central difference gives). At
    ``|u| = u_rated`` the amplifier's saturation has a kink; ``df/du`` is 0 there.
    """
    c = _coeffs(params)
    xa = _as_state(x)
    if xa.shape != (NX,):
        raise ValueError(f"x must have shape ({NX},), got {xa.shape}")
    y, v, pa, pb, s, a = (float(e) for e in xa)
    (_, fv, fa, fb, jvv, ca, cb, Ka, Kb, dQa_ds, dQb_ds, Va, Vb) = _rates(
        c, MATH, y, v, pa, pb, s, True
    )
    A = np.zeros((NX, NX))
    A[0, 1] = 1.0
    A[1, 0] = -c.k * c.Minv
    A[1, 1] = jvv
    A[1, 2] = c.Aa * c.Minv
    A[1, 3] = -c.Ab * c.Minv
    # d(beta/V)/dy: V_a grows with y, V_b shrinks (unless at the volume floor)
    A[2, 0] = -fa * c.Aa / Va if c.V0a + c.Aa * y > c.Vmin_a else 0.0
    A[2, 1] = -ca * c.Aa
    A[2, 2] = -ca * (Ka + c.Ci + c.Ce)
    A[2, 3] = ca * c.Ci
    A[2, 4] = ca * dQa_ds
    A[3, 0] = fb * c.Ab / Vb if c.V0b + c.Ab * (c.L - y) > c.Vmin_b else 0.0
    A[3, 1] = cb * c.Ab
    A[3, 2] = cb * c.Ci
    A[3, 3] = -cb * (Kb + c.Ci + c.Ce)
    A[3, 4] = cb * dQb_ds
    A[4, 4] = -1.0 / c.tau_s
    A[4, 5] = 1.0 / c.tau_s
    A[5, 5] = -1.0 / c.tau_a
    B = np.zeros((NX, 1))
    B[5, 0] = c.inv_ur / c.tau_a if abs(u * c.inv_ur) < 1.0 else 0.0
    return A, B


def linearize(
    params: PhysicalParams, x_op: ArrayLike, u_op: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Continuous-time state-space linearisation at ``(x_op, u_op)``.

    Parameters
    ----------
    params, x_op, u_op
        As ``params, x, u`` of :func:`jacobian`; ``x_op`` need not be an
        equilibrium (for steady motion only ``y`` drifts, and the matrices describe
        deviations from that trajectory).

    Returns
    -------
    A, B : ndarray, shapes (6, 6) and (6, 1)
        Of :func:`jacobian` (``B`` per volt).
    C : ndarray, shape (1, 6)
        Output = rod position, m.
    D : ndarray, shape (1, 1)
        Zero.

    Notes
    -----
    ``dx' = A dx + B du``, ``dy = C dx``, with ``A = df/dx``, ``B = df/du`` the
    analytic Jacobians of :func:`jacobian` (checked against finite differences in
    the tests).

    Examples
    --------
    >>> x_op = [0.075, 0.1, 3e6, 5e6, 0.05, 0.05]
    >>> A, B, C, D = linearize(PhysicalParams(), x_op, 0.5)
    >>> A.shape, B.shape, C.shape, D.shape
    ((6, 6), (6, 1), (1, 6), (1, 1))
    """
    A, B = jacobian(params, x_op, float(u_op))
    C = np.zeros((1, NX))
    C[0, 0] = 1.0
    return A, B, C, np.zeros((1, 1))


@dataclass(frozen=True)
class MerrittModel:
    """Merritt's linearised valve-cylinder model at an operating point.

    Symmetric approximation of the single-rod cylinder: ``A_p = (A_a + A_b)/2``,
    ``V_t = V_a + V_b``, load flow ``Q_L = (Q_a - Q_b)/2`` and load pressure
    ``P_L = p_a - p_b``.
    """

    K_q: float
    """Flow gain dQ_L/du, m^3/(s V)."""
    K_c: float
    """Flow-pressure coefficient -dQ_L/dP_L = (K_a + K_b)/4, m^3/(s Pa)."""
    C_tp: float
    """Total leakage coefficient C_ip + C_ep/2, m^3/(s Pa)."""
    A_p: float
    """Equivalent piston area, m^2."""
    V_t: float
    """Total trapped volume, m^3."""
    M_t: float
    """Moving mass, kg."""
    beta_e: float
    """Effective bulk modulus, Pa."""
    B_p: float
    """Viscous damping incl. the local slope of the smoothed Coulomb friction,
    N s/m."""
    omega_n: float
    """Hydraulic natural frequency sqrt(4 beta_e A_p^2 / (V_t M_t)), rad/s."""
    xi: float
    """Hydraulic damping ratio (docs/PAPER_NOTES.md form, dimensionless)."""
    velocity_gain: float
    """K = K_q / A_p, (m/s)/V: the integrator gain of Eq. 5."""


def merritt_model(
    params: PhysicalParams, x_op: ArrayLike, u_op: float = 0.0
) -> MerrittModel:
    r"""Merritt's coefficients ``K_q``, ``K_c``, ``omega_n``, ``xi`` at a state.

    Parameters
    ----------
    params : PhysicalParams
    x_op : array_like, shape (6,)
        Operating state.
    u_op : float, optional
        Operating voltage, V (unused except for validation symmetry with
        :func:`linearize`).

    Returns
    -------
    MerrittModel

    Notes
    -----
    .. math::

        \omega_n = \sqrt{4 \beta_e A_p^2 / (V_t M_t)}, \quad
        \xi = \frac{K_c + C_{tp}}{A_p} \sqrt{\beta_e M_t / V_t}
             + \frac{B_p}{4 A_p} \sqrt{V_t / (\beta_e M_t)}

    (Merritt 1967, sec. 6.3; the paper's Eq. 5 prints a non-dimensionless xi, see
    docs/PAPER_NOTES.md.) ``K_q`` is per volt of command: the spool's gain
    ``1/u_rated`` is folded in. At small spool openings (``|u|`` <~ 0.5 V, moving
    rod) ``omega_n`` matches the modulus of the linearised model's hydraulic pair
    to ~2 % and ``xi`` its damping to ~12 % (tests). At large openings the valve's
    ``K_c`` is large, the pressure-sum mode couples into the pair and the modulus
    deviates by up to ~10 %; at rest the smoothed Coulomb friction's slope
    ``F_c / v_c`` makes the mode overdamped.
    """
    c = _coeffs(params)
    xa = _as_state(x_op, "x_op")
    if xa.shape != (NX,):
        raise ValueError(f"x_op must have shape ({NX},), got {xa.shape}")
    del u_op
    y, v, pa, pb, s, _ = (float(e) for e in xa)
    (_, _, _, _, jvv, _, _, Ka, Kb, dQa_ds, dQb_ds, Va, Vb) = _rates(
        c, MATH, y, v, pa, pb, s, True
    )
    A_p = 0.5 * (c.Aa + c.Ab)
    V_t = Va + Vb
    K_q = 0.5 * (dQa_ds - dQb_ds) * c.inv_ur
    K_c = 0.25 * (Ka + Kb)
    C_tp = c.Ci + 0.5 * c.Ce
    M = params.mass
    B_p = -jvv * M
    beta = c.beta
    omega_n = math.sqrt(4.0 * beta * A_p**2 / (V_t * M))
    xi = (K_c + C_tp) / A_p * math.sqrt(beta * M / V_t) + B_p / (4.0 * A_p) * math.sqrt(
        V_t / (beta * M)
    )
    return MerrittModel(
        K_q=K_q,
        K_c=K_c,
        C_tp=C_tp,
        A_p=A_p,
        V_t=V_t,
        M_t=M,
        beta_e=beta,
        B_p=B_p,
        omega_n=omega_n,
        xi=xi,
        velocity_gain=K_q / A_p,
    )


def initial_state(params: PhysicalParams, position: float = 0.075) -> FloatArray:
    """State at rest at ``position``: valve closed, pressures holding the static load.

    Parameters
    ----------
    params : PhysicalParams
    position : float
        Rod position, m, within ``[0, stroke]``.

    Returns
    -------
    ndarray, shape (6,)
        ``[position, 0, p_a, p_b, 0, 0]``.

    Raises
    ------
    ValueError
        If ``position`` is outside the stroke or the static load needs a pressure
        outside ``[P_t, P_s]``.

    Notes
    -----
    The actuator must hold ``F = M_t g + F_load + k (y - y_k)``. With the valve
    closed, the chambers exchange oil only through the leakage; the pressures a
    closed cylinder settles to are those of the quasi-steady creep
    (``p_a' = p_b' = 0``)::

        p_a A_a - p_b A_b = F
        A_a v_c + C_i (p_a - p_b) + C_e (p_a - P_t) = 0
        A_b v_c + C_i (p_a - p_b) - C_e (p_b - P_t) = 0

    whose creep velocity is ``v_c = -C_e (p_a + p_b - 2 P_t) / (A_a - A_b)`` (the
    external leakage lets the load sink; the internal leakage only equalises the
    pressures). The state returned has these pressures and ``v = 0``: with the
    defaults ``p_a ~ p_b ~ 19 bar`` and ``v_c = -7.8e-6 m/s`` (0.39 mm in 50 s;
    the tests bound the drift at rest by 1 mm).
    With no leakage at all, or when that solution leaves ``[P_t, P_s]``, the lowest
    pressures holding ``F`` are used (``p_b = P_t`` or ``p_a = P_t``). Without a net
    static force the state is an exact equilibrium.
    """
    pos = check_position(position, params.stroke)
    Aa, Ab, Pt = params.piston_area, params.annulus_area, params.tank_pressure
    Ci, Ce = params.internal_leakage, params.external_leakage
    F = (
        params.load_force
        + params.mass * params.gravity
        + params.spring_stiffness * (pos - params.spring_neutral_position)
    )
    # gauge pressures relative to tank: pa' Aa - pb' Ab = F - Pt (Aa - Ab)
    Fr = F - Pt * (Aa - Ab)
    pa = pb = -1.0
    if Ci + Ce > 0.0:
        M = np.array([[Aa, -Ab, 0.0], [Ci + Ce, -Ci, Aa], [Ci, -(Ci + Ce), Ab]])
        pa_r, pb_r, _ = np.linalg.solve(M, np.array([Fr, 0.0, 0.0]))
        pa, pb = float(pa_r) + Pt, float(pb_r) + Pt
    if min(pa, pb) < Pt or max(pa, pb) > params.supply_pressure:
        if Fr >= 0.0:
            pa, pb = (F + Pt * Ab) / Aa, Pt
        else:
            pa, pb = Pt, (Pt * Aa - F) / Ab
    if max(pa, pb) > params.supply_pressure:
        raise ValueError(
            f"static force {F:g} N at position {pos:g} m needs {max(pa, pb):g} Pa, "
            f"above supply_pressure {params.supply_pressure:g} Pa"
        )
    return np.array([pos, 0.0, pa, pb, 0.0, 0.0], dtype=np.float64)


def step_batch(
    params: PhysicalParams | Sequence[PhysicalParams],
    x: ArrayLike,
    u: ArrayLike,
    dt: float = 0.05,
    substeps: int = DEFAULT_SUBSTEPS,
) -> FloatArray:
    """Advance a batch of states by one control period with the command held.

    Parameters
    ----------
    params : PhysicalParams or sequence of PhysicalParams
        One parameter set for all rows, or one per row (length ``n``, for a vector
        env whose sub-envs are at different points of their schedules).
    x : array_like, shape (n, 6) (any leading shape ``(..., 6)``)
        States.
    u : array_like, shape (n,) (broadcastable to ``x.shape[:-1]``)
        Valve voltages, V, held over the period.
    dt : float
        Control period, s.
    substeps : int
        ROS2 sub-steps per period.

    Returns
    -------
    ndarray, same shape as ``x``
        States one period later (end stops and pressure bounds applied). Computed
        by the compiled kernel where numba is installed (bit for bit what
        :class:`PhysicalPlant` computes per row), else by numpy (``EHA_GYM_NUMBA=0``
        forces it; ~1 ulp per operation apart): :mod:`eha_gym.core.compiled`.

    Raises
    ------
    ValueError
        On a bad shape, non-finite input, ``dt <= 0`` or ``substeps < 1``.

    Examples
    --------
    >>> p = PhysicalParams()
    >>> x0 = np.stack([initial_state(p, 0.075)] * 3)
    >>> step_batch(p, x0, np.array([0.0, 1.0, -1.0])).shape
    (3, 6)
    """
    check_substeps(dt, substeps)
    c = _coeffs_any(params)
    if compiled.enabled():  # the same _period, compiled (eha_gym.core.compiled)
        vc = _valve_coeffs(c, dt / substeps)
        return compiled.batch_step(
            compiled.physical_rows, (c, vc), x, u, NX, dt, substeps
        )

    def advance(state: tuple[Any, ...], ua: FloatArray, n: int, h: float) -> Any:
        return _period(c, _valve_coeffs(c, h), NUMPY, state, ua, n, h)

    return batch_step(advance, x, u, NX, dt, substeps)


# ------------------------------------------------------------------ identification


def identification_experiment(
    params: PhysicalParams,
    *,
    dt: float = 0.05,
    n_samples: int = 1000,
    amplitude: float = 0.7,
    hold: int = 2,
    feedback_gain: float = 30.0,
    position: float = 0.075,
    substeps: int = DEFAULT_SUBSTEPS,
    seed: int = 0,
) -> tuple[FloatArray, FloatArray]:
    """Run the standard identification experiment (Table 1 style, 50 s at 50 ms).

    ``u(k) = amplitude * e(k) - feedback_gain * (y(k) - position)`` where ``e(k)``
    is a random binary (+-1) sequence switching with probability 1/2 every ``hold``
    samples (PRBS-like), from ``np.random.default_rng(seed)``. The weak proportional
    feedback keeps the near-integrating rod inside the stroke (without it the rod
    random-walks to an end stop within seconds); it is what the paper's "regulator in
    the EHA system" (Section V) suggests. The plant starts at rest at ``position``.

    Parameters
    ----------
    params : PhysicalParams
    dt : float
        Sampling period, s.
    n_samples : int
        Number of samples N.
    amplitude : float
        PRBS amplitude, V.
    hold : int
        PRBS clock period, samples.
    feedback_gain : float
        Proportional position feedback, V/m.
    position : float
        Operating point (start and feedback set point), m.
    substeps : int
        Integrator sub-steps per period.
    seed : int
        Seed of the PRBS generator.

    Returns
    -------
    u : ndarray, shape (N,)
        Applied valve voltage over ``[k dt, (k+1) dt)``, V.
    y : ndarray, shape (N,)
        True rod position at ``k dt``, m (``y[0] = position``).
    """
    plant = PhysicalPlant(params, dt=dt, substeps=substeps, initial_position=position)
    return identification_loop(
        plant,
        (n_samples, amplitude, hold, seed),
        position,
        feedback_gain,
        params.rated_voltage,
    )


def fit_arx3(u: ArrayLike, y: ArrayLike) -> FloatArray:
    """Least-squares third-order ARX fit with an intercept.

    ``y(k) = phi(k)' theta + c0``, ``phi(k) = [-y(k-1), -y(k-2), -y(k-3), u(k-1),
    u(k-2), u(k-3)]`` for k = 3..N-1; the intercept absorbs the operating point's
    offset (the plant's A(1) is small but not zero).

    Parameters
    ----------
    u, y : array_like, shape (N,)
        Input (V) and output (m).

    Returns
    -------
    theta : ndarray, shape (6,)
        ``[a1, a2, a3, b1, b2, b3]``.
    """
    ua = np.asarray(u, dtype=np.float64)
    ya = np.asarray(y, dtype=np.float64)
    if ua.shape != ya.shape or ua.ndim != 1 or ua.size < 10:
        raise ValueError(
            f"u and y must be 1-D of equal length >= 10, got {ua.shape}, {ya.shape}"
        )
    # Unscaled columns: scaling them moves theta by up to 1.1e-12 (relative) and
    # with it every EHA-Physical-v0 number built on reference_arx.
    ls = arx_least_squares(ya, ua, 3, 3, 1, 3, intercept=True, column_scaling=False)
    return np.asarray(ls.theta[:6], dtype=np.float64)


@lru_cache(maxsize=64)
def _reference_arx_cached(
    params: PhysicalParams, dt: float, substeps: int
) -> tuple[float, ...]:
    u, y = identification_experiment(params, dt=dt, substeps=substeps)
    return tuple(float(t) for t in fit_arx3(u, y))


def reference_arx(
    params: PhysicalParams, dt: float = 0.05, substeps: int = DEFAULT_SUBSTEPS
) -> FloatArray:
    """Return the 3rd-order ARX ``theta = [a1, a2, a3, b1, b2, b3]`` of ``params``.

    Obtained by identification: :func:`fit_arx3` on the data of
    :func:`identification_experiment` with its defaults (what an offline Table-1
    style identification of this plant finds). Cached per ``(params, dt, substeps)``
    (~0.15 s the first time).

    Parameters
    ----------
    params : PhysicalParams
    dt : float
        Sampling period, s.
    substeps : int
        Integrator sub-steps per period.

    Returns
    -------
    ndarray, shape (6,)
        A fresh copy.

    Notes
    -----
    For the default parameters the poles of ``[1, a1, a2, a3]`` are
    0.9978, 0.7209, 0.1284 (H: 0.9976, 0.7185, 0.1249); the tests hold them within
    0.002, 0.01 and 0.02 of H's. A ZOH of the linearisation is not used: the
    linearisation at rest has a closed valve (``K_c = 0``) and misses the leak that
    the open valve gives the near-integrator, and the fit sees the plant's
    nonlinearity (direction-dependent gains) the way an RLS estimator on it would.
    """
    check_substeps(dt, substeps)
    return np.array(_reference_arx_cached(params, float(dt), int(substeps)))


def default_physical_schedule() -> list[tuple[float, PhysicalParams]]:
    """Default plant schedule of ``EHA-Physical-v0``: nominal, then a change at 25 s.

    The change is a payload change: half of the load mass (and so of its weight)
    is removed at 25 s, 100 kg -> 50 kg. The identified ARX moves from poles
    0.9978, 0.7209, 0.1284 to 0.9995, 0.7057, 0.2095, a relative change of theta of
    7.3 % (H -> H': 6.0 %): the lighter load no longer balances the single-rod
    cylinder's extend and retract gains. The hydraulic mode rises from ~365 to
    ~515 rad/s, which the 50 ms loop does not see.

    Returns
    -------
    list of (float, PhysicalParams)
        ``[(0.0, nominal), (25.0, changed)]``.
    """
    nominal = PhysicalParams()
    changed = replace(nominal, mass=0.5 * nominal.mass)
    return [(0.0, nominal), (25.0, changed)]


# -------------------------------------------------------------------------- plant


def physical_schedule(
    schedule: Sequence[tuple[float, PhysicalParams]] | PhysicalParams,
) -> list[tuple[float, PhysicalParams]]:
    """Check a plant schedule; return ``[(t_i, p_i), ...]`` with float times.

    Parameters
    ----------
    schedule : PhysicalParams or sequence of (float, PhysicalParams)
        Parameters, or ``[(t0 = 0, p0), (t1, p1), ...]`` with increasing times (s).

    Raises
    ------
    ValueError
        Naming the bad entry or times.
    """
    if isinstance(schedule, PhysicalParams):
        return [(0.0, schedule)]
    sched = timed_pairs(
        schedule,
        PhysicalParams,
        "a PhysicalParams or a sequence of (time, PhysicalParams) pairs",
        "a PhysicalParams",
    )
    if not sched:
        raise ValueError("schedule must not be empty")
    times = [t for t, _ in sched]
    if times[0] != 0.0:
        raise ValueError(f"schedule must start at time 0.0, got {times[0]!r}")
    if any(not math.isfinite(t) for t in times) or any(
        b <= a for a, b in zip(times[:-1], times[1:], strict=True)
    ):
        raise ValueError(f"schedule times must be finite and increasing, got {times}")
    return sched


class PhysicalPlant(RigPlant):
    """The nonlinear rig as a sampled plant: one valve voltage in, one position out.

    Parameters
    ----------
    schedule : PhysicalParams or sequence of (float, PhysicalParams)
        Parameters, or a schedule ``[(t0 = 0, p0), (t1, p1), ...]`` with increasing
        times (s): ``p_i`` is in force for sample times ``t`` with
        ``t_i <= t < t_{i+1}``.
    dt : float
        Control period, s.
    substeps : int
        ROS2 sub-steps per period (default :data:`DEFAULT_SUBSTEPS`).
    initial_position : float
        Rest position after :meth:`reset`, m.

    Attributes
    ----------
    dt : float
    substeps : int
    position_limits : tuple of float
        End stops ``(0.0, stroke)`` of the parameters at time 0, m.

    Notes
    -----
    ``step(u)`` integrates ``[k dt, (k+1) dt]`` with the parameters in force at the
    new sample time ``(k+1) dt``, as the ARX plants compute ``y(k+1)`` with
    ``theta(k+1)``; the physical state carries over a parameter change.
    """

    def __init__(
        self,
        schedule: Sequence[tuple[float, PhysicalParams]] | PhysicalParams,
        *,
        dt: float = 0.05,
        substeps: int = DEFAULT_SUBSTEPS,
        initial_position: float = 0.075,
    ) -> None:
        self._init_timing(dt, substeps)
        sched = physical_schedule(schedule)
        self._schedule = sched
        self._times = [t for t, _ in sched]
        p0 = sched[0][1]
        self.position_limits: tuple[float, float] = (0.0, p0.stroke)
        self._x0 = initial_state(p0, initial_position)
        self.initial_position = float(initial_position)
        self._compiled = [
            (_coeffs(p), _valve_coeffs(_coeffs(p), self._h)) for _, p in sched
        ]
        # their rows for the compiled kernel (eha_gym.core.compiled), built on use
        self._tabs: list[np.ndarray | None] = [None] * len(sched)
        self._row: compiled.OneRow | None = None  # its buffers, made on first use
        self._k = 0
        self._index = 0
        self._state: tuple[float, ...] = tuple(float(e) for e in self._x0)

    def _index_at(self, k: int) -> int:
        t = k * self.dt + 1e-9 * self.dt
        i = 0
        for j, tj in enumerate(self._times):
            if tj <= t:
                i = j
        return i

    @property
    def params(self) -> PhysicalParams:
        """The parameters in force at the current sample time."""
        return self._schedule[self._index][1]

    def reset(self, rng: np.random.Generator | None = None) -> float:
        """Back to rest at ``initial_position`` with the parameters of time 0.

        Parameters
        ----------
        rng : numpy.random.Generator, optional
            Unused (the plant is deterministic; measurement noise is the env's); kept
            for the plant protocol.

        Returns
        -------
        float
            True position y(0), m.
        """
        del rng
        self._k = 0
        self._index = 0
        self._state = tuple(float(e) for e in self._x0)
        return self._state[0]

    def step(self, u: float) -> float:
        """Apply valve voltage ``u`` (V) for one period; return y(k+1) (m).

        Raises
        ------
        ValueError
            If ``u`` is not finite.
        FloatingPointError
            If the state became non-finite (a bug; never expected).
        """
        uf = self._command(u)
        if len(self._times) > 1:
            self._index = self._index_at(self._k)
        if compiled.enabled():  # the same _period, compiled: the same bits
            tab = self._tabs[self._index]
            if tab is None:
                tab = self._tabs[self._index] = compiled.row_table(
                    self._compiled[self._index], (1,)
                )[0]
            if self._row is None:
                self._row = compiled.OneRow(NX)
            st = self._row.physical(tab, self._state, uf, self.substeps, self._h)
        else:
            c, vc = self._compiled[self._index]
            st = _period(c, vc, MATH, self._state, uf, self.substeps, self._h)
        self._accept(st, uf)
        return st[0]

    @property
    def theta(self) -> FloatArray:
        """Reference ARX ``[a1, a2, a3, b1, b2, b3]`` of the parameters in force."""
        return reference_arx(self.params, self.dt, self.substeps)

    def state_info(self) -> dict[str, float]:
        """Physical state in SI units (float).

        Returns
        -------
        dict
            ``position`` (m), ``velocity`` (m/s), ``pressure_a``, ``pressure_b``
            (Pa, gauge), ``load_pressure`` (Pa, ``p_a - p_b A_b/A_a``: the net force
            per piston area), ``spool_position`` and ``amplifier_output``
            (normalised, -1..1).
        """
        y, v, pa, pb, s, a = self._state
        p = self.params
        return {
            "position": y,
            "velocity": v,
            "pressure_a": pa,
            "pressure_b": pb,
            "load_pressure": pa - pb * p.annulus_area / p.piston_area,
            "spool_position": s,
            "amplifier_output": a,
        }
