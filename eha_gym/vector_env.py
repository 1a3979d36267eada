"""EHAVectorEnv: N electro-hydraulic actuator plants stepped as one batch.

The native vector version of :class:`eha_gym.env.EHAEnv`, in the shape of Gymnasium's
``CartPoleVectorEnv``: next-step autoreset, ``batch_space``'d spaces, per-env step
counters. There is no copy of the physics or of the task here: every plant is advanced
by :func:`eha_gym.core.dynamics.arx_output` and every reward is
:func:`eha_gym.core.task.stage_cost`, on arrays with a batch axis, the functions the
single env calls on floats; the settings are the single env's
:class:`~eha_gym.core.config.EnvConfig`.

``gym.make_vec("EHA-v0", num_envs=N, vectorization_mode="vector_entry_point")`` builds
it. Where an episode draws nothing (a fixed schedule, a deterministic reference, no
noise: ``EHA-v0``), env ``i`` behaves exactly (bit for bit) like ``gym.make("EHA-v0",
...)`` auto-reset the Gymnasium way; drawn episodes come from the vector env's own
generator, from the single env's distributions.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from eha_gym.core.config import OBS_BOUND, POSITION_SCALE, EnvConfig
from eha_gym.core.dynamics import arx_output
from eha_gym.core.models import ModelSchedule, RandomChangeSampler
from eha_gym.core.task import (
    cost_position,
    cost_position_bound,
    entry_at,
    sample_index,
    scaled_reward,
    stage_cost,
    termination_cost,
)
from eha_gym.env import env_spaces

__all__ = ["EHAVectorEnv"]

#: Sample index standing for "no further change".
_NEVER = np.iinfo(np.int64).max
#: Rows of the history streams beyond the history itself (see EHAVectorEnv.__init__).
_SPARE_ROWS = 16
#: Info keys present for every env on every reset and step.
_INFO_KEYS = (
    "time",
    "reference",
    "position",
    "measured_position",
    "valve_voltage",
    "saturated",
    "theta",
)
_MASK_KEYS = tuple(f"_{key}" for key in _INFO_KEYS)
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
    bad_mode = ValueError(
        f"autoreset_mode must be 'next_step' or 'same_step', got {autoreset_mode!r}"
    )
    try:
        mode = (
            autoreset_mode
            if isinstance(autoreset_mode, AutoresetMode)
            else AutoresetMode(
                {"next_step": "NextStep", "same_step": "SameStep"}.get(
                    str(autoreset_mode), autoreset_mode
                )
            )
        )
    except ValueError as e:
        raise bad_mode from e
    if mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
        raise bad_mode
    if render_mode is not None:
        raise ValueError(
            f"EHAVectorEnv does not render; got render_mode={render_mode!r} "
            "(render a single EHAEnv instead)"
        )
    plant = env_kwargs.get("plant", "arx")
    if plant == plant_ok:
        return mode
    if plant_ok != "arx":
        raise ValueError(
            f"this vector env steps plant={plant_ok!r}, got plant={plant!r} "
            "(use EHAVectorEnv for ARX plants)"
        )
    if plant != "arx":
        raise ValueError(
            f"EHAVectorEnv steps ARX plants only, got plant={plant!r} (use "
            "gym.make_vec(..., vectorization_mode='sync') for other plants)"
        )
    return mode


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


def _final_info(info: dict[str, Any], idx: np.ndarray) -> dict[str, Any]:
    """The info of envs ``idx`` (the rest zeroed and masked off), for same-step."""
    final_info = {}
    N = info["_time"].shape[0]
    for key, value in info.items():
        if key.startswith("_"):
            continue
        if value.dtype == object:
            arr = value
        else:
            arr = np.zeros_like(value)
            arr[idx] = value[idx]
        final_info[key] = arr
        mask = np.zeros(N, dtype=np.bool_)
        mask[idx] = info[f"_{key}"][idx]
        final_info[f"_{key}"] = mask
    return final_info


class EHAVectorEnv(VectorEnv[np.ndarray, np.ndarray, np.ndarray]):
    r"""``num_envs`` independent copies of :class:`~eha_gym.env.EHAEnv`, batched.

    Everything the single env's docstring specifies (action, observation, reward,
    termination, truncation, ``info``) holds per env; this class only batches it.

    ## Spaces

    ``single_action_space = Box(-1, 1, (1,), float32)`` and ``single_observation_space``
    as the single env's; ``action_space`` and ``observation_space`` are their
    :func:`~gymnasium.vector.utils.batch_space`, of shapes ``(N, 1)`` and ``(N, D)``.

    ## Autoreset

    ``autoreset_mode="next_step"`` (default, Gymnasium's ``AutoresetMode.NEXT_STEP``):
    the step after an env's episode ends ignores that env's action and returns its
    reset observation and reset ``info``, with reward 0 and ``terminated = truncated =
    False``. ``"same_step"`` (``AutoresetMode.SAME_STEP``): a finished env is reset in
    the step that ends it; the returned observation is the reset one and the last one
    is in ``info["final_obs"]`` (an object array, ``None`` for the others) with that
    step's info in ``info["final_info"]``, each with its ``"_key"`` mask.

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

    ## Speed

    A step is a fixed number of numpy calls whatever N (see docs/SPEED.md): the
    histories are time-major streams read in place, temporaries live in scratch
    buffers, and while the envs run in lock step (same sample, same deterministic
    reference) the reference and time are broadcast rather than gathered.

    Parameters
    ----------
    num_envs : int
        Number of plants ``N`` (>= 1).
    max_episode_steps : int, optional
        A time limit on top of the episode's own ``duration``, with the semantics of
        ``gymnasium.wrappers.TimeLimit``. ``None`` (the default, and what
        ``gym.make_vec`` passes for the registered ids): only ``duration``.
    autoreset_mode : {"next_step", "same_step"} or AutoresetMode
        See Autoreset above.
    render_mode : None
        Rendering is not supported by the vector env (use the single env).
    **env_kwargs
        The keyword arguments of :class:`~eha_gym.env.EHAEnv` (``model_set``,
        ``schedule``, ``change_time``, ``reference``, ``reference_kwargs``,
        ``measurement_noise_std``, ``u_max``, ``history_length``, ``preview_length``,
        ``reward_weights``, ``position_limit``, ``duration``, ``observation_dtype``),
        validated and resolved by the single env's
        :class:`~eha_gym.core.config.EnvConfig` (``self.config``).

    Raises
    ------
    ValueError
        For a bad ``num_envs``, ``max_episode_steps``, ``autoreset_mode`` or
        ``render_mode``, or any argument the single env rejects; on reset, for a drawn
        schedule whose orders differ from the first one's.
    UnknownKeywordError
        (a TypeError) for a keyword the single env does not know.

    Notes
    -----
    State is kept as arrays over envs: the past outputs ``(na, N)``, the past commands
    ``(nb, N)``, the coefficients in force ``(na + nb, N)``, and per-episode arrays laid
    out sample-major, the reference ``(steps + 1 + p, N)`` and the measurement noise
    ``(steps + 1, N)``. A step is then a fixed number of numpy operations whatever
    ``N``; only the envs being reset with a callable schedule or a random reference
    loop in Python (one draw each).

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

    def _init_schedules(self) -> None:
        N = self.num_envs
        self._arange = np.arange(N)
        self._steps = np.zeros(N, dtype=np.int64)
        self._prev_done = np.zeros(N, dtype=np.bool_)
        self._coef = np.zeros((self.na + self.nb, N))
        # info["theta"]: read-only, rebuilt when some env's parameters change.
        self._theta_info: np.ndarray | None = None
        self._theta_rows = np.zeros((N, self.na + self.nb))  # _coef.T, C order
        # The (a, b) that arx_output gets (see _arx_coefficients; None: to find).
        self._arx_coef: tuple[Any, Any] | None = None
        self._a_prev = np.zeros(N)
        # Per-episode schedule tables: coefficients of each entry and change samples
        # (changes[:, e] is the sample at which entry e + 1 starts, or _NEVER).
        self._table = np.zeros((N, 1, self.na + self.nb))
        self._changes = np.full((N, 1), _NEVER, dtype=np.int64)
        self._next_change = np.full(N, _NEVER, dtype=np.int64)
        self._schedule_cache: dict[int, tuple[Any, np.ndarray, list[int]]] = {}
        # The rows of the fixed schedule every env's table holds (None: mixed), so
        # that an autoreset into it writes no table, and whether every env is still
        # on their first entry (no change has fallen due since they were laid).
        self._uniform_table: np.ndarray | None = None
        self._all_first = False
        # Steps until a truncation may fall due in some env (a scalar, so that the
        # steps in between test no env), and the envs whose next change falls due at
        # each value of the step clock (so that a step tests only those).
        self._due = 0
        self._clock = 0
        self._change_events: dict[int, list[np.ndarray]] = {}
        # Envs filed one by one (drawn change times: ~one clock value per env) keep
        # the clock value of their next change here instead (-1: none filed); a step
        # tests them all with one comparison once any was filed.
        self._due_at = np.full(N, -1, dtype=np.int64)
        self._due_filed = False
        self._prev_any_done = False
        self._prev_idx: np.ndarray | None = None  # its indices, where known
        self._needs_reset = True

    def _init_references(self) -> None:
        # Per-episode references: env i reads sample k of its reference (and of its
        # scaled, clipped observation entry) at flat index
        # _ref_base[i] + k * _ref_stride[i] of _ref_flat (_ref_obs_flat). A
        # deterministic reference is one shared row (stride 1) for every env using
        # it; random references live in a time-major block after the shared rows
        # (allocated on first use; stride N), so that the envs' samples at one k are
        # adjacent in memory and a gather reads one contiguous stretch.
        N = self.num_envs
        self._length = self.max_steps + 1 + self._preview
        # One spare sample per row: a finished env steps once more (into values that
        # its autoreset discards) before it is reset. The observation entries are
        # kept in the observation's dtype, so that a gather reads them as they are.
        self._row = self._length + 1
        self._ref_flat = np.zeros(0)
        self._ref_obs_flat = np.zeros(0, self._obs_dtype)
        self._ref_shared_rows = 0
        self._ref_env_block = False
        self._ref_rows: dict[int, tuple[Any, int]] = {}
        self._ref_base = np.zeros(N, dtype=np.int64)
        self._ref_stride = np.ones(N, dtype=np.int64)
        self._own_ref = np.zeros(N, dtype=np.bool_)
        # The shared row's base every env reads (None: mixed or random references),
        # so that an autoreset into it writes nothing.
        self._uniform_ref: int | None = None
        self._rk = np.zeros(N, dtype=np.int64)
        self._lockstep = self._same_k = False
        self._unit_stride = True

    def _init_streams(self) -> None:
        N = self.num_envs
        n = self.max_steps + 1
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

    def _schedule_rows(self, schedule: ModelSchedule) -> tuple[np.ndarray, list[int]]:
        self._config.check_schedule(schedule)
        if (schedule.na, schedule.nb) != (self.na, self.nb):
            raise ValueError(
                f"every episode's schedule must have na={self.na}, nb={self.nb} in "
                f"EHAVectorEnv, got na={schedule.na}, nb={schedule.nb}"
            )
        na, nb = self.na, self.nb
        rows = np.array(
            [
                np.r_[np.pad(m.A[1:], (0, na - m.na)), np.pad(m.B[1:], (0, nb - m.nb))]
                for m in schedule.models
            ]
        )
        return rows, list(schedule.change_samples())

    def _fixed_schedule(self, schedule: ModelSchedule) -> tuple[np.ndarray, list[int]]:
        cached = self._schedule_cache.get(id(schedule))
        if cached is None or cached[0] is not schedule:
            rows, ch = self._schedule_rows(schedule)
            cached = (schedule, rows, ch)
            self._schedule_cache[id(schedule)] = cached
        return cached[1], cached[2]

    def _shared_ref_row(self, reference: Any) -> int:
        cached = self._ref_rows.get(id(reference))
        if cached is not None and cached[0] is reference:
            return cached[1]
        row = self._ref_shared_rows
        self._relayout_refs(row + 1, self._ref_env_block)
        at = row * self._row
        self._fill_refs(
            slice(at, at + self._length),
            reference.sample(self._length, self.dt, None),
        )
        self._ref_rows[id(reference)] = (reference, row)
        return row

    def _relayout_refs(self, shared_rows: int, env_block: bool) -> None:
        """Grow the reference tables to ``shared_rows`` rows (and the env block)."""
        R, N = self._row, self.num_envs
        old = self._ref_shared_rows * R
        new = shared_rows * R
        size = new + (R * N if env_block else 0)
        for name in ("_ref_flat", "_ref_obs_flat"):
            src = getattr(self, name)
            dst = np.zeros(size, src.dtype)
            dst[:old] = src[:old]
            if self._ref_env_block:
                dst[new:] = src[old:]
            setattr(self, name, dst)
        # The env block moved: so did the references of the envs that read it.
        self._ref_base[self._own_ref] += new - old
        self._ref_shared_rows = shared_rows
        self._ref_env_block = env_block

    def _fill_refs(self, where: Any, values: np.ndarray) -> None:
        self._ref_flat[where] = values
        # Scaled and clipped once per episode, as EHAEnv's observation entries.
        self._ref_obs_flat[where] = np.clip(
            values * (1.0 / POSITION_SCALE), -OBS_BOUND, OBS_BOUND
        )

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

    def _reset_schedules(self, idx: np.ndarray, schedule: Any) -> int | None:
        """The schedule tables of envs ``idx`` (drawn ones from ``np_random``).

        Returns the first change sample every env of ``idx`` shares (``_NEVER``: no
        change) for a fixed schedule, None for drawn ones.
        """
        if isinstance(schedule, ModelSchedule):
            rows, ch = self._fixed_schedule(schedule)
            self._set_fixed_schedule(idx, rows, ch)
            return ch[0] if ch else _NEVER
        elif type(schedule) is RandomChangeSampler:
            self._draw_random_changes(idx, schedule)
        else:
            tables, changes = [], []
            for _ in range(len(idx)):
                drawn = self._config.draw_schedule(schedule, self.np_random)
                rows, ch = self._schedule_rows(drawn)
                tables.append(rows)
                changes.append(ch)
            self._set_schedules(idx, tables, changes)
        return None

    def _reset_references(self, idx: np.ndarray, reference: Any) -> None:
        """Where envs ``idx`` read this episode's reference (a random one drawn)."""
        if not reference.random:
            base = self._shared_ref_row(reference) * self._row
            if self._uniform_ref == base:  # every env reads it already
                return
            self._ref_base[idx] = base
            self._ref_stride[idx] = 1
            self._own_ref[idx] = False
            self._uniform_ref = base if len(idx) == self.num_envs else None
            return
        self._uniform_ref = None
        L, N = self._length, self.num_envs
        if not self._ref_env_block:
            self._relayout_refs(self._ref_shared_rows, True)
        values = np.array(
            [reference.sample(L, self.dt, self.np_random) for _ in range(len(idx))]
        )
        start = self._ref_shared_rows * self._row
        # Rows of the time-major block are samples, columns are envs.
        cells = start + np.arange(L)[:, None] * N + idx
        self._fill_refs(cells, values.T)
        self._ref_base[idx] = start + idx
        self._ref_stride[idx] = N
        self._own_ref[idx] = True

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
        # Envs idx are at sample 0. A reset of every env (reset()) puts them in lock
        # step and the next truncation max_steps away; an autoreset (inside a step,
        # which has counted every other env past sample 0) leaves them out of lock
        # step, and it can only put the next truncation further off: the countdown
        # stays as it is (a step that finds it due recounts it).
        whole = len(idx) == self.num_envs
        if whole:
            self._update_due()
        self._same_k = whole
        if self._uniform_ref is not None:
            own = 0
            same_row = True
        else:
            base = self._ref_base
            own = int(_count(self._own_ref))
            same_row = own == 0 and bool((base == base[0]).all())
        self._lockstep = self._same_k and same_row
        self._unit_stride = own == 0

    def _update_due(self) -> None:
        limit = self.max_steps
        if self.max_episode_steps is not None:
            limit = min(limit, self.max_episode_steps)
        self._due = limit - int(self._steps.max())

    def _schedule_events(self, idx: np.ndarray) -> None:
        """File the next change of envs ``idx`` under the clock value it falls due."""
        nc = self._next_change[idx]
        pending = nc != _NEVER
        if not pending.any():
            return
        idx = idx[pending]
        due = (self._clock - self._steps[idx]) + nc[pending]
        if due.min() == due.max():  # one group (a fixed schedule's autoresets)
            self._change_events.setdefault(int(due[0]), []).append(idx)
            return
        # Many groups (drawn change times): a dict entry per env costs more than one
        # comparison over all envs per step.
        self._due_at[idx] = due
        self._due_filed = True

    def _draw_random_changes(
        self, idx: np.ndarray, sampler: RandomChangeSampler
    ) -> None:
        """RandomChangeSampler's schedules of envs ``idx``, drawn from ``np_random``.

        Its own draw (``sampler.draw``: three doubles, mapped by
        ``sampler.from_uniforms``) for every env at once.
        """
        x = self.np_random.random((len(idx), 3))
        times, alpha, gain = sampler.from_uniforms(x[:, 0], x[:, 1:2], x[:, 2:3])
        end = self.max_steps * self.dt
        outside = ~((times > 0.0) & (times < end))
        if _count(outside):
            t = float(times[np.flatnonzero(outside)[0]])
            raise ValueError(f"change time {t} s lies outside the episode (0, {end}) s")
        H = sampler.nominal
        A, B = sampler.changed_polynomials(alpha, gain)
        n, na = len(idx), self.na
        width = max(2, self._table.shape[1])
        if width > self._table.shape[1]:
            self._widen_tables(width)
        table = np.zeros((n, width, na + self.nb))
        table[:, 0, :na] = H.A[1:]
        table[:, 0, na:] = H.B[1:]
        table[:, 1, :na] = A[:, 1:]
        table[:, 1, na:] = B[:, 1:]
        changes = np.full((n, width), _NEVER, dtype=np.int64)
        changes[:, 0] = sample_index(times, H.dt)
        self._table[idx] = table
        self._changes[idx] = changes
        self._uniform_table = None
        self._start_entries(idx)

    def _widen_tables(self, width: int) -> None:
        N = self.num_envs
        table = np.zeros((N, width, self.na + self.nb))
        table[:, : self._table.shape[1]] = self._table
        ch = np.full((N, width), _NEVER, dtype=np.int64)
        ch[:, : self._changes.shape[1]] = self._changes
        self._table, self._changes = table, ch
        self._uniform_table = None

    def _set_schedules(
        self, idx: np.ndarray, tables: list[np.ndarray], changes: list[list[int]]
    ) -> None:
        width = max(len(t) for t in tables)
        if width > self._table.shape[1]:
            self._widen_tables(width)
        width = self._table.shape[1]
        t_arr = np.zeros((len(idx), width, self.na + self.nb))
        c_arr = np.full((len(idx), width), _NEVER, dtype=np.int64)
        for j, (t, c) in enumerate(zip(tables, changes, strict=True)):
            t_arr[j, : len(t)] = t
            c_arr[j, : len(c)] = c
        self._table[idx] = t_arr
        self._changes[idx] = c_arr
        self._uniform_table = None
        self._start_entries(idx)

    def _set_fixed_schedule(
        self, idx: np.ndarray, rows: np.ndarray, changes: list[int]
    ) -> None:
        """One schedule for every env of ``idx``: ``_set_schedules`` without a loop.

        When every env's table holds it already (the autoresets of a fixed
        schedule), only the envs whose parameters moved on are written back.
        """
        if self._uniform_table is not rows:
            if len(rows) > self._table.shape[1]:
                self._widen_tables(len(rows))
            self._table[idx, : len(rows)] = rows
            self._table[idx, len(rows) :] = 0.0
            self._changes[idx] = _NEVER
            self._changes[idx, : len(changes)] = changes
            whole = len(idx) == self.num_envs
            self._uniform_table = rows if whole else None
            self._all_first = whole
        elif self._all_first:
            return  # no env has left its first entry: nothing moved
        elif len(idx):
            # With this table in every env, an env is on its first entry exactly
            # when its next change is the first change sample (the change samples
            # are sorted, and an advance moves past the samples reached).
            first = rows[0]
            if changes:
                moved = idx[self._next_change[idx] != changes[0]]
                self._next_change[idx] = changes[0]
            else:
                moved = idx[:0]
            if moved.size:
                self._coef[:, moved] = first[:, None]
                self._theta_rows[moved] = first
                self._coefficients_written()
            return
        self._start_entries(idx)

    def _start_entries(self, idx: np.ndarray) -> None:
        first = self._table[idx, 0]
        self._coef[:, idx] = first.T
        self._theta_rows[idx] = first
        self._coefficients_written()
        self._next_change[idx] = self._changes[idx, 0]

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
        skip = (
            self._prev_done
            if self._prev_any_done and self.autoreset_mode == AutoresetMode.NEXT_STEP
            else None
        )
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
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            return self._end_next_step(rk, r, out)
        return self._end_same_step(rk, r, out)

    def _change_due(self, k: np.ndarray) -> None:
        """Bring in the models whose change falls due at this step (``k``: samples)."""
        self._clock += 1
        events = self._change_events.pop(self._clock, None)
        if self._due_filed:
            filed = np.flatnonzero(self._due_at == self._clock)
            if filed.size:
                events = [filed] if events is None else [*events, filed]
        if events is not None:
            # The model producing y(k) comes into force at its change sample. Envs
            # reset since they were filed have another next change: not theirs.
            # One group (flatnonzero's: sorted, unique) needs no np.unique.
            idx = events[0] if len(events) == 1 else np.unique(np.concatenate(events))
            idx = idx[self._next_change[idx] <= k[idx]]
            if idx.size:
                self._advance_schedules(idx, k)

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

    def _arx_coefficients(self) -> tuple[Any, Any]:
        """The ``(a, b)`` arguments of :func:`arx_output` for the coefficients now.

        Floats when every env has the same coefficients (bit for bit: the fixed
        schedule's envs before and after the change), so that each product reads
        one array instead of two; else the rows of ``_coef``. Found again after
        every write of ``_coef`` (once per change or reset of an env past one).
        """
        coef, na = self._coef, self.na
        if self._shared_coefficients():
            first = coef[:, 0].tolist()
            return first[:na], first[na:]
        return coef[:na], coef[na:]

    def _coefficients_written(self) -> None:
        """``_coef`` changed: what is derived from it is found again when needed."""
        self._theta_info = self._arx_coef = None

    def _shared_coefficients(self) -> bool:
        """Whether every env's coefficients are env 0's, bit for bit."""
        bits = self._coef.view(np.int64)
        return bool(_count(bits == bits[:, :1]) == bits.size)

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
        if self._same_k:
            return y + self._noise[int(k[0])]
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
        self, rk: np.ndarray | None, r: np.ndarray, out: _StepResult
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
            if (
                rk is None
                or self._lockstep
                or self._ref_flat is not flat
                or (rk is self._steps and self._uniform_ref != shared)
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

    def _end_same_step(
        self, rk: np.ndarray | None, r: np.ndarray, out: _StepResult
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Same-step autoreset: reset the envs that end now; the last step in info."""
        reward, terminated, truncated, reason, any_done = out[:5]
        info = self._info(r, reason, terminated)
        obs = self._observe(rk)
        if not any_done:
            return obs, reward, terminated, truncated, info
        done = terminated | truncated
        idx = np.flatnonzero(done)
        final_obs = np.full(self.num_envs, None, dtype=object)
        for i in idx.tolist():
            final_obs[i] = obs[i].copy()
        final_info = _final_info(info, idx)
        # Reset into fresh arrays: this step's belong to final_info.
        if self._cost is not None:  # the reset envs report no cost, as single envs
            self._cost = self._cost.copy()
            self._cost[idx] = 0.0
            self._cost_mask = ~done
        self._position, self._measured = self._position.copy(), self._measured.copy()
        self._voltage, self._saturated = self._voltage.copy(), self._saturated.copy()
        config = self._config
        self._reset_envs(idx, config.default_schedule, config.default_reference)
        rk = self._ref_index()
        info = self._info(self._reference_now(rk), None)
        info["final_obs"] = final_obs
        info["_final_obs"] = done.copy()
        info["final_info"] = final_info
        info["_final_info"] = done
        return self._observe(rk), reward, terminated, truncated, info

    def _ref_index(self) -> np.ndarray | None:
        """Flat index of every env's current reference sample (a scratch buffer).

        None in lock step: one reference row and one sample index for all envs, as
        after a common reset with a deterministic reference. While every env reads
        one shared row (``_uniform_ref``), the step counter itself: an index into
        that row (see :meth:`_ref_tables`), with no arithmetic.
        """
        if self._lockstep:
            return None
        if self._uniform_ref is not None:
            return self._steps
        if self._unit_stride:
            return np.add(self._ref_base, self._steps, out=self._rk)
        rk = np.multiply(self._steps, self._ref_stride, out=self._rk)
        rk += self._ref_base
        return rk

    def _ref_tables(self, rk: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The reference and observation-entry tables that ``rk`` indexes.

        The whole tables, or from the shared row on when ``rk`` is the step counter.
        """
        if rk is self._steps:
            at = self._uniform_ref
            return self._ref_flat[at:], self._ref_obs_flat[at:]
        return self._ref_flat, self._ref_obs_flat

    def _reference_now(self, rk: np.ndarray | None) -> np.ndarray:
        """Every env's reference at its current sample (fresh).

        ``rk`` from :meth:`_ref_index` (None: in lock step, one value broadcast).
        """
        if rk is None:
            out = np.empty(self.num_envs)
            out.fill(self._ref_flat[int(self._ref_base[0] + self._steps[0])])
            return out
        return self._ref_tables(rk)[0].take(rk, mode="clip")

    def _observe(self, rk: np.ndarray | None) -> np.ndarray:
        """A fresh observation batch, written once: shape (N, D), Fortran order.

        ``rk`` as for :meth:`_reference_now`.
        """
        h, p = self._history, self._preview
        out = np.empty((self.observation_layout.size, self.num_envs), self._obs_dtype)
        if rk is None:
            ref_obs = self._ref_obs_flat
            at = int(self._ref_base[0] + self._steps[0])
            out[0] = ref_obs[at]
            for i in range(p):
                out[1 + 2 * h + i] = ref_obs[at + 1 + i]
        else:
            ref_obs = self._ref_tables(rk)[1]
            ref_obs.take(rk, out=out[0], mode="clip")
            for i in range(p):
                ahead = (
                    rk + (1 + i)
                    if self._unit_stride
                    else rk + (1 + i) * self._ref_stride
                )
                ref_obs.take(ahead, out=out[1 + 2 * h + i], mode="clip")
        w = self._hist_row
        out[1 : 1 + h] = self._obs_hist[w : w + h, 0]
        out[1 + h : 1 + 2 * h] = self._obs_hist[w : w + h, 1]
        # The transpose, as CartPoleVectorEnv's ``state.T.astype``.
        return out.T

    def _advance_schedules(self, idx: np.ndarray, k: np.ndarray) -> None:
        """Envs ``idx`` move to the schedule entry in force at their sample ``k``."""
        self._all_first = False
        entry = entry_at(self._changes[idx], k[idx])  # several may fall on one sample
        rows = self._table[idx, entry]
        self._coef[:, idx] = rows.T
        self._theta_rows[idx] = rows
        self._coefficients_written()
        self._next_change[idx] = self._changes[idx, entry]
        self._schedule_events(idx)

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
        time: np.ndarray
        if self._lockstep:
            time = np.empty(self.num_envs)
            time.fill(int(self._steps[0]) * self.dt)
        else:
            time = self._steps * self.dt
        info: dict[str, Any] = {
            "time": time,
            "reference": reference,
            "position": self._position,
            "measured_position": self._measured,
            "valve_voltage": self._voltage,
            "saturated": self._saturated,
            "theta": theta,
        }
        for key in _MASK_KEYS:
            info[key] = true.copy()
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

    def close_extras(self, **kwargs: Any) -> None:
        """Nothing to release."""
