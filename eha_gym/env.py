"""EHAEnv: the position loop of an electro-hydraulic actuator as a Gymnasium env."""

from __future__ import annotations

import functools
import math
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from eha_gym.core.config import (
    OBS_BOUND,
    PLANTS,
    POSITION_SCALE,
    EnvConfig,
    ObservationLayout,
    PhysicalSchedule,
)
from eha_gym.core.dynamics import ARXPlant
from eha_gym.core.models import ARXModel, ModelSchedule
from eha_gym.core.references import REFERENCES, ArrayReference
from eha_gym.core.task import (
    RewardWeights,
    cost_position,
    entry_at,
    notification_table,
    scaled_reward,
    stage_cost,
    termination_cost,
)

__all__ = [
    "EHAEnv",
    "OBS_BOUND",
    "ObservationLayout",
    "PLANTS",
    "POSITION_SCALE",
    "RewardWeights",
    "env_spaces",
]

_INV_SCALE = 1.0 / POSITION_SCALE
_INF = math.inf
#: Reference classes whose non-random instances draw nothing from their rng.
_DETERMINISTIC = (*REFERENCES.values(), ArrayReference)
#: Passed to ``draw_schedule`` for a fixed spec, which draws nothing from it.
_UNUSED_RNG = np.random.default_rng(0)
#: The child seeds of an episode are drawn from [0, _SEED_END).
_SEED_END = 2**63 - 1


def _theta_templates(schedule: ModelSchedule, n: int) -> list[np.ndarray]:
    """For samples 0..n-1, the read-only ``info["theta"]`` of the model in force.

    Built by list repetition per schedule entry (no per-sample Python loop).
    """
    na = schedule.na
    thetas = []
    for m in schedule.models:
        th = np.zeros(na + schedule.nb)
        th[: m.na] = m.A[1:]
        th[na : na + m.nb] = m.B[1:]
        th.flags.writeable = False  # copied into every info dict
        thetas.append(th)
    starts = [min(max(c, 0), n) for c in schedule.change_samples()]
    bounds = [0, *starts, n]
    out: list[np.ndarray] = []
    for i, th in enumerate(thetas):
        out += [th] * max(bounds[i + 1] - len(out), 0)
    return out


class _ShiftedIndex:
    """``index[k]`` is ``base + k``: the observation index of step k, computed."""

    def __init__(self, base: np.ndarray) -> None:
        self.base = base

    def __getitem__(self, k: int) -> np.ndarray:
        return self.base + k


def _stream_layout(n: int, history: int, preview: int) -> tuple[int, int, int]:
    """Offsets of the positions and the actions in the env's stream buffer, and size.

    See :func:`_observation_index` for the layout.
    """
    y_at = n + preview
    a_at = y_at + n + history - 1
    return y_at, a_at, a_at + n + history - 1


@functools.lru_cache(maxsize=32)
def _observation_index(n: int, history: int, preview: int) -> Any:
    """Where step k's observation entries sit in the env's stream buffer.

    The buffer holds, for an episode of ``n`` samples, the scaled references
    ``r(0..n+p-1)``, then the measured positions ``y(-(h-1)..n-1)``, then the actions
    ``a(-h..n-2)``; see :meth:`EHAEnv.reset`. Every entry of step k's observation is
    at ``base + k``, so the rows are precomputed (one fancy-indexed read per step)
    and shared by every env of the same layout; past 50,000 samples they are computed
    per step instead, to bound the memory.
    """
    h, p = history, preview
    y_at, a_at, _ = _stream_layout(n, h, p)
    base = np.array(
        [0]
        + [y_at + h - 1 - j for j in range(h)]
        + [a_at + h - 1 - j for j in range(h)]
        + [1 + i for i in range(p)],
        dtype=np.intp,
    )
    if n > 50_000:
        return _ShiftedIndex(base)
    rows = base + np.arange(n, dtype=np.intp)[:, None]
    rows.flags.writeable = False
    return tuple(rows)


def env_spaces(config: EnvConfig) -> tuple[spaces.Box, spaces.Box]:
    """The action and observation spaces of an env of ``config`` (one env's).

    ``Box(-1, 1, (1,), float32)`` and ``Box(-OBS_BOUND, OBS_BOUND, (D,), dtype)`` with
    ``D = config.observation_layout.size`` and ``dtype = config.observation_dtype``.
    """
    action = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
    observation = spaces.Box(
        -OBS_BOUND,
        OBS_BOUND,
        shape=(config.observation_layout.size,),
        dtype=config.observation_dtype,
    )
    return action, observation


def _setting(name: str, doc: str) -> Any:
    """A read-only property of the env: its ``config.<name>`` (typed where used)."""
    return property(lambda self: getattr(self._config, name), doc=doc)


class EHAEnv(gym.Env[np.ndarray, np.ndarray]):
    """Position control of an electro-hydraulic actuator whose dynamics change.

    The agent sets the valve command ``a`` in [-1, 1] (``u = a u_max`` volts) every
    ``Ts = 0.05`` s and must make the rod follow a reference. The plant is the
    paper's third-order ARX model, H until the change and H' after it
    (``plant="arx"``), or the nonlinear rig of :mod:`eha_gym.core.hydraulics`
    (``plant="physical"``, ``EHA-Physical-v1``). The observation holds the
    reference, the measured and commanded histories, an optional preview and an
    optional change notification (``env.observation_layout``); ``info["cost"]``
    is the task's cost of the step (:mod:`eha_gym.core.task`). An unknown keyword
    raises :class:`~eha_gym.core.config.UnknownKeywordError`; the validated
    arguments are ``env.config`` (an :class:`~eha_gym.core.config.EnvConfig`).

    The spaces, the reward, the episode end, every keyword and the version history
    are on the env pages of the documentation (``docs/site/envs/eha-v0.md``,
    ``eha-random-v0.md``, ``eha-physical-v1.md``).

    Examples
    --------
    >>> import gymnasium as gym
    >>> import eha_gym
    >>> env = gym.make("EHA-v0")
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, info["time"], float(info["theta"][2])
    ((9,), 0.0, -0.08952)
    >>> obs, reward, terminated, truncated, info = env.step(np.array([0.1], np.float32))
    >>> round(info["valve_voltage"], 6), terminated, truncated
    (1.0, False, False)
    """

    #: One step is 0.05 s: 20 frames per second is real time.
    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 20}

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, "
                f"got {render_mode!r}"
            )
        self.render_mode = render_mode
        self._config = config = EnvConfig.from_kwargs(**kwargs)
        self._layout = config.observation_layout
        self.action_space, self.observation_space = env_spaces(config)
        # Read in the hot loop: plain attributes rather than config lookups.
        self._u_max = config.u_max
        self._dt = config.dt
        self._limit = config.position_limit
        self._w = config.reward_weights
        self._scaled = config.reward == "scaled"
        self._max_steps = config.max_steps
        self._fig: Any = None
        self._k = -1
        self._done: str | None = None
        self._live = False  # between a reset and the end of its episode
        self._plant: Any = None
        self._plant_spec: Any = None  # the PhysicalSchedule self._plant was built of
        self._measure: Any = None  # the plant's sensor model, if it has one
        self._failure = "non_finite"  # the termination reason of a failed plant step
        self._thetas_of: Any = None
        # The last fixed schedule spec drawn (and checked) and its ModelSchedule.
        self._fixed_spec: Any = None
        self._fixed_schedule: Any = None
        self._notice: np.ndarray | None = None  # notification entries per sample
        self._init_streams()

    def _init_streams(self) -> None:
        # The streams the observations are read from (see _observation_index).
        n = self._max_steps + 1
        h, p = self._layout.history_length, self._layout.preview_length
        self._y_at, self._a_at, size = _stream_layout(n, h, p)
        self._obs_buf = np.zeros(size, dtype=self._config.observation_dtype)
        self._obs_index = _observation_index(n, h, p)
        self._y_write = self._y_at + h - 1  # y(k) goes to _y_write + k
        # (reference, reference_array, its list, scaled copy) of a deterministic one.
        self._ref_cache: tuple[Any, np.ndarray, list[float], np.ndarray] | None = None
        self._zeros: list[float] = []  # the noise stream of a noise-free ARX plant
        self._a_write = self._a_at + h - 1  # a(k) goes to _a_write + k + 1

    # ------------------------------------------------------------------ settings
    @property
    def config(self) -> EnvConfig:
        """The validated arguments, their defaults and what they resolve to."""
        return self._config

    dt: float = _setting("dt", "Sampling time [s].")
    max_steps: int = _setting("max_steps", "Steps per episode (``duration / dt``).")
    u_max: float = _setting("u_max", "Valve voltage at ``|a| = 1`` [V].")
    position_limit: float = _setting(
        "position_limit", "Safety bound of the true position [m]."
    )
    measurement_noise_std: float = _setting(
        "measurement_noise_std", "Std of the sensor noise [m]."
    )
    reward_weights: RewardWeights = _setting(
        "reward_weights", "Weights of the per-step cost."
    )
    model_set: str = _setting("model_set", "Reading of the paper's models.")
    plant: str = _setting("plant", '``"arx"`` or ``"physical"``.')
    observation_layout: ObservationLayout = _setting(
        "observation_layout", "Where each quantity sits in the observation."
    )

    def episode_spec(self, options: dict[str, Any] | None = None) -> tuple[Any, Any]:
        """The schedule spec and reference of an episode: ``config.episode_spec``."""
        return self._config.episode_spec(options)

    # ------------------------------------------------------------------ API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode; ``options`` may override the schedule or the reference."""
        super().reset(seed=seed)
        config = self._config
        spec, reference = config.episode_spec(options)
        # Three child seeds (schedule, reference, noise) are drawn every episode; a
        # generator is built only for a stream this episode uses.
        seeds = self.np_random.integers(0, _SEED_END, size=3).tolist()
        fixed = isinstance(spec, (ModelSchedule, PhysicalSchedule))
        if fixed and spec is self._fixed_spec:  # drawn and checked already
            schedule = self._fixed_schedule
        else:
            schedule = config.draw_schedule(
                spec, _UNUSED_RNG if fixed else np.random.default_rng(seeds[0])
            )
            if fixed:
                self._fixed_spec, self._fixed_schedule = spec, schedule
        self.schedule = schedule
        self._set_reference(reference, seeds[1])
        self._start_plant(spec, schedule)
        std = config.measurement_noise_std
        n = self._max_steps + 1
        if std > 0 or not isinstance(self._plant, ARXPlant):
            rng_noise = np.random.default_rng(seeds[2])
            self._noise = (
                (std * rng_noise.standard_normal(n)).tolist() if std > 0 else [0.0] * n
            )
            y = self._plant.reset(rng_noise)
        else:  # ARXPlant.reset draws nothing: no generator, a shared zero stream
            if len(self._zeros) != n:
                self._zeros = [0.0] * n
            self._noise = self._zeros
            y = self._plant.reset()
        return self._begin(y)

    def _begin(self, y: float) -> tuple[np.ndarray, dict[str, Any]]:
        """Sample 0 of the episode: the state, the streams and the first info."""
        self._measure = getattr(self._plant, "measure", None)  # a sensor model
        self._failure = "non_finite"
        self._k = 0
        self._done = None
        self._live = True
        self._a_prev = 0.0
        ym = y + self._noise[0]
        if self._measure is not None:
            ym = self._measure(ym, 0)
        self._fill_streams(y, ym)
        # Per-step records: the reset's (y, ym) and one tuple a step, (y, ym, u,
        # reward, cost) (one append: cheaper than five, and than numpy item
        # assignment). ym is the sensor's reading (a plant's faults included).
        self._log0 = (y, ym)
        self._log: list[tuple[float, float, float, float, float]] = []
        info = self._info(y, ym, 0.0, False)
        if self.render_mode == "human":
            self.render()
        return self._obs(), info

    def _set_reference(self, reference: Any, seed: int | np.integer[Any]) -> None:
        """The episode's reference (a deterministic one is sampled once and reused).

        Sets ``reference_array`` (read-only when reused), its list ``_ref`` and the
        clipped, scaled copy the observation streams take (``_ref_scaled``).
        """
        n = self._max_steps + 1 + self._layout.preview_length
        cached = self._ref_cache
        # Built-in deterministic references ignore their rng (a user's subclass
        # gets a generator as before, and is never cached).
        reuse = type(reference) in _DETERMINISTIC and not reference.random
        if (
            reuse
            and cached is not None
            and (cached[0] is reference or cached[0] == reference)
        ):
            _, self.reference_array, self._ref, self._ref_scaled = cached
            return
        rng = None if reuse else np.random.default_rng(seed)
        arr = reference.sample(n, self.dt, rng)
        peak = float(np.max(np.abs(arr)))
        if peak > self._limit:
            raise ValueError(
                f"reference reaches {peak!r} m, beyond position_limit={self._limit} m"
            )
        scaled = np.clip(arr * _INV_SCALE, -OBS_BOUND, OBS_BOUND)
        self.reference_array, self._ref, self._ref_scaled = arr, arr.tolist(), scaled
        if reuse:
            arr.flags.writeable = False
            self._ref_cache = (reference, arr, self._ref, scaled)

    def _start_plant(self, spec: Any, schedule: ModelSchedule) -> None:
        """The plant of this episode, and the per-sample ``info["theta"]`` templates."""
        if isinstance(spec, PhysicalSchedule):
            if self._plant_spec is not spec:  # (else the last episode's plant: reset
                # restores it as built, without its initial-state solve)
                from eha_gym.core.hydraulics import HydraulicPlant

                self._plant = HydraulicPlant(
                    spec.entries, dt=self.dt, substeps=spec.substeps
                )
                self._plant_spec = spec
        elif not (
            isinstance(self._plant, ARXPlant) and self._plant.schedule is schedule
        ):  # (the same schedule as the last episode: the plant is reset as it is)
            self._plant = ARXPlant(schedule)
        self._plant_step = self._plant.step
        self._has_plant_info = bool(self._plant.state_info())
        if self._thetas_of is not schedule:
            self._theta_at = _theta_templates(schedule, self._max_steps + 1)
            self._thetas_of = schedule
            level = self._config.notification
            self._notice = (
                None
                if level == "none"
                else notification_table(level, self._theta_at, schedule.na).astype(
                    self._config.observation_dtype
                )
            )

    def _fill_streams(self, y: float, ym: float) -> None:
        """Write this episode's references and the initial histories into the streams.

        The observation of step k is one fancy-indexed read of them.
        """
        buf = self._obs_buf
        buf[: self._ref_scaled.size] = self._ref_scaled
        # The plant was at rest at y(0) before the episode: past positions are y(0),
        # past actions 0 (the zeros the buffer was made of: steps write after them).
        h = self._layout.history_length
        buf[self._y_at : self._y_at + h - 1] = min(
            max(y * _INV_SCALE, -OBS_BOUND), OBS_BOUND
        )
        buf[self._y_at + h - 1] = min(max(ym * _INV_SCALE, -OBS_BOUND), OBS_BOUND)

    def _obs(self) -> np.ndarray:
        obs = self._obs_buf[self._obs_index[self._k]]
        if self._notice is not None:
            return np.concatenate((obs, self._notice[self._k]))
        return obs

    def _info(self, y: float, ym: float, u: float, saturated: bool) -> dict[str, Any]:
        k = self._k
        info: dict[str, Any] = {
            "time": k * self._dt,
            "reference": self._ref[k],
            "position": y,
            "measured_position": ym,
            "valve_voltage": u,
            "saturated": saturated,
            "theta": self._theta_at[k].copy(),
        }
        if self._has_plant_info:
            info.update(self._plant.state_info())
        return info

    def _action_value(self, action: Any) -> float:
        """The action as a float (step's fast path takes a finite float array)."""
        arr = np.asarray(action)
        if arr.dtype.kind not in "fiu":
            raise ValueError(
                "action must be real numbers (dtype float or int), "
                f"got dtype {arr.dtype}: {action!r}"
            )
        if arr.shape != (1,):
            raise ValueError(
                f"action must have shape (1,), got shape {arr.shape}: {action!r}"
            )
        a = float(arr[0])
        if not math.isfinite(a):
            raise ValueError(f"action must be finite, got {a!r}")
        return a

    def step(
        self, action: Any
    ) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Apply the valve command for one sample (0.05 s)."""
        if not self._live:
            self._raise_reset_needed()
        if type(action) is np.ndarray and action.shape == (1,):
            a = action.item()
            if type(a) is not float or not -_INF < a < _INF:
                a = self._action_value(action)
        else:
            a = self._action_value(action)
        if a > 1.0:
            a, saturated = 1.0, True
        elif a < -1.0:
            a, saturated = -1.0, True
        else:
            saturated = False
        u = a * self._u_max
        try:
            y = self._plant_step(u)
        except FloatingPointError as exc:  # hydraulics.PlantFailure names a reason
            y, self._failure = math.nan, getattr(exc, "reason", "non_finite")
        k = self._k = self._k + 1
        r = self._ref[k]
        limit = self._limit
        if -limit <= y <= limit:
            terminated = False
            cost = stage_cost(r - y, a, self._a_prev, self._w)
            reward = scaled_reward(cost) if self._scaled else -cost
        else:  # beyond the safety bound, or not finite (NaN fails both tests)
            terminated = True
            if math.isfinite(y):
                reason = "position_limit"
            else:  # a diverged output reads as 10x the bound (of its sign)
                reason = self._failure if math.isnan(y) else "non_finite"
                y = cost_position(y, limit)
            stage = stage_cost(r - cost_position(y, limit), a, self._a_prev, self._w)
            left = self._max_steps - k
            cost = stage + termination_cost(self._w, limit, left)
            reward = scaled_reward(stage, left) if self._scaled else -cost
        self._a_prev = a
        ym = y + self._noise[k]
        if self._measure is not None:
            ym = self._measure(ym, k)
        ys = ym * _INV_SCALE
        buf = self._obs_buf
        buf[self._y_write + k] = (
            ys
            if -OBS_BOUND <= ys <= OBS_BOUND
            else (OBS_BOUND if ys > 0 else -OBS_BOUND)
        )
        buf[self._a_write + k] = a
        info = self._info(y, ym, u, saturated)
        info["cost"] = cost
        truncated = False
        if terminated:
            info["termination_reason"] = reason
            self._done, self._live = "terminated", False
        elif k >= self._max_steps:
            self._done, self._live = "truncated", False
            truncated = True
        self._log.append((y, ym, u, reward, cost))
        if self.render_mode == "human":
            self.render()
        return self._obs(), reward, terminated, truncated, info

    def _raise_reset_needed(self) -> None:
        if self._k < 0:
            raise gym.error.ResetNeeded("call reset() before step()")
        raise gym.error.ResetNeeded(
            f"the episode ended at step {self._k} ({self._done}); "
            "call reset() before step()"
        )

    # ------------------------------------------------------------------ helpers
    @property
    def step_index(self) -> int:
        """Samples elapsed in this episode: 0 after ``reset``, -1 before the first."""
        return self._k

    @property
    def model(self) -> ARXModel:
        """The ARX model in force: the one producing ``y(k)`` at ``k = step_index``.

        For the physical plant, the reference ARX model of the parameters in force.
        """
        if self._k < 0:
            raise gym.error.ResetNeeded("call reset() before reading model")
        schedule = self.schedule
        return schedule.models[entry_at(schedule.change_samples(), self._k)]

    def plant_polynomials(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-sample ``(A, B)`` of this episode: row k produces ``y(k)``."""
        if self._k < 0:
            raise gym.error.ResetNeeded("call reset() before plant_polynomials()")
        if self.plant != "arx":
            raise NotImplementedError(
                f"the {self.plant!r} plant is nonlinear: "
                "it has no exact ARX polynomials"
            )
        return self._plant.polynomials(self._max_steps + 1)

    def initial_history(self) -> tuple[np.ndarray, np.ndarray]:
        """``(y_past, u_past)`` at k = 0: ``[y(0), y(-1), ..]``, ``[u(-1), ..]``."""
        na, nb = (self.schedule.na, self.schedule.nb) if self._k >= 0 else (3, 3)
        y0 = self._log0[0] if self._k >= 0 else 0.0
        return np.full(na, y0), np.zeros(max(nb - 1, 0))

    @property
    def change_times(self) -> tuple[float, ...]:
        """Times of this episode's plant changes [s]."""
        return self.schedule.change_times if self._k >= 0 else ()

    def episode_log(self) -> dict[str, np.ndarray]:
        """Time, reference, position, measured position, voltage and reward so far."""
        if self._k < 0:
            raise gym.error.ResetNeeded("call reset() before episode_log()")
        n = self._k + 1
        steps = np.array(self._log, dtype=np.float64).reshape(-1, 5).T
        y0, ym0 = self._log0
        return {
            "time": np.arange(n) * self.dt,
            "reference": np.array(self._ref[:n]),
            "position": np.r_[y0, steps[0]],
            # what step() observed: y + noise, through the plant's sensor model
            "measured_position": np.r_[ym0, steps[1]],
            # Step k's command, reward and documented cost, aligned with sample k
            # (NaN at the last one).
            "valve_voltage": np.r_[steps[2], np.nan],
            "reward": np.r_[steps[3], np.nan],
            "cost": np.r_[steps[4], np.nan],
        }

    def render(self) -> np.ndarray | None:
        """Plot reference, position and valve command over the episode so far."""
        if self.render_mode is None:
            gym.logger.warn(
                "You are calling render method without specifying any render mode. "
                "You can specify the render_mode at initialization, e.g. "
                'gym.make("EHA-v0", render_mode="rgb_array")'
            )
            return None
        if self._k < 0:
            raise gym.error.ResetNeeded("call reset() before render()")
        from eha_gym.rendering import render_episode

        frame, self._fig = render_episode(
            self.episode_log(),
            self.change_times,
            self.dt * self._max_steps,
            self._u_max,
            fig=self._fig,
            human=self.render_mode == "human",
        )
        return frame if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        """Close the figure, if any."""
        if self._fig is not None:
            from eha_gym.rendering import close_figure

            close_figure(self._fig)
            self._fig = None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_fig"] = None
        # Shared and cached: rebuilt on unpickling rather than copied.
        del state["_obs_index"]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        layout = self._layout
        self._obs_index = _observation_index(
            self._max_steps + 1, layout.history_length, layout.preview_length
        )
