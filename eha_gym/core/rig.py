"""Checks and schedules of the rig plant (not its physics).

The physics of ``EHA-Physical-v1`` is :mod:`eha_gym.core.hydraulic_physics`; this
module holds what the plant and the batch functions around it use besides: the
argument checks, the cylinder's geometry, the timing and state of the sampled plant
and the reference-model schedule.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "Cylinder",
    "FloatArray",
    "RigPlant",
    "as_state",
    "batch_inputs",
    "param_list",
    "check_cylinder",
    "check_position",
    "check_substeps",
    "coerce_real_fields",
    "reference_schedule",
    "timed_pairs",
]

FloatArray = NDArray[np.float64]


def as_state(x: ArrayLike, nx: int, name: str = "x") -> FloatArray:
    """``x`` as a finite float array of shape ``(..., nx)``; ValueError otherwise."""
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim < 1 or arr.shape[-1] != nx:
        raise ValueError(f"{name} must have shape (..., {nx}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr!r}")
    return arr


def batch_inputs(x: ArrayLike, u: ArrayLike, nx: int) -> tuple[FloatArray, FloatArray]:
    """A batch of states ``x`` (..., nx) and commands ``u`` broadcast to ``x[..., 0]``.

    Raises
    ------
    ValueError
        If ``x`` or ``u`` is not finite, or ``u`` does not broadcast to the batch.
    """
    xa = as_state(x, nx)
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


def param_list(params: Any, kind: type) -> list[Any]:
    """``[params]`` if a ``kind``, else ``list(params)`` (non-empty, all ``kind``)."""
    if isinstance(params, kind):
        return [params]
    plist = list(params)
    if not plist or not all(isinstance(p, kind) for p in plist):
        raise ValueError(
            f"params must be a {kind.__name__} or a non-empty sequence of them, "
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


def check_position(position: float, stroke: float) -> float:
    """``position`` (m) as a float inside ``[0, stroke]``; ValueError otherwise."""
    pos = float(position)
    if not (math.isfinite(pos) and 0.0 <= pos <= stroke):
        raise ValueError(
            f"position must lie in [0, stroke={stroke:g}] m, got {position!r}"
        )
    return pos


def coerce_real_fields(obj: Any, *, finite: bool) -> None:
    """Turn every field of the frozen dataclass ``obj`` into a float, or raise.

    Parameters
    ----------
    obj : dataclass instance
        Its fields must be real numbers (not bool).
    finite : bool
        Also reject inf and nan.
    """
    for f in fields(obj):
        value = getattr(obj, f.name)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{f.name} must be a real number, got {value!r}")
        if finite and not math.isfinite(value):
            raise ValueError(f"{f.name} must be finite, got {value!r}")
        object.__setattr__(obj, f.name, float(value))


class Cylinder:
    """Geometry of a single-rod cylinder: bore, rod and stroke (m), dead volumes (m^3).

    A base of the rig models' frozen parameter dataclasses.
    """

    bore_diameter: float
    rod_diameter: float
    stroke: float
    dead_volume_a: float
    dead_volume_b: float

    @property
    def piston_area(self) -> float:
        """Cap-side piston area A_a = pi D^2 / 4, m^2."""
        return math.pi * self.bore_diameter**2 / 4.0

    @property
    def annulus_area(self) -> float:
        """Rod-side annulus area A_b = pi (D^2 - d^2) / 4, m^2."""
        return math.pi * (self.bore_diameter**2 - self.rod_diameter**2) / 4.0

    def geometry(self) -> tuple[float, float, float, float, float]:
        """``(A_a, A_b, stroke, V_0a, V_0b)``: m^2, m^2, m, m^3, m^3."""
        return (
            self.piston_area,
            self.annulus_area,
            self.stroke,
            self.dead_volume_a,
            self.dead_volume_b,
        )


def check_cylinder(p: Any) -> None:
    """Check a cylinder: rod thinner than the bore (m), tank below supply (Pa).

    ``p`` has ``rod_diameter``, ``bore_diameter``, ``tank_pressure`` and
    ``supply_pressure``; ValueError names the bad value.
    """
    if p.rod_diameter >= p.bore_diameter:
        raise ValueError(
            "rod_diameter must be smaller than bore_diameter "
            f"({p.bore_diameter:g} m), got {p.rod_diameter:g}"
        )
    if p.tank_pressure >= p.supply_pressure:
        raise ValueError(
            "tank_pressure must be below supply_pressure "
            f"({p.supply_pressure:g} Pa), got {p.tank_pressure:g}"
        )


def timed_pairs(
    entries: Any, kind: type, expected: str, name: str
) -> list[tuple[float, Any]]:
    """``entries`` as ``[(float(t), x), ...]`` with every ``x`` a ``kind``.

    Parameters
    ----------
    entries : iterable of (time, kind) pairs
        Times in s.
    kind : type
        What each entry's second item must be.
    expected, name : str
        For the messages: "schedule must be {expected}, got ..." and "schedule
        entry at t=... is not {name}: ...".

    Raises
    ------
    ValueError
        If ``entries`` is not a sequence of pairs, or an item is not a ``kind``.
    """
    try:
        pairs = [(float(t), x) for t, x in entries]
    except (TypeError, ValueError) as e:
        raise ValueError(f"schedule must be {expected}, got {entries!r}") from e
    for t, x in pairs:
        if not isinstance(x, kind):
            raise ValueError(f"schedule entry at t={t:g} is not {name}: {x!r}")
    return pairs


def reference_schedule(
    entries: Iterable[Sequence[Any]],
    theta: Callable[[Any, float], ArrayLike],
    dt: float,
    label: str,
) -> Any:
    """A ModelSchedule of the ARX model ``theta(params, dt)`` of each entry.

    Parameters
    ----------
    entries : iterable of (t, params, ...)
        Schedule entries; the model of ``params`` is in force from ``t`` (s).
    theta : callable
        ``theta(params, dt)`` -> ``[a1, a2, a3, b1, b2, b3]``.
    dt : float
        Sampling period, s.
    label : str
        Model names are ``f"{label} at t={t:g} s"``.

    Returns
    -------
    eha_gym.core.models.ModelSchedule
    """
    from eha_gym.core.models import ARXModel, ModelSchedule

    return ModelSchedule(
        tuple(
            (
                e[0],
                ARXModel.from_theta(
                    theta(e[1], dt), dt=dt, name=f"{label} at t={e[0]:g} s"
                ),
            )
            for e in entries
        )
    )


class RigPlant:
    """What the two sampled rig plants share: timing, state and the command check.

    A subclass sets ``_state`` (tuple of ``NX`` floats) and ``_k`` (samples since
    reset) and calls :meth:`_init_timing` in its constructor.
    """

    dt: float
    substeps: int
    _h: float
    _k: int
    _state: tuple[float, ...]

    def _init_timing(self, dt: float, substeps: int) -> None:
        check_substeps(dt, substeps)
        self.dt = float(dt)
        self.substeps = int(substeps)
        self._h = self.dt / self.substeps

    @property
    def time(self) -> float:
        """Current sample time ``k dt``, s."""
        return self._k * self.dt

    @property
    def state(self) -> FloatArray:
        """Current state, shape (NX,) (a copy)."""
        return np.array(self._state, dtype=np.float64)

    def _command(self, u: float) -> float:
        """``u`` as a finite float (V), the sample counter advanced."""
        uf = float(u)
        if not math.isfinite(uf):
            raise ValueError(f"u must be a finite valve voltage, got {u!r}")
        self._k += 1
        return uf

    def _accept(self, st: tuple[float, ...], uf: float) -> None:
        """Take ``st`` as the new state; FloatingPointError if it is not finite."""
        if not math.isfinite(st[0] + st[1] + st[2] + st[3]):
            raise FloatingPointError(f"non-finite plant state {st} after u={uf!r}")
        self._state = st
