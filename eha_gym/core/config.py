"""EnvConfig: the validated, resolved arguments of an EHA env (no gymnasium here).

``EHAEnv(**kwargs)`` builds one :class:`EnvConfig` (``env.config``); the vector env,
the clairvoyant bound and the controllers read the env's settings from it rather than
from the env's private state. It holds the defaults and the validation of every
keyword, the resolved default schedule and reference, and the per-episode rules of
``reset(options=...)`` (:meth:`EnvConfig.episode_spec`).

Layering: this module imports :mod:`eha_gym.core.models`, ``references`` and ``task``
(and ``hydraulics`` lazily, for ``plant="physical"``); ``eha_gym.env`` and
``eha_gym.vector_env`` import it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from eha_gym.core.models import (
    MODEL_SETS,
    ModelSchedule,
    RandomChangeSampler,
    as_schedule,
    paper_schedule,
)
from eha_gym.core.references import Reference, make_reference
from eha_gym.core.task import (
    NOTIFICATION_LEVELS,
    REWARDS,
    RewardWeights,
    notification_size,
)

__all__ = [
    "EnvConfig",
    "MIDDLE",
    "OBS_BOUND",
    "ObservationLayout",
    "PLANTS",
    "POSITION_SCALE",
    "PhysicalSchedule",
    "UnknownKeywordError",
    "as_reward_weights",
    "check_number",
]

#: Scale of positions in the observation [m]: an observation entry of 1.0 is 0.1 m.
POSITION_SCALE = 0.1
#: Bound of the scaled observation entries (the space is Box(-OBS_BOUND, OBS_BOUND)).
OBS_BOUND = 10.0
#: Plants an env can step.
PLANTS = ("arx", "physical")
#: The most sub-steps per sample the ``substeps`` keyword accepts (the rig's).
MAX_SUBSTEPS = 10_000
#: Default ``change_time``: the middle of the episode, ``duration / 2`` (25 s of the
#: paper's 50 s, so the paper's default episode is unchanged).
MIDDLE = "middle"
_OPTION_KEYS = frozenset({"schedule", "change_time", "reference", "reference_kwargs"})


class UnknownKeywordError(TypeError):
    """An env was given a keyword argument it does not know (the message lists all)."""


@dataclass(frozen=True)
class ObservationLayout:
    """Where each quantity sits in the flat observation vector.

    Positions are divided by ``position_scale`` [m]; actions are in [-1, 1] units.
    """

    history_length: int
    preview_length: int
    position_scale: float = POSITION_SCALE
    notification_size: int = 0

    @property
    def reference(self) -> int:
        """Index of ``r(k) / position_scale``."""
        return 0

    @property
    def position(self) -> slice:
        """Measured ``y(k), y(k-1), ..., y(k-h+1)``, scaled."""
        return slice(1, 1 + self.history_length)

    @property
    def action(self) -> slice:
        """Applied actions ``a(k-1), ..., a(k-h)``."""
        h = self.history_length
        return slice(1 + h, 1 + 2 * h)

    @property
    def preview(self) -> slice:
        """Reference preview ``r(k+1), ..., r(k+p)``, scaled."""
        h = self.history_length
        return slice(1 + 2 * h, 1 + 2 * h + self.preview_length)

    @property
    def notification(self) -> slice:
        """The change notification (``notification`` keyword), after the rest."""
        start = 1 + 2 * self.history_length + self.preview_length
        return slice(start, start + self.notification_size)

    @property
    def size(self) -> int:
        """Length of the observation vector."""
        return (
            1 + 2 * self.history_length + self.preview_length + self.notification_size
        )


@dataclass(frozen=True, eq=False)
class PhysicalSchedule:
    """Parameters of the physical plant over time, and their reference ARX models.

    Attributes
    ----------
    entries : tuple of (float, HydraulicParams, float)
        Start time [s], parameters and ramp [s] of each stretch.
    models : ModelSchedule
        The reference ARX model of each entry (``info["theta"]``).
    substeps : int
        The plant's resolution (:class:`~eha_gym.core.hydraulics.HydraulicPlant`).
    """

    entries: tuple[tuple[float, Any], ...]
    models: ModelSchedule
    substeps: int = 8


def check_number(
    name: str, value: Any, *, positive: bool = False, nonneg: bool = False
) -> float:
    """``value`` as a finite float; TypeError or ValueError naming ``name`` if not.

    ``positive``: also > 0; ``nonneg``: also >= 0.
    """
    if isinstance(value, bool) or not isinstance(
        value, (int, float, np.floating, np.integer)
    ):
        raise TypeError(
            f"{name} must be a number, got {type(value).__name__} {value!r}"
        )
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if positive and v <= 0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    if nonneg and v < 0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    return v


def _check_int(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(
            f"{name} must be an integer, got {type(value).__name__} {value!r}"
        )
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value!r}")
    return int(value)


def as_reward_weights(weights: Any) -> RewardWeights:
    """``RewardWeights`` from None (the defaults), a RewardWeights or a dict of fields.

    Raises
    ------
    ValueError
        For a dict with an unknown field (the message lists the fields).
    TypeError
        For anything else.
    """
    if weights is None:
        return RewardWeights()
    if isinstance(weights, RewardWeights):
        return weights
    if isinstance(weights, Mapping):
        names = sorted(RewardWeights.__dataclass_fields__)
        unknown = set(weights) - set(names)
        if unknown:
            raise ValueError(
                f"unknown reward weight(s) {sorted(unknown)}; expected {names}"
            )
        return RewardWeights(**weights)
    raise TypeError(f"reward_weights must be RewardWeights or dict, got {weights!r}")


def _as_obs_dtype(value: Any) -> np.dtype[Any]:
    try:
        dtype = np.dtype(value)
    except TypeError as e:
        raise ValueError(
            f"observation_dtype must be float32 or float64, got {value!r}"
        ) from e
    if dtype not in (np.dtype(np.float32), np.dtype(np.float64)):
        raise ValueError(f"observation_dtype must be float32 or float64, got {value!r}")
    return dtype


def _probe(schedule: Any) -> ModelSchedule:
    """A ModelSchedule of the spec (a sampler draws once, from a fixed seed)."""
    if isinstance(schedule, PhysicalSchedule):
        return schedule.models
    if isinstance(schedule, ModelSchedule):
        return schedule
    return _drawn(schedule, np.random.default_rng(0))


def _drawn(sampler: Callable[..., Any], rng: np.random.Generator) -> ModelSchedule:
    drawn = sampler(rng)
    if not isinstance(drawn, ModelSchedule):
        raise TypeError(
            f"a schedule callable must return a ModelSchedule, got {drawn!r}"
        )
    return drawn


@dataclass(frozen=True, eq=False)
class EnvConfig:
    """The arguments of an EHA env, validated, with what they resolve to.

    The fields up to ``observation_dtype`` are the env's keyword arguments (see
    :class:`eha_gym.env.EHAEnv` for their meaning); ``reward_weights`` becomes a
    :class:`~eha_gym.core.task.RewardWeights` and ``observation_dtype`` a
    ``numpy.dtype``. The fields after it are resolved here.

    ``change_time`` defaults to :data:`MIDDLE`, the middle of the episode
    (``duration / 2``: 25 s of the paper's 50 s), so ``duration=10.0`` alone gives a
    change at 5 s. ``None`` means no change; a number [s] must lie inside the episode.

    Attributes
    ----------
    dt : float
        Sampling time of the plant [s].
    max_steps : int
        Steps per episode, ``round(duration / dt)``.
    default_schedule : ModelSchedule, PhysicalSchedule or callable
        The schedule of every episode (a callable ``rng -> ModelSchedule`` is drawn
        per episode).
    default_reference : Reference
        The reference of every episode.
    orders : (int, int)
        ``(na, nb)`` of the default schedule (of one draw, for a sampler).
    """

    model_set: str = "sign-consistent"
    schedule: Any = None
    change_time: float | str | None = MIDDLE
    reference: Any = "square"
    reference_kwargs: dict[str, Any] | None = None
    measurement_noise_std: float = 0.0
    u_max: float = 10.0
    history_length: int = 4
    preview_length: int = 0
    reward_weights: Any = None
    position_limit: float = 0.3
    duration: float = 50.0
    plant: str = "arx"
    observation_dtype: Any = np.float64
    substeps: int | None = None
    notification: str = "none"
    reward: str = "scaled"
    dt: float = field(init=False)
    max_steps: int = field(init=False)
    default_schedule: Any = field(init=False, repr=False)
    default_reference: Reference = field(init=False, repr=False)
    orders: tuple[int, int] = field(init=False)

    @classmethod
    def keywords(cls) -> tuple[str, ...]:
        """The keyword arguments an env accepts (besides ``render_mode``)."""
        return tuple(f.name for f in fields(cls) if f.init)

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> EnvConfig:
        """Build from an env's keyword arguments.

        Raises
        ------
        UnknownKeywordError
            (a TypeError) naming the unknown keyword(s) and listing the allowed ones.
        """
        unknown = sorted(set(kwargs) - set(cls.keywords()))
        if unknown:
            names = ", ".join(repr(k) for k in unknown)
            what = (
                "an unexpected keyword argument"
                if len(unknown) == 1
                else ("unexpected keyword arguments")
            )
            raise UnknownKeywordError(
                f"the EHA env got {what} {names}; allowed: "
                f"{', '.join(('render_mode',) + cls.keywords())}"
            )
        return cls(**kwargs)

    def __post_init__(self) -> None:
        self._check_scalars()
        put = object.__setattr__
        put(self, "reward_weights", as_reward_weights(self.reward_weights))
        put(self, "observation_dtype", _as_obs_dtype(self.observation_dtype))
        schedule = self.resolve_schedule(self.schedule, self.change_time)
        probe = _probe(schedule)
        put(self, "dt", probe.dt)
        put(self, "max_steps", int(round(self.duration / self.dt)))
        if self.max_steps < 1:
            raise ValueError(
                f"duration {self.duration} s is shorter than one sample of {self.dt} s"
            )
        self.check_schedule(probe)
        put(self, "orders", (probe.na, probe.nb))
        put(self, "default_schedule", schedule)
        put(
            self,
            "default_reference",
            self.resolve_reference(self.reference, self.reference_kwargs),
        )

    def _check_substeps(self) -> int | None:
        """The rig's sub-steps per sample (None: the default), or ValueError."""
        n = self.substeps
        if n is None:
            return None
        if self.plant != "physical":
            raise ValueError(
                f"substeps={n!r} applies only to plant='physical' (EHA-Physical-v1)"
            )
        if (
            isinstance(n, bool)
            or not isinstance(n, (int, np.integer))
            or not (1 <= n <= MAX_SUBSTEPS)
        ):
            raise ValueError(
                f"substeps must be an integer from 1 to {MAX_SUBSTEPS} (ROS2 "
                f"sub-steps per sample, each error-controlled; default 8, 400 a "
                f"reference), got {n!r}"
            )
        return int(n)

    def _check_scalars(self) -> None:
        if self.model_set not in MODEL_SETS:
            raise ValueError(
                f"unknown model_set {self.model_set!r}; expected one of {MODEL_SETS}"
            )
        if self.plant not in PLANTS:
            raise ValueError(f"unknown plant {self.plant!r}; expected one of {PLANTS}")
        if self.reward not in REWARDS:
            raise ValueError(
                f"unknown reward {self.reward!r}; expected one of {REWARDS}"
            )
        if self.notification not in NOTIFICATION_LEVELS:
            raise ValueError(
                f"unknown notification {self.notification!r}; "
                f"expected one of {NOTIFICATION_LEVELS}"
            )
        put = object.__setattr__
        put(self, "substeps", self._check_substeps())
        std = check_number(
            "measurement_noise_std", self.measurement_noise_std, nonneg=True
        )
        put(self, "measurement_noise_std", std)
        # Upper bounds keep every product of the step finite (u_max * a, limit * 10).
        for name, top, text in (("u_max", 1e6, "1e6 V"),
                                ("position_limit", 1e100, "1e100 m")):  # fmt: skip
            value = getattr(self, name)
            v = check_number(name, value, positive=True)
            if v > top:
                raise ValueError(f"{name} must be at most {text}, got {value!r}")
            put(self, name, v)
        put(self, "duration", check_number("duration", self.duration, positive=True))
        put(
            self, "history_length", _check_int("history_length", self.history_length, 1)
        )
        put(
            self, "preview_length", _check_int("preview_length", self.preview_length, 0)
        )

    @property
    def observation_layout(self) -> ObservationLayout:
        """Where each quantity sits in the observation."""
        extra = notification_size(self.notification, *self.orders)
        return ObservationLayout(
            self.history_length, self.preview_length, notification_size=extra
        )

    # ------------------------------------------------------------------ schedules
    def _change_time(self, change_time: Any) -> float | None:
        if change_time is None:
            return None
        t = self.duration / 2 if change_time == MIDDLE else change_time
        t = check_number("change_time", t)
        if not 0.0 < t < self.duration:
            raise ValueError(
                f"change time {t} s lies outside the episode (0, {self.duration}) s"
            )
        return t

    def resolve_schedule(self, schedule: Any, change_time: Any) -> Any:
        """The schedule spec of ``schedule`` and ``change_time`` (constructor rules).

        Returns a ModelSchedule, a :class:`PhysicalSchedule` (``plant="physical"``)
        or a callable ``rng -> ModelSchedule``.
        """
        if schedule is not None and change_time not in (None, MIDDLE):
            raise ValueError("give either schedule or change_time, not both")
        if self.plant == "physical":
            from eha_gym.core.hydraulics import DEFAULT_SUBSTEPS, env_schedule

            entries, models = env_schedule(schedule, self._change_time(change_time))
            n = DEFAULT_SUBSTEPS if self.substeps is None else self.substeps
            return PhysicalSchedule(tuple(entries), models, n)
        if schedule is None:
            return paper_schedule(self.model_set, self._change_time(change_time))
        if isinstance(schedule, str):
            if schedule == "random":
                return RandomChangeSampler(self.model_set)
            raise ValueError(
                f"unknown schedule {schedule!r}; expected 'random', a ModelSchedule, "
                "(time, ARXModel) pairs or a callable rng -> ModelSchedule"
            )
        if callable(schedule) and not isinstance(schedule, ModelSchedule):
            return schedule
        return as_schedule(schedule)

    def check_schedule(self, schedule: ModelSchedule) -> None:
        """Raise ValueError unless ``schedule`` has the env's dt, changes inside it."""
        if schedule.dt != self.dt:
            raise ValueError(
                f"schedule dt {schedule.dt} differs from the env's dt {self.dt}"
            )
        end = self.max_steps * self.dt
        for t in schedule.change_times:
            if not 0.0 < t < end:
                raise ValueError(
                    f"change time {t} s lies outside the episode (0, {end}) s"
                )

    def draw_schedule(self, spec: Any, rng: np.random.Generator) -> ModelSchedule:
        """An episode's models: ``spec`` itself, or drawn from ``rng``; checked."""
        if isinstance(spec, (ModelSchedule, PhysicalSchedule)):
            schedule = _probe(spec)
        else:
            schedule = _drawn(spec, rng)
        self.check_schedule(schedule)
        return schedule

    @staticmethod
    def resolve_reference(reference: Any, kwargs: dict[str, Any] | None) -> Reference:
        """The Reference of ``reference`` and ``reference_kwargs`` (make_reference)."""
        if kwargs is not None and not isinstance(kwargs, dict):
            raise TypeError(f"reference_kwargs must be a dict, got {kwargs!r}")
        try:
            return make_reference(reference, **(kwargs or {}))
        except ValueError as e:
            if isinstance(reference, str):
                raise
            raise ValueError(f"reference {reference!r}: {e}") from e

    def episode_spec(
        self, options: dict[str, Any] | None = None
    ) -> tuple[Any, Reference]:
        """The schedule spec and the reference of an episode reset with ``options``.

        ``schedule`` and ``change_time`` replace the constructor's for one episode
        (``schedule`` alone: its own changes; ``change_time`` alone: the paper's
        models changing then), as do ``reference`` and ``reference_kwargs``; an
        unknown key or a bad value raises ValueError.
        """
        schedule: Any = self.default_schedule
        reference = self.default_reference
        if not options:
            return schedule, reference
        if not isinstance(options, dict):
            raise TypeError(f"options must be a dict, got {options!r}")
        unknown = set(options) - _OPTION_KEYS
        if unknown:
            raise ValueError(
                f"unknown reset option(s) {sorted(unknown)}; "
                f"expected {sorted(_OPTION_KEYS)}"
            )
        if "schedule" in options or "change_time" in options:
            schedule = self.resolve_schedule(
                options.get("schedule"), options.get("change_time", MIDDLE)
            )
        if "reference" in options or "reference_kwargs" in options:
            reference = self.resolve_reference(
                options.get("reference", "square"), options.get("reference_kwargs")
            )
        return schedule, reference
