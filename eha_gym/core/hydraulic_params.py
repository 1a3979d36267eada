"""The parameters of ``EHA-Physical-v1``: :class:`HydraulicParams` and their ranges.

Every default has a physical counterpart and a stated range (:data:`RANGES`,
``docs/PHYSICAL.md``); the physics that uses them is
:mod:`eha_gym.core.hydraulic_physics`, the plant :mod:`eha_gym.core.hydraulics`
(which re-exports both names).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

__all__ = ["P0", "RANGES", "HydraulicParams"]

P0 = 101_325.0
"""Atmospheric pressure, Pa absolute (the pressures of the model are gauge)."""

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
    "valve_time_constant": (3e-3, 5e-2),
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
    "sensor_time_constant": (0.0, 0.032),
}


@dataclass(frozen=True)
class HydraulicParams:
    """Parameters of the v1 rig (SI units; ranges in :data:`RANGES`).

    Each default's source and stated range is in the parameter table of
    ``docs/PHYSICAL.md`` (the defaults' sources and their measured effects).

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
    """Cap-side volume at y = 0 (manifold, hose, cylinder port), m^3."""
    dead_volume_b: float = 8.0e-5
    """Rod-side volume at y = L, m^3 (as the cap side)."""
    bulk_modulus: float = 1.0e9
    """Bulk modulus of oil and hose walls, air excluded, Pa."""
    air_fraction: float = 0.005
    """Free (entrained) air, volume fraction at atmospheric pressure, -."""
    vapour_pressure: float = 2.0e3
    """Absolute pressure floor (vapour / air release pressure of mineral oil), Pa."""
    mass: float = 100.0
    """Moving mass (piston, rod, the load on top of the rod), kg: the load whose
    weight balances the area ratio at 40 bar, ``M g = (A_a - A_b) P_s / 2``."""
    gravity: float = 9.81
    """Gravity along the rod (vertical rig, load on top: Fig. 1), m/s^2."""
    viscous_friction: float = 1500.0
    """Viscous friction B, N s/m; above the Stribeck curve's steepest negative slope
    (1.3 kN s/m here), else the rod sticks and slips at low speed."""
    coulomb_friction: float = 60.0
    """Coulomb (sliding) friction F_c, N."""
    static_friction: float = 75.0
    """Breakaway (static) friction F_s >= F_c, N (typically 1.2-2 F_c)."""
    stribeck_velocity: float = 1.0e-2
    """Stribeck velocity v_s, m/s (1-20 mm/s for hydraulic seals)."""
    friction_velocity: float = 2.0e-4
    """Velocity v_eps of the tanh regularisation of the friction sign, m/s."""
    load_force: float = 0.0
    """External force on the rod, positive pushing it in, N (disturbance)."""
    supply_pressure: float = 4.0e6
    """Pump relief setting P_s, Pa (a bench power pack's 40 bar)."""
    tank_pressure: float = 0.0
    """Return-line pressure P_t, Pa gauge."""
    pump_flow: float = 6.0e-4
    """Fixed-displacement pump delivery, m^3/s: the most the P-edges together pass."""
    rated_flow: float = 2.667e-4
    """Flow of one fully open edge at ``rated_pressure_drop``, m^3/s (16 L/min)."""
    rated_pressure_drop: float = 1.0e6
    """Pressure drop per edge at which ``rated_flow`` is rated, Pa."""
    pressure_smoothing: float = 5.0e4
    """Pressure scale delta of the regularised square root (laminar below), Pa."""
    null_leakage: float = 5.0e-13
    """Laminar leakage conductance of each metering edge at null, m^3/(s Pa)."""
    lap: float = 0.0
    """Spool lap, normalised travel: > 0 overlap (dead band ``lap u_rated`` V)."""
    null_shift: float = 0.0
    """Valve null shift, V: the command at which the spool is centred."""
    hysteresis: float = 0.002
    """Hysteresis width, fraction of full command."""
    valve_time_constant: float = 0.05
    """First-order time constant of the spool's response, s (a proportional valve
    without spool-position feedback)."""
    spool_rate_limit: float = 100.0
    """Maximum spool speed, full strokes per second, 1/s (solenoid force limit)."""
    rated_voltage: float = 10.0
    """Command for full spool stroke, V (+-10 V card input)."""
    internal_leakage: float = 1.0e-13
    """Cross-piston leakage C_i, m^3/(s Pa) (new seal: 0.06 L/min at 100 bar)."""
    relief_pressure: float = 8.0e6
    """Cracking pressure difference of the cross-port relief valves, Pa."""
    relief_conductance: float = 3.0e-10
    """Relief flow per Pa above cracking, m^3/(s Pa)."""
    stop_stiffness: float = 2.0e7
    """Contact stiffness of the end stops (cylinder head and mounting), N/m."""
    stop_damping: float = 1.0e4
    """Contact damping of the end stops, N s/m."""
    max_impact_velocity: float = 0.2
    """Fastest allowed impact of the piston on a stop, m/s; faster ends the episode."""
    pressure_rating: float = 1.6e7
    """Nominal pressure of the cylinder, Pa; above it the episode ends."""
    sensor_bias: float = 0.0
    """Position sensor offset, m."""
    sensor_drift: float = 0.0
    """Position sensor offset drift, m/s (added ``sensor_drift * t``)."""
    sensor_gain: float = 1.0
    """Position sensor gain, -."""
    sensor_resolution: float = 0.0
    """Position sensor quantisation step, m (0: none; 12 bits over 0.2 m: 5e-5)."""
    sensor_time_constant: float = 0.022
    """Time constant of the first-order analogue anti-aliasing filter in front of
    the position sampling, s (0: none)."""

    @property
    def piston_area(self) -> float:
        """Cap-side piston area A_a = pi D^2 / 4, m^2."""
        return math.pi * self.bore_diameter**2 / 4.0

    @property
    def annulus_area(self) -> float:
        """Rod-side annulus area A_b = pi (D^2 - d^2) / 4, m^2."""
        return math.pi * (self.bore_diameter**2 - self.rod_diameter**2) / 4.0

    def __post_init__(self) -> None:
        for f in fields(self):  # every field a float (not a bool), finite
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"{f.name} must be a real number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"{f.name} must be finite, got {value!r}")
            object.__setattr__(self, f.name, float(value))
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
        if self.rod_diameter >= self.bore_diameter:
            raise ValueError(
                "rod_diameter must be smaller than bore_diameter "
                f"({self.bore_diameter:g} m), got {self.rod_diameter:g}"
            )
        if self.tank_pressure >= self.supply_pressure:
            raise ValueError(
                "tank_pressure must be below supply_pressure "
                f"({self.supply_pressure:g} Pa), got {self.tank_pressure:g}"
            )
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
        if self.vapour_pressure >= P0:
            raise ValueError(
                f"vapour_pressure must be below atmospheric ({P0} Pa), "
                f"got {self.vapour_pressure}"
            )
