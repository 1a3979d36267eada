"""Reference (set-point) generators for the EHA position loop.

Every generator is a small frozen object with documented parameters (SI units: metres
and seconds) and one method, :meth:`Reference.sample`, which returns the
whole signal ``r(0..n-1)`` at sampling time ``dt``. Random generators draw only from
the ``rng`` they are given (the env passes a child of its ``np_random``).

The default, :class:`SquareWave` between 10 mm and 50 mm with a 5 s period, stays
inside the rig's 150 mm stroke and, through its steps, excites all six ARX parameters
(a single sine does not: it is persistently exciting of order 2 only).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

__all__ = [
    "Reference",
    "SquareWave",
    "Sine",
    "RandomSteps",
    "Triangle",
    "Chirp",
    "PRBS",
    "ArrayReference",
    "REFERENCES",
    "make_reference",
]


def _check_finite(name: str, value: Any) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name} must be a real number, got {value!r}") from e
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return v


def _check_positive(name: str, value: Any) -> float:
    v = _check_finite(name, value)
    if v <= 0.0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    return v


class Reference(ABC):
    """Base class: a reference signal sampled at ``dt``."""

    #: True when :meth:`sample` uses its ``rng``.
    random: bool = False
    #: Fields that must be finite, and fields that must be > 0 (checked on creation).
    _finite_fields: ClassVar[tuple[str, ...]] = ()
    _positive_fields: ClassVar[tuple[str, ...]] = ()

    def __post_init__(self) -> None:
        for name in self._finite_fields:
            _check_finite(name, getattr(self, name))
        for name in self._positive_fields:
            _check_positive(name, getattr(self, name))

    @abstractmethod
    def _sample(self, n: int, dt: float, rng: np.random.Generator) -> np.ndarray: ...

    def sample(
        self, n: int, dt: float = 0.05, rng: np.random.Generator | None = None
    ) -> np.ndarray:
        """The signal ``r(0..n-1)`` [m] as a float64 array of shape ``(n,)``.

        Parameters
        ----------
        n : int
            Number of samples (positive).
        dt : float
            Sampling time [s].
        rng : numpy.random.Generator, optional
            Source of randomness for random generators. Required for them: a random
            reference never falls back on global state.
        """
        if int(n) != n or n <= 0:
            raise ValueError(
                f"number of samples n must be a positive integer, got {n!r}"
            )
        dt = _check_positive("dt", dt)
        if self.random and rng is None:
            raise ValueError(
                f"{type(self).__name__} is random: pass rng=np.random.Generator"
            )
        r = self._sample(
            int(n), dt, rng if rng is not None else np.random.default_rng(0)
        )
        r = np.asarray(r, dtype=np.float64)
        if not np.all(np.isfinite(r)):
            raise ValueError(f"{type(self).__name__} produced non-finite values")
        return r


@dataclass(frozen=True)
class SquareWave(Reference):
    """Square wave between ``low`` and ``high`` [m] with period ``period`` [s].

    Starts at ``high`` when ``start_high`` (so the first step happens at t = 0).
    """

    low: float = 0.01
    high: float = 0.05
    period: float = 5.0
    start_high: bool = True

    _finite_fields = ("low", "high")
    _positive_fields = ("period",)

    def _sample(self, n: int, dt: float, rng: np.random.Generator) -> np.ndarray:
        # Integer arithmetic on samples avoids floating-point jitter at the edges.
        half = max(int(round(self.period / (2 * dt))), 1)
        phase = (np.arange(n) // half) % 2
        first, second = (
            (self.high, self.low) if self.start_high else (self.low, self.high)
        )
        return np.where(phase == 0, first, second).astype(np.float64)


@dataclass(frozen=True)
class _AboutOffset(Reference):
    """Base of the signals ``offset + amplitude * (a shape in [-1, 1])`` [m]."""

    offset: float = 0.03
    amplitude: float = 0.02

    _finite_fields: ClassVar[tuple[str, ...]] = ("offset", "amplitude")


@dataclass(frozen=True)
class Sine(_AboutOffset):
    """``offset + amplitude sin(2 pi t / period + phase)`` [m]."""

    period: float = 5.0
    phase: float = 0.0

    _finite_fields = ("offset", "amplitude", "phase")
    _positive_fields = ("period",)

    def _sample(self, n: int, dt: float, rng: np.random.Generator) -> np.ndarray:
        t = np.arange(n) * dt
        return self.offset + self.amplitude * np.sin(
            2 * np.pi * t / self.period + self.phase
        )


@dataclass(frozen=True)
class Triangle(Reference):
    """Triangle wave between ``low`` and ``high`` [m], ``period`` [s], rising first."""

    low: float = 0.01
    high: float = 0.05
    period: float = 5.0

    _finite_fields = ("low", "high")
    _positive_fields = ("period",)

    def _sample(self, n: int, dt: float, rng: np.random.Generator) -> np.ndarray:
        frac = (np.arange(n) * dt / self.period) % 1.0
        tri = 1.0 - np.abs(2.0 * frac - 1.0)  # 0 -> 1 -> 0
        return self.low + (self.high - self.low) * tri


@dataclass(frozen=True)
class Chirp(_AboutOffset):
    """Linear chirp ``f0`` -> ``f1`` [Hz] over ``duration`` [s] about ``offset`` [m]."""

    f0: float = 0.05
    f1: float = 2.0
    duration: float = 50.0

    _positive_fields = ("f0", "f1", "duration")

    def _sample(self, n: int, dt: float, rng: np.random.Generator) -> np.ndarray:
        from scipy.signal import chirp

        t = np.arange(n) * dt
        return self.offset + self.amplitude * chirp(t, self.f0, self.duration, self.f1)


@dataclass(frozen=True)
class RandomSteps(Reference):
    """Piecewise-constant levels drawn uniformly in ``[low, high]`` [m].

    Each level is held for a duration drawn uniformly in ``[min_hold, max_hold]`` [s].
    """

    low: float = 0.01
    high: float = 0.07
    min_hold: float = 1.0
    max_hold: float = 4.0
    random: bool = field(default=True, init=False, repr=False)

    def __post_init__(self) -> None:
        if _check_finite("low", self.low) > _check_finite("high", self.high):
            raise ValueError(
                f"low must not exceed high, got low={self.low}, high={self.high}"
            )
        if _check_positive("min_hold", self.min_hold) > _check_positive(
            "max_hold", self.max_hold
        ):
            raise ValueError(
                "min_hold must not exceed max_hold, "
                f"got {self.min_hold} > {self.max_hold}"
            )

    def _sample(self, n: int, dt: float, rng: np.random.Generator) -> np.ndarray:
        r = np.empty(n)
        k = 0
        while k < n:
            hold = max(int(round(rng.uniform(self.min_hold, self.max_hold) / dt)), 1)
            r[k : k + hold] = rng.uniform(self.low, self.high)
            k += hold
        return r


@dataclass(frozen=True)
class PRBS(_AboutOffset):
    """Pseudo-random binary sequence ``offset +- amplitude`` [m] for identification.

    A random binary level is drawn every ``hold`` seconds (each level held at least
    that long), which keeps the spectrum flat up to about ``1/(2 hold)`` Hz.
    """

    hold: float = 0.5
    random: bool = field(default=True, init=False, repr=False)

    _positive_fields = ("hold",)

    def _sample(self, n: int, dt: float, rng: np.random.Generator) -> np.ndarray:
        h = max(int(round(self.hold / dt)), 1)
        levels = rng.choice(np.array([-1.0, 1.0]), size=n // h + 1)
        return self.offset + self.amplitude * np.repeat(levels, h)[:n]


@dataclass(frozen=True, eq=False)
class ArrayReference(Reference):
    """A user-supplied signal [m]; held at its last value past its end."""

    values: np.ndarray

    def __post_init__(self) -> None:
        try:
            v = np.array(self.values, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError) as e:
            raise ValueError(
                f"values must be an array of numbers, got {self.values!r}"
            ) from e
        if v.size == 0 or not np.all(np.isfinite(v)):
            raise ValueError("values must be a non-empty array of finite numbers")
        v.setflags(write=False)
        object.__setattr__(self, "values", v)

    def _sample(self, n: int, dt: float, rng: np.random.Generator) -> np.ndarray:
        if n <= self.values.size:
            return self.values[:n].copy()
        return np.r_[self.values, np.full(n - self.values.size, self.values[-1])]


#: Reference names accepted by :func:`make_reference` and the env's ``reference``.
REFERENCES: dict[str, type[Reference]] = {
    "square": SquareWave,
    "sine": Sine,
    "random_steps": RandomSteps,
    "triangle": Triangle,
    "chirp": Chirp,
    "prbs": PRBS,
}


def make_reference(
    reference: str | Reference | Any = "square", **kwargs: Any
) -> Reference:
    """Build a reference from a name and keyword parameters, or pass one through.

    Parameters
    ----------
    reference : str, Reference or array_like
        A name in :data:`REFERENCES`, a :class:`Reference`, or an array of values (an
        :class:`ArrayReference`).
    **kwargs
        The generator's parameters (see each class).

    Raises
    ------
    ValueError
        For an unknown name or parameter.

    Examples
    --------
    >>> make_reference("square", period=2.0).sample(6, dt=0.5).tolist()
    [0.05, 0.05, 0.01, 0.01, 0.05, 0.05]
    """
    if isinstance(reference, Reference):
        if kwargs:
            raise ValueError(
                f"reference parameters {sorted(kwargs)} given with a Reference object"
            )
        return reference
    if isinstance(reference, str):
        if reference not in REFERENCES:
            raise ValueError(
                f"unknown reference {reference!r}; "
                f"expected one of {sorted(REFERENCES)}, "
                "a Reference object or an array"
            )
        cls = REFERENCES[reference]
        try:
            return cls(**kwargs)
        except TypeError as e:
            raise ValueError(
                f"bad parameters {kwargs} for reference {reference!r}: {e}"
            ) from e
    if kwargs:
        raise ValueError(
            f"reference parameters {sorted(kwargs)} given with an array reference"
        )
    return ArrayReference(reference)
