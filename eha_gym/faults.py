"""Sensor and valve faults as Gymnasium wrappers, composable over any eha_gym env.

Each fault is a :class:`gymnasium.Wrapper` that leaves the plant, the reward and the
episode's randomness alone and changes only what the fault changes:

- measurement faults (:class:`SensorDropout`, :class:`StuckSensor`,
  :class:`SensorSpikes`, :class:`MeasurementOffset`) replace the measured position
  ``y_m(k)`` by a faulty reading. The wrapper keeps its own history of readings, so
  the whole position block of the observation (``y_m(k), ..., y_m(k-h+1)``) shows the
  faulty readings, and ``info["measured_position"]`` is the faulty reading of sample
  ``k`` (the one the observation shows in its first position entry, up to the
  observation's clip at +-1 m). The fault-free reading is kept in
  ``info["clean_measured_position"]``. The reward is unchanged: it is computed on the
  true position, which a sensor fault does not move.
- valve faults (:class:`ValveDeadZone`, :class:`ValveLimit`) transform the action
  *before* :meth:`EHAEnv.step <eha_gym.env.EHAEnv.step>`, so the plant really
  receives the faulty command. Because the env records the command it receives, its
  observation's action history, ``info["valve_voltage"]`` and the action terms of the
  reward already show the *applied* voltage; nothing has to be overwritten. The
  command the agent asked for is kept in ``info["commanded_voltage"]``.

Random faults (dropout with a probability, spikes) draw from a generator of their
own, seeded by ``reset(seed=...)`` (a child of the seed, independent of the env's
generators, so a faulty and a clean env with the same seed see the same reference,
schedule and noise). Without a seed the generator is drawn once from the env's
``np_random``.

:data:`FAULTS` holds a documented default instance of each fault; use
:func:`make_faulty_env` to build ``gym.make(env_id)`` with one or several of them.

Examples
--------
>>> import numpy as np
>>> import gymnasium as gym
>>> env = StuckSensor(gym.make("EHA-v0"), time=0.5)
>>> obs, info = env.reset(seed=0)
>>> for _ in range(20):
...     obs, r, term, trunc, info = env.step(np.array([0.1], np.float32))
>>> info["time"], info["measured_position"] == env.frozen_value < info["position"]
(1.0, True)
>>> bool(obs[1] * 0.1 == info["measured_position"])
True
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from eha_gym.core.config import check_number
from eha_gym.core.task import sample_index

__all__ = [
    "FAULTS",
    "MeasurementFault",
    "MeasurementOffset",
    "SensorDropout",
    "SensorSpikes",
    "StuckSensor",
    "ValveDeadZone",
    "ValveLimit",
    "make_faulty_env",
]

#: Spawn key that separates the faults' generators from the env's (see reset()).
_FAULT_STREAM = 0xFA17


def _probability(name: str, value: Any) -> float:
    p = check_number(name, value)
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"{name} must be in [0, 1], got {value!r}")
    return p


def _windows(value: Any) -> tuple[tuple[float, float], ...] | None:
    if value is None:
        return None
    try:
        pairs = [(float(a), float(b)) for a, b in value]
    except (TypeError, ValueError) as e:
        raise ValueError(
            f"windows must be a sequence of (start, end) times [s], got {value!r}"
        ) from e
    for a, b in pairs:
        if not (math.isfinite(a) and math.isfinite(b) and a < b):
            raise ValueError(
                f"each window must be (start, end) with start < end, got {(a, b)!r}"
            )
    return tuple(pairs)


class _FaultBase(gym.Wrapper[np.ndarray, np.ndarray, np.ndarray, np.ndarray]):
    """Common machinery: the fault's own seeded generator and the sample counter."""

    def __init__(self, env: gym.Env[np.ndarray, np.ndarray]) -> None:
        super().__init__(env)
        base: Any = env.unwrapped
        for attr in ("observation_layout", "dt", "u_max"):
            if not hasattr(base, attr):
                raise TypeError(
                    f"{type(self).__name__} wraps eha_gym envs; {base!r} has no "
                    f"{attr!r}"
                )
        self._layout = base.observation_layout
        self._dt = float(base.dt)
        self._u_max = float(base.u_max)
        self._fault_rng: np.random.Generator | None = None
        self._k = -1

    @property
    def fault_rng(self) -> np.random.Generator:
        """The fault's generator (seeded by ``reset(seed=...)``)."""
        if self._fault_rng is None:
            raise gym.error.ResetNeeded("call reset() before using the fault")
        return self._fault_rng

    def _seed_fault(self, seed: int | None) -> None:
        if seed is not None:
            ss = np.random.SeedSequence(int(seed), spawn_key=(_FAULT_STREAM,))
            self._fault_rng = np.random.default_rng(ss)
        elif self._fault_rng is None:
            entropy = int(self.env.unwrapped.np_random.integers(0, 2**63 - 1))
            self._fault_rng = np.random.default_rng(
                np.random.SeedSequence(entropy, spawn_key=(_FAULT_STREAM,))
            )

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset the env and the fault (its generator, its sample counter)."""
        obs, info = self.env.reset(seed=seed, options=options)
        self._seed_fault(seed)
        self._k = 0
        return self._first_sample(obs, info)

    def _first_sample(
        self, obs: np.ndarray, info: dict[str, Any]
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """What reset returns for the env's first sample (unchanged by default)."""
        return obs, info

    def _set_time(self, time: float) -> None:
        """The fault's time [s] and its first sample ``k0`` (``sample_index``)."""
        self.time = check_number("time", time, nonneg=True)
        self.k0 = sample_index(self.time, self._dt)


class MeasurementFault(_FaultBase):
    r"""Base class of the sensor faults: replaces the measured position.

    Subclasses implement :meth:`reading`, which maps the fault-free reading of
    sample ``k`` to the faulty one; the wrapper writes the history of faulty
    readings into the observation (see the module docstring and Notes).

    Parameters
    ----------
    env : gymnasium.Env
        An eha_gym env (wrapped or not).

    Notes
    -----
    With ``s`` the position scale (0.1 m) and ``y_f(k)`` the faulty reading,

    .. math:: o_{1+i}(k) = \mathrm{clip}(y_f(k - i) / s, -10, 10),\quad i = 0..h-1.

    Entries before the episode are the env's own (the plant at rest).
    """

    def __init__(self, env: gym.Env[np.ndarray, np.ndarray]) -> None:
        super().__init__(env)
        space: Any = self.observation_space
        self._bound = float(np.max(space.high))
        self._hist: list[float] = []
        self._last = 0.0
        #: The fault's own ``info`` entries of the current sample (set by ``reading``).
        self._entries: dict[str, Any] = {}

    def reading(self, k: int, clean: float) -> float:
        """The faulty reading of sample ``k`` [m] from the fault-free one ``clean``."""
        raise NotImplementedError

    def _start_episode(self) -> None:
        """Reset the fault's per-episode state (called by reset before sample 0)."""

    def _deliver(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        clean = float(info["measured_position"])
        y = float(self.reading(self._k, clean))
        self._last = y
        s = self._layout.position_scale
        v = min(max(y / s, -self._bound), self._bound)
        hist = self._hist
        hist.insert(0, v)
        hist.pop()
        out = np.array(obs, copy=True)
        out[self._layout.position] = hist
        info["clean_measured_position"] = clean
        info["measured_position"] = y
        info.update(self._entries)
        return out

    def _first_sample(
        self, obs: np.ndarray, info: dict[str, Any]
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Sample 0 goes through the fault too."""
        # Entries before the episode are the env's (the plant at rest before k = 0).
        self._hist = [float(v) for v in obs[self._layout.position]]
        self._start_episode()
        return self._deliver(obs, info), info

    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Step the env and replace its measurement by the faulty reading."""
        if self._k < 0:
            raise gym.error.ResetNeeded("call reset() before step()")
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._k += 1
        return self._deliver(obs, info), reward, terminated, truncated, info


class SensorDropout(MeasurementFault):
    """Sensor dropout: a dropped sample repeats the last delivered reading.

    Parameters
    ----------
    env : gymnasium.Env
        An eha_gym env.
    windows : sequence of (float, float), optional
        Time windows ``[start, end)`` [s] in which samples may drop out. None: the
        whole episode.
    probability : float
        Per-sample probability of a dropout inside a window (1: every sample of the
        window drops out). Drawn from the fault's generator, seeded by
        ``reset(seed=...)``.

    Notes
    -----
    ``y_f(k) = y_f(k-1)`` if sample ``k`` drops out, else ``y_m(k)``. Sample 0 never
    drops out (there is no earlier reading). ``info["dropout"]`` says whether the
    current sample dropped out.
    """

    def __init__(
        self,
        env: gym.Env[np.ndarray, np.ndarray],
        windows: Sequence[tuple[float, float]] | None = ((25.0, 35.0),),
        probability: float = 0.2,
    ) -> None:
        super().__init__(env)
        self.windows = _windows(windows)
        self.probability = _probability("probability", probability)

    def _in_window(self, t: float) -> bool:
        if self.windows is None:
            return True
        return any(a - 1e-9 <= t < b - 1e-9 for a, b in self.windows)

    def reading(self, k: int, clean: float) -> float:
        """``y_f(k-1)`` for a dropped sample, else ``clean``."""
        self._entries = {"dropout": False}
        if k == 0:
            return clean
        # One draw per sample, inside or outside the windows, so the dropout pattern
        # of a window does not depend on the windows before it.
        u = float(self.fault_rng.random())
        dropped = self._in_window(k * self._dt) and u < self.probability
        self._entries = {"dropout": dropped}
        return self._last if dropped else clean


class StuckSensor(MeasurementFault):
    """A stuck sensor: from time ``time`` on, the reading freezes.

    Parameters
    ----------
    env : gymnasium.Env
        An eha_gym env.
    time : float
        Time [s] of the fault: with ``k0 = ceil(time / dt)``, every sample
        ``k >= k0`` reads ``y_m(k0)`` (the reading of sample ``k0`` is held).

    Attributes
    ----------
    frozen_value : float or None
        The held reading [m] (None before the fault).
    """

    def __init__(
        self, env: gym.Env[np.ndarray, np.ndarray], time: float = 30.0
    ) -> None:
        super().__init__(env)
        self._set_time(time)
        self.frozen_value: float | None = None

    def _start_episode(self) -> None:
        self.frozen_value = None

    def reading(self, k: int, clean: float) -> float:
        """``y_m(k0)`` for ``k >= k0``, else ``clean``."""
        if k < self.k0:
            return clean
        if self.frozen_value is None:
            self.frozen_value = clean
        return self.frozen_value


class SensorSpikes(MeasurementFault):
    """Rare, large outliers of the reading.

    Parameters
    ----------
    env : gymnasium.Env
        An eha_gym env.
    probability : float
        Per-sample probability of a spike (from the fault's seeded generator).
    amplitude : float
        Size of a spike [m]; its sign is drawn (+ or - with probability 1/2).
    times : sequence of float, optional
        Also spike (with a positive sign) at exactly these times [s] (sample
        ``round(t / dt)``), e.g. to inject one outlier at a known sample.

    Notes
    -----
    ``y_f(k) = y_m(k) + s_k amplitude`` on a spike, ``s_k = +-1``; the next sample
    is clean again. Sample 0 never spikes. ``info["spike"]`` is the spike added [m].
    """

    def __init__(
        self,
        env: gym.Env[np.ndarray, np.ndarray],
        probability: float = 0.01,
        amplitude: float = 0.01,
        times: Sequence[float] = (),
    ) -> None:
        super().__init__(env)
        self.probability = _probability("probability", probability)
        self.amplitude = check_number("amplitude", amplitude, nonneg=True)
        self.spike_samples = frozenset(
            int(round(check_number("times", t, nonneg=True) / self._dt)) for t in times
        )

    def reading(self, k: int, clean: float) -> float:
        """``clean`` plus a spike on the samples that spike."""
        spike = 0.0
        if k > 0:
            u, sign = self.fault_rng.random(2)
            if k in self.spike_samples:
                spike = self.amplitude
            elif u < self.probability:
                spike = self.amplitude if sign < 0.5 else -self.amplitude
        self._entries = {"spike": spike}
        return clean + spike


class MeasurementOffset(MeasurementFault):
    """A sudden sensor bias: from time ``time`` on, the reading is off by ``offset``.

    Parameters
    ----------
    env : gymnasium.Env
        An eha_gym env.
    offset : float
        The bias [m] (default +2 mm).
    time : float
        Time of the fault [s]: samples ``k dt >= time`` read ``y_m(k) + offset``.
    """

    def __init__(
        self,
        env: gym.Env[np.ndarray, np.ndarray],
        offset: float = 0.002,
        time: float = 30.0,
    ) -> None:
        super().__init__(env)
        self.offset = check_number("offset", offset)
        self._set_time(time)

    def reading(self, k: int, clean: float) -> float:
        """``clean + offset`` for ``k >= k0``."""
        return clean + self.offset if k >= self.k0 else clean


class _ValveFault(_FaultBase):
    """Base of the valve faults: maps the action before the env applies it."""

    def transform(self, a: float) -> tuple[float, bool]:
        """The applied action for ``a`` (in [-1, 1]) and whether the fault acted."""
        raise NotImplementedError

    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Apply the faulty command; the env records it as the applied action."""
        arr = np.asarray(action)
        if arr.shape != (1,) or arr.dtype.kind not in "fiu":
            # Let the env raise its own error for a malformed action.
            return self.env.step(action)
        a_cmd = float(arr[0])
        if not math.isfinite(a_cmd):
            return self.env.step(action)
        a, changed = self.transform(min(max(a_cmd, -1.0), 1.0))
        # float64: the applied command is exactly a * u_max, not its float32 rounding.
        obs, reward, terminated, truncated, info = self.env.step(
            np.array([a], dtype=np.float64) if changed else action
        )
        self._k += 1
        info["commanded_voltage"] = a_cmd * self._u_max
        info["valve_fault_active"] = changed
        return obs, reward, terminated, truncated, info


class ValveDeadZone(_ValveFault):
    """A valve dead zone: commands below ``threshold`` volts give no flow.

    Parameters
    ----------
    env : gymnasium.Env
        An eha_gym env.
    threshold : float
        Dead-zone half-width [V] (default 0.3 V): ``|u| < threshold`` applies 0 V.

    Notes
    -----
    ``u_applied = 0`` if ``|sat(u)| < threshold`` else ``sat(u)`` (what the env
    records: see the module docstring).
    """

    def __init__(
        self, env: gym.Env[np.ndarray, np.ndarray], threshold: float = 0.3
    ) -> None:
        super().__init__(env)
        self.threshold = check_number("threshold", threshold, nonneg=True)
        self._a_threshold = self.threshold / self._u_max

    def transform(self, a: float) -> tuple[float, bool]:
        """0 inside the dead zone."""
        if abs(a) < self._a_threshold and a != 0.0:
            return 0.0, True
        return a, False


class ValveLimit(_ValveFault):
    """A reduced valve limit: the valve saturates at ``limit`` < ``u_max`` volts.

    Parameters
    ----------
    env : gymnasium.Env
        An eha_gym env.
    limit : float
        The reduced saturation voltage [V] (default 3 V), ``0 < limit <= u_max``.

    Notes
    -----
    The action is clipped at ``+-limit / u_max`` before the env steps;
    ``info["saturated"]`` is True when it was (or when the env clipped it).
    """

    def __init__(
        self, env: gym.Env[np.ndarray, np.ndarray], limit: float = 3.0
    ) -> None:
        super().__init__(env)
        u_max = self._u_max
        self.limit = check_number("limit", limit)
        if not 0.0 < self.limit <= u_max:
            raise ValueError(f"limit must be in (0, u_max={u_max:g}] V, got {limit!r}")
        self._a_limit = self.limit / u_max

    def transform(self, a: float) -> tuple[float, bool]:
        """Clip at the reduced limit."""
        lim = self._a_limit
        if a > lim:
            return lim, True
        if a < -lim:
            return -lim, True
        return a, False

    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Apply the clipped command and flag the saturation."""
        obs, reward, terminated, truncated, info = super().step(action)
        info["saturated"] = bool(info["saturated"] or info.get("valve_fault_active"))
        return obs, reward, terminated, truncated, info


#: Default instance of each fault, ``name -> env -> wrapped env``:
#:
#: - ``"dropout"``: 20 % of the samples between 25 s and 35 s drop out (the paper's
#:   change falls in the window).
#: - ``"stuck"``: the sensor freezes from 30 s.
#: - ``"spikes"``: 1 % of the samples carry a +-10 mm outlier.
#: - ``"offset"``: a +2 mm bias from 30 s.
#: - ``"dead_zone"``: a 0.3 V valve dead zone.
#: - ``"valve_limit"``: the valve saturates at 3 V instead of 10 V.
FAULTS: dict[str, Callable[[gym.Env[Any, Any]], gym.Env[Any, Any]]] = {
    "dropout": lambda env: SensorDropout(env, windows=((25.0, 35.0),), probability=0.2),
    "stuck": lambda env: StuckSensor(env, time=30.0),
    "spikes": lambda env: SensorSpikes(env, probability=0.01, amplitude=0.01),
    "offset": lambda env: MeasurementOffset(env, offset=0.002, time=30.0),
    "dead_zone": lambda env: ValveDeadZone(env, threshold=0.3),
    "valve_limit": lambda env: ValveLimit(env, limit=3.0),
}


def make_faulty_env(
    env_id: str, fault: str | Sequence[str], **env_kwargs: Any
) -> gym.Env[Any, Any]:
    """``gym.make(env_id, **env_kwargs)`` wrapped in one or several default faults.

    Parameters
    ----------
    env_id : str
        A registered eha_gym id, e.g. ``"EHA-v0"``.
    fault : str or sequence of str
        A name in :data:`FAULTS`, or several (applied in order, the first innermost).
    **env_kwargs
        Passed to :func:`gymnasium.make`.

    Returns
    -------
    gymnasium.Env
        The wrapped env.

    Raises
    ------
    ValueError
        For an unknown fault name (the message lists :data:`FAULTS`).

    Examples
    --------
    >>> env = make_faulty_env("EHA-v0", ["offset", "valve_limit"])
    >>> type(env).__name__, type(env.env).__name__
    ('ValveLimit', 'MeasurementOffset')
    """
    names = [fault] if isinstance(fault, str) else list(fault)
    for name in names:
        if name not in FAULTS:
            raise ValueError(
                f"unknown fault {name!r}; expected one of {sorted(FAULTS)}"
            )
    env = gym.make(env_id, **env_kwargs)
    for name in names:
        env = FAULTS[name](env)
    return env
