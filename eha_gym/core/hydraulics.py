"""``EHA-Physical-v1``: the rig as a hydraulics engineer would model it, as a plant.

A single-rod cylinder (40 mm bore, 25 mm rod, 150 mm stroke; Ghazali et al. 2011,
Section V) driven by an NG6 proportional valve from a fixed-displacement pump, after
Merritt (1967) and Jelali & Kroll (2003). Every default has a physical counterpart
and a stated range (:class:`HydraulicParams`, :data:`RANGES`, ``docs/PHYSICAL.md``).

Three modules: the parameters (:mod:`eha_gym.core.hydraulic_params`), the physics
(:mod:`eha_gym.core.hydraulic_physics`: the state, the equations and the integrator,
as pure functions on floats that numba compiles where it is installed), and this
one, the sampled plant (:class:`HydraulicPlant`: schedules and drifts of the
parameters, the position sensor, the episode's end) with the initial state and the
reference ARX model of the identification experiment.

Episode end (:class:`PlantFailure`): an impact on a stop faster than
``max_impact_velocity`` (an uncushioned cylinder's limit) or a chamber pressure
above ``pressure_rating``. Accuracy of :data:`DEFAULT_SUBSTEPS` against 400
sub-steps is stated in :data:`ACCURACY` and tested.

References
----------
.. [1] H. E. Merritt, *Hydraulic Control Systems*, Wiley, 1967.
.. [2] M. Jelali and A. Kroll, *Hydraulic Servo-systems: Modelling, Identification
   and Control*, Springer, 2003.
.. [3] R. Ghazali et al., IJSSIS 4(2), 2011 (the rig, model H).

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
from dataclasses import replace
from functools import lru_cache
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from eha_gym.core import hydraulic_physics as physics
from eha_gym.core.arx_fit import fit_arx3
from eha_gym.core.hydraulic_params import P0, RANGES, HydraulicParams
from eha_gym.core.hydraulic_physics import (
    DEFAULT_SUBSTEPS,
    NX,
    Coefficients,
    Valve,
    blend,
    chamber_pressures,
    coefficients,
    step_batch,
    step_rows,
    valve,
)
from eha_gym.core.models import ARXModel, ModelSchedule

FloatArray = NDArray[np.float64]

__all__ = [
    "ACCURACY",
    "DEFAULT_SUBSTEPS",
    "FAULT_SEVERITIES",
    "NX",
    "RANGES",
    "HydraulicParams",
    "HydraulicPlant",
    "PlantFailure",
    "Severity",
    "chamber_pressures",
    "default_schedule",
    "initial_state",
    "oil_volumes",
    "reference_arx",
    "step_batch",
    "step_rows",
]

ACCURACY = {"position": 5e-5, "pressure": 1.0e5, "oil": 1e-12}
"""Stated accuracy of :data:`DEFAULT_SUBSTEPS` against 400 sub-steps over 10 s of
random +-3 V commands: max position error (m), max chamber-pressure error (Pa), and
the drift of the oil volume of a closed chamber (valve closed, no leakage) relative
to its content (-). Measured values are in ``docs/PHYSICAL.md``."""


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


class _Sensor(NamedTuple):
    """Position sensor constants: gain, bias (m), drift (m/s), resolution (m)."""

    gain: float
    bias: float
    drift: float
    resolution: float


def _sensor(p: HydraulicParams) -> _Sensor:
    return _Sensor(p.sensor_gain, p.sensor_bias, p.sensor_drift, p.sensor_resolution)


# --------------------------------------------------------------------------- public


def oil_volumes(
    params: HydraulicParams, position: float, pa: float, pb: float
) -> tuple[float, float]:
    """Oil ``(m_a, m_b)`` (m^3 at atmospheric pressure) at gauge pressures ``pa, pb``.

    The inverse of the pressure law: ``m = V exp(Phi(P))`` (docs/PHYSICAL.md, "Model").
    """
    c = coefficients(params)

    def phi(p_gauge: float) -> float:
        P = p_gauge + P0
        return (P - P0) * c.ib + (c.xp / P0) * (1.0 - P0 / P)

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

    Returns ``[y, v, m_a, m_b, 0, 0, y]`` at the rod position ``y`` [m] in
    ``[0, stroke]``; the values for the defaults are in docs/PHYSICAL.md ("Model").
    """
    pos = float(position)
    if not (math.isfinite(pos) and 0.0 <= pos <= params.stroke):
        raise ValueError(
            f"position must lie in [0, stroke={params.stroke:g}] m, got {position!r}"
        )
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


class HydraulicPlant:
    """The v1 rig as a sampled plant: valve voltage in, rod position out.

    Parameters
    ----------
    schedule : HydraulicParams or sequence of (t, params[, ramp])
        See :func:`normalise_schedule`: steps and drifts of any parameter.
    dt : float
        Control period, s.
    substeps : int
        The plant's resolution: ROS2 sub-steps per period, each error-controlled
        (:func:`~eha_gym.core.hydraulic_physics.period`); 400 is a reference.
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
        physics.check_substeps(dt, substeps)
        self.dt = float(dt)
        self.substeps = int(substeps)
        self._h = self.dt / self.substeps
        self._schedule = normalise_schedule(schedule)
        p0 = self._schedule[0][1]
        self._x0 = tuple(float(e) for e in initial_state(p0, initial_position))
        self._consts = [
            (coefficients(p), valve(p), _sensor(p)) for _, p, _ in self._schedule
        ]
        self._k = 0
        self._index = 0
        self._state = self._x0
        self._cv = self._consts[0]
        pa0, pb0 = chamber_pressures(p0, np.array(self._x0))
        self._p0 = (float(pa0), float(pb0))
        self._pressures = self._p0

    def _at(self, t: float) -> tuple[int, tuple[Coefficients, Valve, _Sensor]]:
        """Index of the entry in force at time ``t`` and its (blended) constants."""
        i = 0
        for j, (tj, _, _) in enumerate(self._schedule):
            if tj <= t + 1e-9 * self.dt:
                i = j
        cv = self._consts[i]
        t_i, _, ramp = self._schedule[i]
        if i > 0 and ramp > 0.0 and t < t_i + ramp:
            w = (t - t_i) / ramp
            before = self._consts[i - 1]
            cv = tuple(blend(t0, t1, w) for t0, t1 in zip(before, cv, strict=True))
        return i, cv

    @property
    def time(self) -> float:
        """Current sample time ``k dt``, s."""
        return self._k * self.dt

    @property
    def state(self) -> FloatArray:
        """Current state, shape (NX,) (a copy)."""
        return np.array(self._state, dtype=np.float64)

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
            The ``(Coefficients, Valve, sensor)`` constants of the physics
            (:func:`~eha_gym.core.hydraulic_physics.step`) and of the sensor; for
            ``k = 0`` those of the reset.
        drifting : bool
            Whether they are a blend of two entries (inside a ramp).
        """
        if k <= 0 or len(self._schedule) == 1:
            return 0, self._consts[0], False
        i, cv = self._at(k * self.dt)
        return i, cv, cv is not self._consts[i]

    @property
    def schedule(self) -> list[tuple[float, HydraulicParams, float]]:
        """The normalised schedule ``[(t_i, p_i, ramp_i), ...]`` (a copy)."""
        return list(self._schedule)

    def reset(self, rng: np.random.Generator | None = None) -> float:
        """Back to the initial state; return the true position (m). ``rng`` unused."""
        del rng
        self._k = 0
        self._index = 0
        self._cv = self._consts[0]
        self._state = self._x0
        self._pressures = self._p0
        return self._state[0]

    def step(self, u: float) -> float:
        """Apply ``u`` volts for one period; return the true position y(k+1), m."""
        uf = float(u)
        if not math.isfinite(uf):
            raise ValueError(f"u must be a finite valve voltage, got {u!r}")
        self._k += 1
        if len(self._schedule) > 1:
            self._index, self._cv = self._at(self._k * self.dt)
        c, vl, _ = self._cv
        st, impact, peak, pa, pb = physics.step(
            c, vl, self._state, uf, self.substeps, self._h
        )
        if not math.isfinite(st[0] + st[1] + st[2] + st[3]):
            raise FloatingPointError(f"non-finite plant state {st} after u={uf!r}")
        self._state = st
        self._pressures = (pa, pb)  # (those of the new state, a failure's too)
        self._check_failure(impact, peak)
        return st[0]

    def _check_failure(self, impact: float, peak: float) -> None:
        """Raise PlantFailure on a hard impact or a chamber above its rating.

        The rating is checked at every sub-step boundary of the period just
        integrated (``peak``: its start and inner boundaries) and at its end (the
        end state's pressures, kept for :meth:`state_info`).
        """
        p = self.params
        pa, pb = self._pressures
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


@lru_cache(maxsize=64)
def _reference_arx_cached(params: HydraulicParams, dt: float) -> tuple[float, ...]:
    """:func:`~eha_gym.core.arx_fit.fit_arx3` of the paper's identification experiment.

    1000 samples of ``u(k) = clip(2 e(k) - 30 (y_m(k) - 0.075), +-rated_voltage)``,
    ``e`` a random +-1 sequence switching with probability 1/2 every 2 samples
    (``default_rng(0)``), ``y_m`` the plant's noise-free sensor reading: the weak
    position feedback keeps the integrating rod inside the stroke (the paper's
    "regulator in the EHA system"; docs/PHYSICAL.md).
    """
    n, hold, position, u_max = 1000, 2, 0.075, params.rated_voltage
    plant = HydraulicPlant(params, dt=dt, initial_position=position)
    rng = np.random.default_rng(0)
    e = np.repeat(np.where(rng.random(n // hold) < 0.5, -1.0, 1.0), hold)
    y = np.empty(n)
    u = np.empty(n)
    y[0] = plant.measure(plant.reset(), 0)
    for k in range(n):
        u[k] = min(max(2.0 * e[k] - 30.0 * (y[k] - position), -u_max), u_max)
        yk1 = plant.step(u[k])
        if k + 1 < n:
            y[k + 1] = plant.measure(yk1, k + 1)
    return tuple(float(t) for t in fit_arx3(u, y))


def reference_arx(params: HydraulicParams, dt: float = 0.05) -> FloatArray:
    """Third-order ARX ``[a1, a2, a3, b1, b2, b3]`` identified from ``params``.

    :func:`eha_gym.core.arx_fit.fit_arx3` on the paper's identification experiment
    (cached per ``(params, dt)``).
    """
    physics.check_substeps(dt, 1)
    return np.array(_reference_arx_cached(params, float(dt)))


def default_schedule() -> list[tuple[float, HydraulicParams, float]]:
    """Default schedule of ``EHA-Physical-v1``: nominal, then a supply drop at 25 s.

    The supply pressure falls from 40 to 25 bar (a worn pump or a drifting relief
    valve): the identified model's 1 s step response changes by 23 %
    (``docs/PHYSICAL.md``).
    """
    nominal = HydraulicParams()
    return [(0.0, nominal, 0.0), (25.0, replace(nominal, supply_pressure=2.5e6), 0.0)]


def env_schedule(
    schedule: Any, change_time: float | None, dt: float = 0.05
) -> tuple[list[Any], Any]:
    """The env's physical schedule for ``EHA-Physical-v1`` and its reference models.

    Parameters
    ----------
    schedule : None, HydraulicParams or sequence of (t, params[, ramp])
        None: :func:`default_schedule` (its change at ``change_time``; none if
        ``change_time`` is None).
    change_time : float or None
        Time of the default change, s (only with ``schedule=None``; checked to lie
        inside the episode by :class:`~eha_gym.core.config.EnvConfig`).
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
            entries = [entries[0], (float(change_time), entries[1][1], 0.0)]
    else:
        entries = normalise_schedule(schedule)
    label = "identified ARX of the v1 rig at t={:g} s"
    models = ModelSchedule(
        tuple(
            (t, ARXModel.from_theta(reference_arx(p, dt), dt=dt, name=label.format(t)))
            for t, p, *_ in entries
        )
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


class Severity(NamedTuple):
    """A labelled range of a fault family's severity.

    ``mild`` and ``severe`` are the parameter values (``dataclasses.replace`` of
    a nominal set) at the range's two ends. ``scripts/calibrate_physical.py``
    measures the identified model's change (:func:`model_change`) at both and
    writes it into ``docs/PHYSICAL.md``.
    """

    label: str  # "wear/drift" or "gross failure"
    what: str
    mild: dict[str, float]
    severe: dict[str, float]


_W, _F = "wear/drift", "gross failure"

#: Every family of :data:`SCENARIO_FAMILIES`: a realistic wear/drift range and a
#: gross-failure range (fluid-power practice: leakage x3-x30 is wear, x100 and
#: up failure; pump flow down 10-30 % wear, over 50 % failure; supply down
#: 10-25 %; air 0.5-2 % a badly bled system, over 5 % a failure). What each moves
#: the identified model by: ``docs/PHYSICAL.md``.
FAULT_SEVERITIES: dict[str, tuple[Severity, Severity]] = {
    "supply_pressure_drop": (
        Severity(_W, "supply 10-25 % down (36-30 bar)", {"supply_pressure": 3.6e6},
                 {"supply_pressure": 3.0e6}),
        Severity(_F, "supply 50-70 % down (20-12 bar)", {"supply_pressure": 2.0e6},
                 {"supply_pressure": 1.2e6}),
    ),
    "entrained_air": (
        Severity(_W, "free air 1-2 % (badly bled)", {"air_fraction": 0.01},
                 {"air_fraction": 0.02}),
        Severity(_F, "free air 5-10 % (foaming)", {"air_fraction": 0.05},
                 {"air_fraction": 0.10}),
    ),
    "seal_wear": (
        Severity(_W, "cross-piston leakage x3-x30", {"internal_leakage": 3e-13},
                 {"internal_leakage": 3e-12}),
        Severity(_F, "leakage x100-x300 (blown seal)", {"internal_leakage": 1e-11},
                 {"internal_leakage": 3e-11}),
    ),
    "load_mass": (
        Severity(_W, "payload +10-50 % (110-150 kg)", {"mass": 110.0},
                 {"mass": 150.0}),
        Severity(_F, "payload x2-x3 (200-300 kg; a load change, not a fault)",
                 {"mass": 200.0}, {"mass": 300.0}),
    ),
    "valve_wear": (
        Severity(_W, "underlap 1-3 %, null leakage x3-x10",
                 {"lap": -0.01, "null_leakage": 1.5e-12},
                 {"lap": -0.03, "null_leakage": 5e-12}),
        Severity(_F, "underlap 5-10 %, null leakage x30-x100",
                 {"lap": -0.05, "null_leakage": 1.5e-11},
                 {"lap": -0.10, "null_leakage": 5e-11}),
    ),
    "pump_flow_loss": (
        Severity(_W, "pump flow 10-30 % down (32-25 L/min)", {"pump_flow": 5.4e-4},
                 {"pump_flow": 4.2e-4}),
        Severity(_F, "pump flow 50-93 % down (18-2.5 L/min)", {"pump_flow": 3.0e-4},
                 {"pump_flow": 4.2e-5}),
    ),
}  # fmt: skip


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
