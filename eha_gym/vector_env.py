"""EHAVectorEnv: N electro-hydraulic actuator plants stepped as one batch.

There is no copy of the physics or of the task here: every plant is advanced by
:func:`eha_gym.core.dynamics.arx_output` and every reward is
:func:`eha_gym.core.task.stage_cost`, on arrays with a batch axis, the functions the
single env calls on floats; the settings are the single env's
:class:`~eha_gym.core.config.EnvConfig`, each env's schedule and reference live in the
tables of :class:`~eha_gym.vector_tables.EpisodeTables` (this class's base).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from eha_gym.core.config import OBS_BOUND, POSITION_SCALE, EnvConfig
from eha_gym.core.dynamics import arx_output
from eha_gym.core.task import (
    cost_position,
    cost_position_bound,
    scaled_reward,
    stage_cost,
    termination_cost,
)
from eha_gym.env import env_spaces
from eha_gym.vector_tables import _NEVER, EpisodeTables

__all__ = ["EHAVectorEnv"]

#: Rows of the history streams beyond the history itself (see EHAVectorEnv.__init__).
_SPARE_ROWS = 16
#: Number of True entries of a bool array: 3x faster than .any()/.all() for small N.
_count = np.count_nonzero
#: The smallest and largest entry of an array (NaN if it has one), without the
#: dispatch of np.min/np.max.
_min, _max = np.minimum.reduce, np.maximum.reduce


def _is_int(value: Any) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, np.integer))


def _check_vector_args(
    num_envs: Any,
    max_episode_steps: Any,
    autoreset_mode: Any,
    render_mode: Any,
    env_kwargs: dict[str, Any],
    plant_ok: str = "arx",
) -> AutoresetMode:
    """Validate the vector env's own arguments; returns the autoreset mode.

    ``plant_ok``: the ``plant`` keyword the vector env steps.
    """
    if not _is_int(num_envs) or num_envs < 1:
        raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
    if max_episode_steps is not None and (
        not _is_int(max_episode_steps) or max_episode_steps < 1
    ):
        raise ValueError(
            f"max_episode_steps must be an integer >= 1 or None, "
            f"got {max_episode_steps!r}"
        )
    mode = AutoresetMode.NEXT_STEP
    if autoreset_mode not in ("next_step", mode.value, mode):
        raise ValueError(
            f"autoreset_mode must be 'next_step', got {autoreset_mode!r} (other modes: "
            "gym.make_vec(..., vectorization_mode='sync'))"
        )
    if render_mode is not None:
        raise ValueError(
            f"EHAVectorEnv does not render; got render_mode={render_mode!r} "
            "(render a single EHAEnv instead)"
        )
    plant = env_kwargs["plant"]
    if plant == plant_ok:
        return mode
    if plant_ok != "arx":
        raise ValueError(
            f"this vector env steps plant={plant_ok!r}, got plant={plant!r} "
            "(use EHAVectorEnv for ARX plants)"
        )
    raise ValueError(
        f"EHAVectorEnv steps ARX plants only, got plant={plant!r} (use "
        "gym.make_vec(..., vectorization_mode='sync') for other plants)"
    )


class _StepResult(NamedTuple):
    """A step's outcome before the autoreset (arrays of shape (N,), fresh)."""

    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    reason: np.ndarray | None
    any_done: bool
    any_trunc: bool


#: The reasons as 0-d object arrays: assigned to an object array's entries they are
#: stored as they are (a str is first made an array of str, then a new str per entry).
_POSITION_LIMIT = np.array("position_limit", dtype=object)
_NON_FINITE = np.array("non_finite", dtype=object)


class EHAVectorEnv(EpisodeTables, VectorEnv[np.ndarray, np.ndarray, np.ndarray]):
    r"""``num_envs`` independent copies of :class:`~eha_gym.env.EHAEnv`, batched.

    Everything the single env's page specifies (``docs/site/envs/eha-v0.md``: action,
    observation, reward, termination, truncation, ``info``) holds per env; this class
    only batches it.

    ## Spaces

    ``single_action_space = Box(-1, 1, (1,), float32)`` and ``single_observation_space``
    as the single env's; ``action_space`` and ``observation_space`` are their
    :func:`~gymnasium.vector.utils.batch_space`, of shapes ``(N, 1)`` and ``(N, D)``.

    ## Autoreset

    ``autoreset_mode="next_step"`` (Gymnasium's ``AutoresetMode.NEXT_STEP``, the only
    mode; ``gym.make_vec(..., vectorization_mode="sync")`` gives the others): the
    step after an env's episode ends ignores that env's action and returns its reset
    observation and reset ``info``, with reward 0 and ``terminated = truncated =
    False``.

    ## Seeding

    As ``CartPoleVectorEnv``: ``reset(seed=s)`` seeds the vector env's generator
    ``np_random``, and every episode of every env (at a reset or an autoreset) draws
    from it what is random in the configuration, in the single env's order: the
    schedule, the reference, the measurement noise. An env's drawn episodes thus
    follow the single env's distributions (they are not the episodes of a single
    env seeded ``s + i``); where nothing is drawn (a fixed schedule, a
    deterministic reference, no noise), env ``i`` is a single ``EHAEnv`` bit for
    bit.

    ## Info

    Batched the Gymnasium vector way: ``info[key]`` is an array over envs and
    ``info["_key"]`` a boolean mask of the envs that report it. ``"time"``,
    ``"reference"``, ``"position"``, ``"measured_position"``, ``"valve_voltage"``
    (float64, shape ``(N,)``), ``"saturated"`` (bool) and ``"theta"`` (``(N, na+nb)``)
    are reported by every env; ``"termination_reason"`` (object array of str) only by
    the envs that terminated in this step. Every array is new at every step and never
    written afterwards, except ``"theta"``: it is read-only and the same array from
    step to step until some env's parameters change (a change, or the reset of an
    env past one).

    Parameters
    ----------
    num_envs : int
        Number of plants ``N`` (>= 1).
    max_episode_steps : int, optional
        A time limit on top of the episode's own ``duration``, with the semantics of
        ``gymnasium.wrappers.TimeLimit``. ``None`` (the default, and what
        ``gym.make_vec`` passes for the registered ids): only ``duration``.
    autoreset_mode : "next_step" or AutoresetMode.NEXT_STEP
        See Autoreset above.
    render_mode : None
        Rendering is not supported by the vector env (use the single env).
    **env_kwargs
        The keyword arguments of :class:`~eha_gym.env.EHAEnv`, validated and resolved
        by the single env's :class:`~eha_gym.core.config.EnvConfig` (``self.config``).

    Raises
    ------
    ValueError
        For a bad ``num_envs``, ``max_episode_steps``, ``autoreset_mode`` or
        ``render_mode``, or any argument the single env rejects; on reset, for a drawn
        schedule whose orders differ from the first one's.
    UnknownKeywordError
        (a TypeError) for a keyword the single env does not know.

    Examples
    --------
    >>> import gymnasium as gym
    >>> import numpy as np
    >>> import eha_gym
    >>> envs = gym.make_vec(
    ...     "EHA-v0", num_envs=3, vectorization_mode="vector_entry_point"
    ... )
    >>> obs, info = envs.reset(seed=0)
    >>> obs.shape, info["theta"].shape
    ((3, 9), (3, 6))
    >>> action = np.full((3, 1), 0.1, np.float32)
    >>> obs, reward, terminated, truncated, info = envs.step(action)
    >>> info["valve_voltage"].round(6).tolist(), terminated.tolist()
    ([1.0, 1.0, 1.0], [False, False, False])
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}
    #: The ``plant`` keyword this class steps.
    _PLANT = "arx"

    def __init__(
        self,
        num_envs: int = 1,
        max_episode_steps: int | None = None,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        render_mode: str | None = None,
        **env_kwargs: Any,
    ) -> None:
        env_kwargs.setdefault("plant", self._PLANT)
        mode = _check_vector_args(
            num_envs,
            max_episode_steps,
            autoreset_mode,
            render_mode,
            env_kwargs,
            self._PLANT,
        )
        # The single env's configuration: one set of rules (validation, defaults,
        # schedule, reference, reward weights) for both envs.
        self._config = config = EnvConfig.from_kwargs(**env_kwargs)
        self.num_envs = int(num_envs)
        self.max_episode_steps = (
            None if max_episode_steps is None else int(max_episode_steps)
        )
        self.autoreset_mode = mode
        self.metadata = {**type(self).metadata, "autoreset_mode": mode}
        self.render_mode = None
        self.dt = config.dt
        self.max_steps = config.max_steps
        self.u_max = config.u_max
        self.position_limit = config.position_limit
        self.measurement_noise_std = config.measurement_noise_std
        self.reward_weights = config.reward_weights
        self._scaled = config.reward == "scaled"
        if config.notification != "none":
            raise ValueError(
                f"EHAVectorEnv has no notification={config.notification!r}; use "
                "gym.make_vec(..., vectorization_mode='sync') over single envs"
            )
        self._cost: np.ndarray | None = None  # the last step's info["cost"]
        self._cost_mask: np.ndarray | None = None  # its "_cost" (None: all True)
        self.model_set = config.model_set
        self.observation_layout = config.observation_layout
        self._history = config.history_length
        self._preview = config.preview_length
        self._obs_dtype = config.observation_dtype
        self.na, self.nb = config.orders
        self.single_action_space, self.single_observation_space = env_spaces(config)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(
            self.single_observation_space, self.num_envs
        )
        self._init_schedules()
        self._init_references()
        self._init_streams()

    @property
    def config(self) -> EnvConfig:
        """The configuration every env shares (as a single env's ``config``)."""
        return self._config

    def _init_streams(self) -> None:
        N = self.num_envs
        n = self.max_steps + 1
        self._arange = np.arange(N)
        self._steps = np.zeros(N, dtype=np.int64)
        self._a_prev = np.zeros(N)
        # The envs that ended at the last step (and their indices, where known).
        self._prev_done = np.zeros(N, dtype=np.bool_)
        self._prev_any_done = False
        self._prev_idx: np.ndarray | None = None
        self._needs_reset = True
        # Steps until a truncation may fall due in some env (a scalar, so that the
        # steps in between test no env).
        self._due = 0
        # Measurement noise, time-major (sample, env): one row per sample.
        self._noise = np.zeros((n + 1, N)) if self.measurement_noise_std > 0 else None
        self._noise_flat = None if self._noise is None else self._noise.reshape(-1)
        # Histories as streams, time-major: row _hist_row holds the newest entries of
        # every env, and each step writes the row above it, so rows _hist_row ..
        # _hist_row + depth - 1 are always the latest samples, newest first: the ARX
        # update reads them in place and an observation copies them as one block.
        # Every _SPARE_ROWS steps the last depth - 1 rows are carried back to the end.
        #   _plant_hist[r, 0] = y(j), _plant_hist[r, 1] = u(j - 1) (float64);
        #   _obs_hist[r, 0] = scaled measured y(j), _obs_hist[r, 1] = a(j - 1).
        self._depth = max(self._history, self.na + 1, self.nb)
        rows = _SPARE_ROWS + self._depth
        self._plant_hist = np.zeros((rows, 2, N))
        self._obs_hist = np.zeros((rows, 2, N), dtype=self._obs_dtype)
        self._hist_row = _SPARE_ROWS
        self._scratch = np.zeros(N)
        self._all_true = np.ones(N, dtype=np.bool_)
        self._all_true.flags.writeable = False
        self._ik = np.zeros(N, dtype=np.int64)
        # The step's actions for the observation: a, or the actions as passed when
        # they needed no clipping (the same values, without a float64 -> float32 cast).
        self._action_obs = np.zeros(N)
        self._inside = np.zeros(N, dtype=np.bool_)
        self._term_idx = np.zeros(0, dtype=np.intp)  # the last _step_cost's terminated
        # Info values of the latest reset or step, per env.
        self._position = np.zeros(N)
        self._measured = np.zeros(N)
        self._voltage = np.zeros(N)
        self._saturated = np.zeros(N, dtype=np.bool_)

    # ------------------------------------------------------------------ reset
    def reset(
        self,
        *,
        seed: int | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every env; ``options`` (as the single env's) apply to this episode.

        Parameters
        ----------
        seed : int, optional
            Seeds ``np_random``, the generator every env's episodes are drawn from
            (None: it goes on as it is, or is seeded from the OS at first use).
        options : dict, optional
            ``schedule``, ``change_time``, ``reference``, ``reference_kwargs`` for the
            first episode of every env (autoresets use the constructor's).

        Returns
        -------
        observation : ndarray, shape (N, D)
        info : dict
            Batched info of the reset.
        """
        if isinstance(seed, np.integer):
            seed = int(seed)
        if seed is not None and (not _is_int(seed) or seed < 0):
            raise ValueError(
                "seed must be an integer >= 0 or None (one generator draws the "
                f"episodes of every env), got {seed!r}"
            )
        super().reset(seed=seed)
        schedule, reference = self._config.episode_spec(options)
        # Fresh info arrays: those of the last step belong to the caller now.
        N = self.num_envs
        self._position, self._measured = np.zeros(N), np.zeros(N)
        self._voltage, self._saturated = np.zeros(N), np.zeros(N, dtype=np.bool_)
        self._cost = None
        self._reset_envs(self._arange, schedule, reference)
        self._prev_done = np.zeros(N, dtype=np.bool_)  # (it may be a returned array)
        self._prev_any_done = False
        self._prev_idx = None
        self._needs_reset = False
        rk = self._ref_index()
        return self._observe(rk), self._info(self._reference_now(rk), None)

    def _reset_envs(self, idx: np.ndarray, schedule: Any, reference: Any) -> None:
        """Start a new episode in envs ``idx`` (a sorted int array).

        The schedules, then the references, then the measurement noise are drawn
        from ``np_random`` (where they are random), as the single env draws its
        episode's.
        """
        first_change = self._reset_schedules(idx, schedule)
        self._reset_references(idx, reference)
        ym = np.zeros(len(idx))
        if self._noise is not None:
            n = self.max_steps + 1
            draws = self.np_random.standard_normal((n, len(idx)))
            self._noise[:n, idx] = self.measurement_noise_std * draws
            ym = self._noise[0, idx]
        self._reset_state(idx, ym, first_change)

    def _reset_state(
        self, idx: np.ndarray, ym: np.ndarray, first_change: int | None = None
    ) -> None:
        """Envs ``idx`` at rest at sample 0, measuring ``ym``.

        ``first_change``: the next change sample all of them share, if known.
        """
        self._steps[idx] = 0
        self._a_prev[idx] = 0.0
        self._position[idx] = 0.0
        self._measured[idx] = ym
        self._voltage[idx] = 0.0
        self._saturated[idx] = False
        # At rest before the episode: past positions y(0) = 0, past commands 0.
        w = self._hist_row
        self._plant_hist[w : w + self._depth, :, idx] = 0.0
        self._obs_hist[w : w + self._depth, :, idx] = 0.0
        if self._noise is not None:  # (without noise ym is 0: the row is zeroed)
            self._obs_hist[w, 0, idx] = np.clip(
                ym * (1.0 / POSITION_SCALE), -OBS_BOUND, OBS_BOUND
            )
        if first_change is None:
            self._schedule_events(idx)
        elif first_change != _NEVER and len(idx):  # all at sample 0: one group
            events = self._change_events
            events.setdefault(self._clock + first_change, []).append(idx)
        # Envs idx are at sample 0. A reset of every env (reset()) puts the next
        # truncation max_steps away; an autoreset (inside a step, which has counted
        # every other env past sample 0) can only put it further off: the countdown
        # stays as it is (a step that finds it due recounts it).
        if len(idx) == self.num_envs:
            self._update_due()
        self._unit_stride = self._uniform_ref is not None or not _count(self._own_ref)

    def _update_due(self) -> None:
        limit = self.max_steps
        if self.max_episode_steps is not None:
            limit = min(limit, self.max_episode_steps)
        self._due = limit - int(self._steps.max())

    # ------------------------------------------------------------------ step
    def _actions(self, actions: Any) -> tuple[np.ndarray, np.ndarray]:
        """The applied actions (float64, clipped) and the saturation flags, fresh."""
        N = self.num_envs
        if (
            type(actions) is np.ndarray
            and actions.shape == (N, 1)
            and actions.dtype.kind == "f"
        ):
            col = actions[:, 0]
            # Within the bounds (so finite: a NaN is the extreme it reaches and fails
            # the test): nothing to clip.
            if _min(col) >= -1.0 and _max(col) <= 1.0:
                self._action_obs = col  # a as it came: the same value in any dtype
                return col.astype(np.float64), np.zeros(N, dtype=np.bool_)
        arr = np.asarray(actions)
        if arr.dtype.kind not in "fiu":
            raise ValueError(
                f"actions must be real numbers (dtype float or int), got dtype "
                f"{arr.dtype}: {actions!r}"
            )
        if arr.shape != (N, 1):
            raise ValueError(f"actions must have shape ({N}, 1), got shape {arr.shape}")
        a = arr[:, 0].astype(np.float64)
        if not np.isfinite(a).all():
            bad = np.flatnonzero(~np.isfinite(a))
            raise ValueError(
                f"actions must be finite, got {a[bad].tolist()} for env(s) "
                f"{bad.tolist()}"
            )
        saturated = a > 1.0
        saturated |= a < -1.0
        np.clip(a, -1.0, 1.0, out=a)
        self._action_obs = a
        return a, saturated

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Apply one valve command per env for one sample (0.05 s).

        Parameters
        ----------
        actions : ndarray, shape (N, 1)
            Actions in [-1, 1] (clipped beyond; NaN or infinity raise).

        Returns
        -------
        observation : ndarray, shape (N, D)
        reward : ndarray of float64, shape (N,)
        terminated, truncated : ndarray of bool, shape (N,)
        info : dict
            Batched info; see the class docstring.
        """
        # Profiled line by line (docs/SPEED.md): every array below is written once.
        if self._needs_reset:
            raise gym.error.ResetNeeded("call reset() before step()")
        a, saturated = self._actions(actions)
        k = self._steps
        k += 1
        self._due -= 1
        due = self._due <= 0
        self._change_due(k)
        w = self._next_row()
        # The envs a next-step autoreset resets in this step (their outputs are
        # overwritten) never count as terminated: the terminated indices
        # (_term_idx) are then final, and the next step's autoreset reuses them.
        skip = self._prev_done if self._prev_any_done else None
        u = a * self.u_max
        y = self._plant_output(w, u)
        rk = self._ref_index()
        r = self._reference_now(rk)
        y, cost, reward, term, finite = self._step_cost(y, r, a, k)
        outside = term is not None
        ym = self._measure(y, k)
        self._observe_row(w, ym, self._action_obs, outside)
        if term is not None and skip is not None:
            term &= ~skip  # (a fresh array of _step_cost's)
            self._term_idx = np.flatnonzero(term)
        any_term = outside and self._term_idx.size > 0
        terminated = np.zeros(self.num_envs, dtype=np.bool_) if term is None else term
        self._cost, self._cost_mask = cost, None
        self._a_prev = a
        truncated = self._truncations(k, terminated if any_term else None, due)
        any_trunc = due and bool(_count(truncated) > 0)
        self._position, self._measured = y, ym
        self._voltage, self._saturated = u, saturated
        reason = self._termination_reasons(terminated, finite) if any_term else None
        out = _StepResult(
            reward, terminated, truncated, reason, any_term or any_trunc, any_trunc
        )
        return self._end_next_step(rk, r, out)

    def _next_row(self) -> int:
        """The streams' next row (see ``_init_streams``), carried back when needed."""
        w = self._hist_row - 1
        if w < 0:
            carried = slice(_SPARE_ROWS + 1, None)
            self._plant_hist[carried] = self._plant_hist[: self._depth - 1]
            self._obs_hist[carried] = self._obs_hist[: self._depth - 1]
            w = _SPARE_ROWS
        self._hist_row = w
        return w

    def _plant_output(self, w: int, u: np.ndarray) -> np.ndarray:
        """Apply ``u(k-1)`` and return ``y(k)`` of every env, recorded in row ``w``."""
        na, nb = self.na, self.nb
        coef = self._arx_coef
        if coef is None:
            coef = self._arx_coef = self._arx_coefficients()
        plant = self._plant_hist
        plant[w, 1] = u
        with np.errstate(over="ignore", invalid="ignore"):
            y = arx_output(
                coef[0],
                coef[1],
                plant[w + 1 : w + 1 + na, 0],  # y(k-1), y(k-2), ...
                plant[w : w + nb, 1],  # u(k-1), u(k-2), ...
            )
        plant[w, 0] = y
        return y

    def _termination_reasons(
        self, terminated: np.ndarray, finite: np.ndarray | None
    ) -> np.ndarray:
        """``info["termination_reason"]`` of a step where some env terminated.

        A fresh object array: ``"position_limit"`` or ``"non_finite"`` where
        ``terminated``, None elsewhere.
        """
        reason = np.empty(self.num_envs, dtype=object)  # None-filled
        reason[terminated] = _POSITION_LIMIT
        if finite is not None:
            reason[terminated & ~finite] = _NON_FINITE
        return reason

    def _step_cost(
        self, y: np.ndarray, r: np.ndarray, a: np.ndarray, k: np.ndarray
    ) -> tuple[
        np.ndarray, np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None
    ]:
        """The step's ``(y, cost, reward, terminated, finite)``.

        ``cost`` is the documented cost (``info["cost"]``), ``reward`` the env's
        reward of it (:func:`~eha_gym.core.task.scaled_reward` or ``-cost``).

        ``terminated`` is None when every env is within the safety bound, and
        ``finite`` None when every output is finite; a diverged ``y`` reads as 10x
        the bound, as in the single env (:func:`eha_gym.core.task.cost_position`).
        """
        limit = self.position_limit
        w = self.reward_weights
        # Within the safety bound, and so finite (NaN fails the test).
        inside = np.less_equal(np.abs(y, out=self._scratch), limit, out=self._inside)
        if _count(inside) == self.num_envs:
            error = np.subtract(r, y, out=self._scratch)  # |y| is spent
            cost = stage_cost(error, a, self._a_prev, w)
            reward = scaled_reward(cost) if self._scaled else -cost
            return y, cost, reward, None, None
        # Only the envs outside the bound (a non-finite y is one of them) need
        # cost_position and the termination cost: within it cost_position(y) is y,
        # and the cost of the others is that of the first branch, bit for bit. The
        # whole batch is computed as in that branch, and the terminated entries are
        # then redone on their own (element-wise arithmetic: the same bits).
        terminated = ~inside
        out = self._term_idx = np.flatnonzero(terminated)
        finite: np.ndarray | None = None
        # The largest |y| beyond the bound (NaN if some y is): within the bound of
        # cost_position every y is finite and charged as it is.
        if _max(self._scratch[out]) <= cost_position_bound(limit):
            error = np.subtract(r, y, out=self._scratch)
        else:
            y_out = y[out]
            if _count(np.isfinite(y_out)) < out.size:
                finite = np.isfinite(y)
                y = np.where(finite, y, cost_position(y, limit))
                y_out = y[out]
            error = np.subtract(r, y, out=self._scratch)
            error[out] = r[out] - cost_position(y_out, limit)
        cost = stage_cost(error, a, self._a_prev, w)
        left = self.max_steps - k[out]
        stage = cost[out]
        if self._scaled:  # the reward of the stage cost, before cost gets its extra
            reward = scaled_reward(cost)
            reward[out] = scaled_reward(stage, left)
            cost[out] = stage + termination_cost(w, limit, left)
        else:
            cost[out] = stage + termination_cost(w, limit, left)
            reward = -cost
        return y, cost, reward, terminated, finite

    def _measure(self, y: np.ndarray, k: np.ndarray) -> np.ndarray:
        """The measured positions ``y + noise(k)`` (fresh)."""
        if self._noise is None:
            return y.copy()
        N = self.num_envs
        ik = np.multiply(k, N, out=self._ik)
        ik += self._arange
        return y + self._noise_flat.take(ik, mode="clip")  # type: ignore[union-attr]

    def _truncations(
        self, k: np.ndarray, terminated: np.ndarray | None, due: bool
    ) -> np.ndarray:
        """Which envs reach their time limit (``due``: some may, this step)."""
        if not due:
            return np.zeros(self.num_envs, dtype=np.bool_)
        truncated = k >= self.max_steps
        if terminated is not None:  # the episode's own end: not both
            truncated &= ~terminated
        if self.max_episode_steps is not None:  # TimeLimit's: from the count alone
            truncated |= k >= self.max_episode_steps
        self._update_due()
        return truncated

    def _observe_row(self, w: int, ym: np.ndarray, a: np.ndarray, wide: bool) -> None:
        """Write this step's scaled, clipped measurements and actions into row ``w``."""
        observed = self._obs_hist[w]
        # np.clip's result, in three plain ufunc calls (np.clip costs 4x). Beyond
        # the safety bound (``wide``) a finite y may overflow when scaled: inf, then
        # clipped, as the single env's float arithmetic does without a warning.
        if wide:
            with np.errstate(over="ignore"):
                np.multiply(ym, 1.0 / POSITION_SCALE, out=observed[0])
        else:
            np.multiply(ym, 1.0 / POSITION_SCALE, out=observed[0])
        np.minimum(observed[0], OBS_BOUND, out=observed[0])
        np.maximum(observed[0], -OBS_BOUND, out=observed[0])
        observed[1] = a

    def _end_next_step(
        self, rk: np.ndarray, r: np.ndarray, out: _StepResult
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Next-step autoreset: reset the envs that ended at the previous step."""
        reward, terminated, truncated, reason, any_done = out[:5]
        if self._prev_any_done:
            idx = self._prev_idx
            if idx is None:
                idx = np.flatnonzero(self._prev_done)
            config = self._config
            flat = self._ref_flat  # (replaced when the tables are laid out anew)
            shared = self._uniform_ref
            self._reset_envs(idx, config.default_schedule, config.default_reference)
            reward[idx] = 0.0
            cost = self._cost
            if cost is not None:  # those envs report their reset, as a single env
                cost[idx] = 0.0
                self._cost_mask = ~self._prev_done
            truncated[idx] = False  # (terminated is False there already)
            if self._ref_flat is not flat or (
                rk is self._steps and self._uniform_ref != shared
            ):
                rk = self._ref_index()
                r = self._reference_now(rk)
            elif rk is self._steps:  # one shared row still: envs idx read sample 0
                r[idx] = flat[shared]
            else:  # only envs idx moved (to sample 0): update their entries
                rk[idx] = self._ref_base[idx]
                r[idx] = self._ref_flat[rk[idx]]
        self._prev_idx = None
        if any_done:
            n_term = _count(terminated)
            if out.any_trunc:
                self._prev_done = terminated | truncated
                self._prev_any_done = bool(_count(self._prev_done) > 0)
            else:  # (a copy: the returned array is the caller's, to write or not)
                self._prev_done = terminated.copy()
                self._prev_any_done = bool(n_term > 0)
                self._prev_idx = self._term_idx  # (this step's, when n_term > 0)
        else:
            self._prev_any_done = False
        info = self._info(r, reason, terminated)
        return self._observe(rk), reward, terminated, truncated, info

    def _observe(self, rk: np.ndarray) -> np.ndarray:
        """A fresh observation batch, written once: shape (N, D), Fortran order.

        ``rk`` as for :meth:`_reference_now`.
        """
        h, p = self._history, self._preview
        out = np.empty((self.observation_layout.size, self.num_envs), self._obs_dtype)
        ref_obs = self._ref_tables(rk)[1]
        ref_obs.take(rk, out=out[0], mode="clip")
        for i in range(p):
            ahead = (
                rk + (1 + i) if self._unit_stride else rk + (1 + i) * self._ref_stride
            )
            ref_obs.take(ahead, out=out[1 + 2 * h + i], mode="clip")
        w = self._hist_row
        out[1 : 1 + h] = self._obs_hist[w : w + h, 0]
        out[1 + h : 1 + 2 * h] = self._obs_hist[w : w + h, 1]
        # The transpose, as CartPoleVectorEnv's ``state.T.astype``.
        return out.T

    def _info(
        self,
        reference: np.ndarray,
        reason: np.ndarray | None,
        mask: np.ndarray | None = None,
    ) -> dict[str, Any]:
        # Fresh arrays every step (never written after being returned). theta is
        # read-only and new whenever some env's parameters change, so an info kept
        # from an earlier step stays right.
        true = self._all_true
        theta = self._theta_info
        if theta is None:
            theta = self._theta_info = self._theta_rows.copy()
            theta.flags.writeable = False
        info: dict[str, Any] = {
            "time": self._steps * self.dt,
            "reference": reference,
            "position": self._position,
            "measured_position": self._measured,
            "valve_voltage": self._voltage,
            "saturated": self._saturated,
            "theta": theta,
        }
        for key in tuple(info):  # reported by every env
            info["_" + key] = true.copy()
        m = self._cost_mask
        # A step's cost; a reset has none, as in the single env (nor has an env
        # reset by this step: Gymnasium leaves out a key that no env reports).
        if self._cost is not None and (m is None or _count(m) > 0):
            info["cost"] = self._cost
            info["_cost"] = true.copy() if m is None else m
        if reason is not None:
            info["termination_reason"] = reason
            info["_termination_reason"] = mask.copy()  # type: ignore[union-attr]
        self._plant_info(info)
        return info

    def _plant_info(self, info: dict[str, Any]) -> None:
        """Add the plant's own info entries (none for an ARX plant)."""

    # ------------------------------------------------------------------ helpers
    @property
    def steps(self) -> np.ndarray:
        """Per-env sample index ``k`` of the current observation, shape (N,)."""
        return self._steps.copy()
