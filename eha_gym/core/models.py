"""ARX models of the EHA position loop, the paper's models, and schedules of models.

Polynomials are 1-D float arrays in ascending powers of the backward shift operator
``z^-1`` (index ``i`` holds the coefficient of ``z^-i``). ``A`` is monic,
``A = [1, a1, ..., a_na]``; ``B`` carries its delay, ``B = [0, b1, ..., b_nb]``. The
parameter vector is ``theta = [a1, ..., a_na, b1, ..., b_nb]`` (MATLAB's ordering).

References
----------
R. Ghazali et al., "Self-tuning control of an electro-hydraulic actuator system",
IJSSIS 4(2), 2011. Eqs. 6, 15, 16 and Table 2.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from eha_gym.core.task import entry_at, sample_index

__all__ = [
    "DEFAULT_DT",
    "MODEL_SETS",
    "ARXModel",
    "ModelSchedule",
    "RandomChangeSampler",
    "paper_models",
    "paper_schedule",
    "as_schedule",
]

#: Sampling time of the paper's experiments [s].
DEFAULT_DT = 0.05

#: Names accepted by :func:`paper_models`.
MODEL_SETS = ("sign-consistent", "printed")

_B_PAPER = (0.0, 0.01176, -0.01463, 0.00589)
# Table 2 gives a3 = -0.08952 for H; Eq. 15 prints +0.08952. Eq. 16 prints
# a3 = +0.10952 for H'. See docs/PAPER_NOTES.md: the negative sign is the physical one.
_A_H = {
    "sign-consistent": (1.0, -1.841, 0.9311, -0.08952),
    "printed": (1.0, -1.841, 0.9311, 0.08952),
}
_A_H2 = {
    "sign-consistent": (1.0, -1.952, 0.9821, -0.10952),
    "printed": (1.0, -1.952, 0.9821, 0.10952),
}


def _as_coefficients(values: Any, name: str) -> np.ndarray:
    try:
        arr = np.array(values, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(
            f"{name} must be a 1-D array of real numbers, got {values!r}"
        ) from e
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"{name} must be a non-empty 1-D array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


def _validate_dt(dt: Any) -> float:
    try:
        dt_f = float(dt)
    except (TypeError, ValueError) as e:
        raise ValueError(
            f"sampling time dt must be a positive number, got {dt!r}"
        ) from e
    if not math.isfinite(dt_f) or dt_f <= 0.0:
        raise ValueError(f"sampling time dt must be positive and finite, got {dt!r}")
    return dt_f


@dataclass(frozen=True, eq=False)
class ARXModel:
    """An immutable discrete-time ARX model ``A(z^-1) y(k) = B(z^-1) u(k)``.

    Parameters
    ----------
    A : array_like, shape (na + 1,)
        Monic denominator ``[1, a1, ..., a_na]`` in powers of ``z^-1``.
    B : array_like, shape (nb + 1,)
        Numerator with its delay, ``[0, b1, ..., b_nb]``. ``B[0]`` must be 0: the
        position cannot respond to the command of the same sample.
    dt : float
        Sampling time [s].
    name : str
        Label used in plots and reports.

    Raises
    ------
    ValueError
        If ``A`` is not monic, ``B[0] != 0``, a coefficient is not finite or ``dt``
        is not positive.

    Examples
    --------
    >>> from eha_gym.core.models import paper_models
    >>> H, H2 = paper_models("sign-consistent")
    >>> [round(float(p.real), 4) for p in sorted(H.poles(), key=lambda p: -p.real)]
    [0.9976, 0.7185, 0.1249]
    """

    A: Any
    B: Any
    dt: float = DEFAULT_DT
    name: str = field(default="")

    def __post_init__(self) -> None:
        A = _as_coefficients(self.A, "A")
        B = _as_coefficients(self.B, "B")
        if abs(A[0] - 1.0) > 1e-12:
            raise ValueError(f"A must be monic (A[0] == 1), got A[0]={float(A[0])!r}")
        if B[0] != 0.0:
            raise ValueError(
                "B must carry its delay (B[0] == 0, B = [0, b1, ...]), "
                f"got B[0]={float(B[0])!r}"
            )
        if B.size < 2:
            raise ValueError(
                f"B must have at least one non-delay coefficient, got {B.tolist()}"
            )
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)
        object.__setattr__(self, "dt", _validate_dt(self.dt))

    @classmethod
    def from_theta(
        cls,
        theta: Any,
        na: int = 3,
        nb: int | None = None,
        dt: float = DEFAULT_DT,
        name: str = "",
    ) -> ARXModel:
        """Build a model from ``theta = [a1..a_na, b1..b_nb]`` (one sample of delay)."""
        th = _as_coefficients(theta, "theta")
        nb = th.size - na if nb is None else nb
        if na < 0 or nb < 1 or na + nb != th.size:
            raise ValueError(
                f"theta of length {th.size} does not split into na={na}, nb={nb}"
            )
        return cls(np.r_[1.0, th[:na]], np.r_[0.0, th[na:]], dt=dt, name=name)

    @property
    def na(self) -> int:
        """Order of ``A``."""
        return self.A.size - 1

    @property
    def nb(self) -> int:
        """Number of coefficients of ``B`` after the leading delay sample."""
        return self.B.size - 1

    @property
    def theta(self) -> np.ndarray:
        """Parameter vector ``[a1..a_na, b1..b_nb]``."""
        return np.r_[self.A[1:], self.B[1:]]

    def poles(self) -> np.ndarray:
        """Poles in the z-plane (roots of ``z^na A(z^-1)``)."""
        return np.roots(self.A) if self.na > 0 else np.zeros(0, dtype=complex)

    def with_gain(self, scale: float) -> ARXModel:
        """The same model with ``B`` scaled by ``scale`` (a flow-gain change)."""
        return ARXModel(self.A, self.B * float(scale), self.dt, self.name)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ARXModel):
            return NotImplemented
        return (
            self.dt == other.dt
            and np.array_equal(self.A, other.A)
            and np.array_equal(self.B, other.B)
        )

    def __hash__(self) -> int:
        return hash((self.A.tobytes(), self.B.tobytes(), self.dt))

    def __repr__(self) -> str:
        label = f"{self.name!r}, " if self.name else ""
        return (
            f"ARXModel({label}A={self.A.tolist()}, B={self.B.tolist()}, dt={self.dt})"
        )


def paper_models(model_set: str = "sign-consistent") -> tuple[ARXModel, ARXModel]:
    """The paper's models ``(H, H')``.

    Parameters
    ----------
    model_set : {"sign-consistent", "printed"}
        ``"sign-consistent"`` (default) takes ``a3`` negative in both models, as Table 2
        gives it for H: real poles, a near-integrator plant. ``"printed"`` takes Eqs. 15
        and 16 literally (``a3 = +0.08952`` and ``+0.10952``).

    Raises
    ------
    ValueError
        For an unknown ``model_set``.
    """
    if model_set not in MODEL_SETS:
        raise ValueError(
            f"unknown model_set {model_set!r}; expected one of {MODEL_SETS}"
        )
    H = ARXModel(_A_H[model_set], _B_PAPER, DEFAULT_DT, name=f"H ({model_set})")
    H2 = ARXModel(_A_H2[model_set], _B_PAPER, DEFAULT_DT, name=f"H' ({model_set})")
    return H, H2


@dataclass(frozen=True, eq=False)
class ModelSchedule:
    """A piecewise-constant schedule of ARX models.

    ``entries[i] = (t_i, model_i)``: ``model_i`` produces every output sample ``y(k)``
    with ``t_i <= k dt < t_{i+1}``. The first time must be 0 and times must increase
    strictly; all models must share one sampling time.

    Examples
    --------
    >>> from eha_gym.core.models import paper_schedule
    >>> s = paper_schedule()
    >>> [t for t, _ in s.entries]
    [0.0, 25.0]
    >>> [m.name for _, m in s.entries]
    ['H (sign-consistent)', "H' (sign-consistent)"]
    """

    entries: tuple[tuple[float, ARXModel], ...]
    # Derived from entries in __post_init__ (not arguments).
    #: The models in order.
    models: tuple[ARXModel, ...] = field(init=False, repr=False)
    #: Largest ``A`` order in the schedule.
    na: int = field(init=False, repr=False)
    #: Largest ``B`` order in the schedule.
    nb: int = field(init=False, repr=False)
    #: Times of the changes (every entry after the first) [s].
    change_times: tuple[float, ...] = field(init=False, repr=False)
    _changes: tuple[int, ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        try:
            entries = tuple((float(t), m) for t, m in self.entries)
        except (TypeError, ValueError) as e:
            raise ValueError(
                "schedule must be a sequence of (time, ARXModel) pairs, got "
                f"{self.entries!r}"
            ) from e
        for t, m in entries:
            if not isinstance(m, ARXModel):
                raise ValueError(f"schedule entry at t={t:g} is not an ARXModel: {m!r}")
        if not entries:
            raise ValueError("schedule must contain at least one (time, model) pair")
        for t, _ in entries:
            if not math.isfinite(t):
                raise ValueError(f"schedule times must be finite, got {t!r}")
        if entries[0][0] != 0.0:
            raise ValueError(
                f"schedule must start at time 0.0, got first time {entries[0][0]!r}"
            )
        times = [t for t, _ in entries]
        for t0, t1 in zip(times[:-1], times[1:], strict=True):
            if not t1 > t0:
                raise ValueError(f"schedule times must increase strictly, got {times}")
        dts = {m.dt for _, m in entries}
        if len(dts) > 1:
            raise ValueError(
                f"all models of a schedule must share one dt, got {sorted(dts)}"
            )
        object.__setattr__(self, "entries", entries)
        models = tuple(m for _, m in entries)
        dt = entries[0][1].dt
        derived = {
            "models": models,
            "na": max(m.na for m in models),
            "nb": max(m.nb for m in models),
            "change_times": tuple(t for t, _ in entries[1:]),
            "_changes": tuple(sample_index(t, dt) for t, _ in entries[1:]),
        }
        for key, value in derived.items():
            object.__setattr__(self, key, value)

    @property
    def dt(self) -> float:
        """Sampling time shared by the models [s]."""
        return self.entries[0][1].dt

    def change_samples(self) -> tuple[int, ...]:
        """Sample indices of the changes (first ``k`` with ``k dt >= t``)."""
        return self._changes

    def index_at_samples(self, n: int) -> np.ndarray:
        """For samples ``k = 0..n-1``, the index of the schedule entry in force."""
        changes = np.array(self.change_samples(), dtype=np.int64)
        k = np.arange(int(n), dtype=np.int64)
        return entry_at(np.broadcast_to(changes, (k.size, changes.size)), k).astype(
            np.intp
        )

    def polynomials(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``(A, B)`` of shapes ``(n, na+1)``, ``(n, nb+1)``: row k produces y(k)."""
        na, nb = self.na, self.nb
        As = np.array([np.pad(m.A, (0, na + 1 - m.A.size)) for m in self.models])
        Bs = np.array([np.pad(m.B, (0, nb + 1 - m.B.size)) for m in self.models])
        idx = self.index_at_samples(n)
        return As[idx], Bs[idx]

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ModelSchedule):
            return NotImplemented
        return len(self.entries) == len(other.entries) and all(
            t0 == t1 and m0 == m1
            for (t0, m0), (t1, m1) in zip(self.entries, other.entries, strict=True)
        )

    __hash__ = None  # type: ignore[assignment]


def paper_schedule(
    model_set: str = "sign-consistent", change_time: float | None = 25.0
) -> ModelSchedule:
    """The paper's scenario: H from 0 s, H' from ``change_time`` (None: no change)."""
    H, H2 = paper_models(model_set)
    if change_time is None:
        return ModelSchedule(((0.0, H),))
    return ModelSchedule(((0.0, H), (float(change_time), H2)))


def as_schedule(
    value: ModelSchedule | Iterable[tuple[float, ARXModel]] | ARXModel,
) -> ModelSchedule:
    """Coerce a schedule, a list of ``(time, model)`` pairs or a single model."""
    if isinstance(value, ModelSchedule):
        return value
    if isinstance(value, ARXModel):
        return ModelSchedule(((0.0, value),))
    try:
        entries = tuple(value)
    except TypeError as e:
        raise ValueError(
            "schedule must be a ModelSchedule, an ARXModel or (time, model) pairs, "
            f"got {value!r}"
        ) from e
    return ModelSchedule(entries)


@dataclass(frozen=True)
class RandomChangeSampler:
    """One randomised-change schedule per episode (the ``EHA-Random-v0`` scenario).

    The plant starts as the nominal H and changes once, at a time drawn uniformly from
    ``change_time_range``, to

    ``A' = A_H + alpha (A_H' - A_H)``, ``B' = kappa B_H``

    with ``alpha ~ U(alpha_range)`` (the size and direction of the change in A along the
    paper's own change: ``alpha = 1`` is H', ``alpha < 0`` moves the other way) and
    ``kappa ~ U(gain_range)`` (a flow-gain change: a supply-pressure drop or valve wear
    scales B).

    Parameters
    ----------
    model_set : str
        Which reading of the paper's models supplies H and H'.
    change_time_range : (float, float)
        Bounds of the change time [s].
    alpha_range : (float, float)
        Bounds of the A-change coefficient (dimensionless).
    gain_range : (float, float)
        Bounds of the B gain factor (dimensionless, positive).
    """

    model_set: str = "sign-consistent"
    change_time_range: tuple[float, float] = (10.0, 40.0)
    alpha_range: tuple[float, float] = (-1.0, 1.5)
    gain_range: tuple[float, float] = (0.4, 1.6)

    def __post_init__(self) -> None:
        paper_models(self.model_set)  # validates the name
        for name in ("change_time_range", "alpha_range", "gain_range"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ValueError(
                    f"{name} must be (low, high) with low <= high, got {(lo, hi)!r}"
                )
        if self.gain_range[0] <= 0:
            raise ValueError(f"gain_range must be positive, got {self.gain_range!r}")
        if self.change_time_range[0] <= 0:
            raise ValueError(
                "change_time_range must lie after t = 0, "
                f"got {self.change_time_range!r}"
            )

    def draw(self, rng: np.random.Generator) -> tuple[float, float, float]:
        """Draw one episode's change: ``(time [s], alpha, gain)``.

        The time is rounded to a whole sample of the paper's ``dt``. The three draws,
        in this order, are the whole use of ``rng``; the vector env maps its own
        draws by :meth:`from_uniforms` as this does.
        """
        # rng.uniform(lo, hi) is lo + (hi - lo) * rng.random() in float64, draw for
        # draw; the three doubles in one call cost a third of three uniform calls.
        x0, x1, x2 = rng.random(3).tolist()
        return self.from_uniforms(x0, x1, x2)

    def from_uniforms(self, x0: Any, x1: Any, x2: Any) -> tuple[Any, Any, Any]:
        """:meth:`draw` of the three ``rng.random()`` doubles it takes, in order.

        Floats give floats; arrays (one entry per episode) give arrays of the same
        doubles, operation for operation (``np.rint`` rounds half to even as
        ``round`` does).
        """
        dt = _sampler_models(self.model_set)[0].dt
        (t0, t1), (a0, a1), (g0, g1) = (
            self.change_time_range,
            self.alpha_range,
            self.gain_range,
        )
        t = t0 + (t1 - t0) * x0
        if isinstance(t, np.ndarray):
            t = np.rint(t / dt) * dt
        else:
            t = round(float(t) / dt) * dt
        alpha = a0 + (a1 - a0) * x1
        kappa = g0 + (g1 - g0) * x2
        if not isinstance(alpha, np.ndarray):
            alpha, kappa = float(alpha), float(kappa)
        return t, alpha, kappa

    @property
    def nominal(self) -> ARXModel:
        """The nominal H every schedule starts with (one shared, immutable model)."""
        return _sampler_models(self.model_set)[0]

    def changed_polynomials(self, alpha: Any, gain: Any) -> tuple[Any, Any]:
        """``(A', B')`` after the change: ``A_H + alpha (A_H' - A_H)``, ``gain B_H``.

        Parameters
        ----------
        alpha, gain : float or ndarray of shape (N, 1)
            Drawn by :meth:`draw` (a column per env for a batch).

        Returns
        -------
        tuple of ndarray
            Shapes ``(na + 1,)`` and ``(nb + 1,)``, or ``(N, na + 1)``, ``(N, nb + 1)``.
        """
        H, dA = _sampler_models(self.model_set)
        return H.A + alpha * dA, H.B * gain

    def __call__(self, rng: np.random.Generator) -> ModelSchedule:
        """Draw a schedule."""
        return self.schedule_of(*self.draw(rng))

    def schedule_of(self, t: float, alpha: float, kappa: float) -> ModelSchedule:
        """The schedule of one draw ``(time, alpha, gain)`` (:meth:`draw`'s)."""
        H = _sampler_models(self.model_set)[0]
        A, B = self.changed_polynomials(alpha, kappa)
        name = f"H(alpha={alpha:.3f}, gain={kappa:.3f})"
        return ModelSchedule(((0.0, H), (t, ARXModel(A, B, H.dt, name))))


@functools.lru_cache(maxsize=len(MODEL_SETS))
def _sampler_models(model_set: str) -> tuple[ARXModel, np.ndarray]:
    """The nominal H of ``model_set`` and ``A_H' - A_H``, built once.

    ARXModel is immutable, so one H is shared by every draw.
    """
    H, H2 = paper_models(model_set)
    dA = H2.A - H.A
    dA.setflags(write=False)
    return H, dA
