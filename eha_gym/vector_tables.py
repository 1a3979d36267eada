"""The per-env episode tables of :class:`~eha_gym.vector_env.EHAVectorEnv`.

What each env's episode is, laid out for the batched step: the schedule (the
coefficients of each entry, the samples at which the entries start, the clock
values at which each env's next change falls due) and the reference (shared rows
for deterministic references, a time-major block for drawn ones). Resets write
them (drawing from the env's ``np_random`` what is random); a step reads the
coefficients and references in force.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from eha_gym.core.config import OBS_BOUND, POSITION_SCALE, EnvConfig
from eha_gym.core.models import ModelSchedule, RandomChangeSampler
from eha_gym.core.task import entry_at, sample_index

__all__ = ["EpisodeTables"]

#: Sample index standing for "no further change".
_NEVER = np.iinfo(np.int64).max
_count = np.count_nonzero


class EpisodeTables:
    """The schedule and reference tables of N envs (a base of ``EHAVectorEnv``).

    The env provides the attributes annotated here; :meth:`_init_schedules` and
    :meth:`_init_references` lay the empty tables out.
    """

    num_envs: int
    na: int
    nb: int
    dt: float
    max_steps: int
    _config: EnvConfig
    _preview: int
    _obs_dtype: Any
    _steps: np.ndarray
    np_random: np.random.Generator

    # ------------------------------------------------------------------ schedules
    def _init_schedules(self) -> None:
        N = self.num_envs
        self._coef = np.zeros((self.na + self.nb, N))
        # info["theta"]: read-only, rebuilt when some env's parameters change.
        self._theta_info: np.ndarray | None = None
        self._theta_rows = np.zeros((N, self.na + self.nb))  # _coef.T, C order
        # The (a, b) that arx_output gets (see _arx_coefficients; None: to find).
        self._arx_coef: tuple[Any, Any] | None = None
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
        # The envs whose next change falls due at each value of the step clock (so
        # that a step tests only those).
        self._clock = 0
        self._change_events: dict[int, list[np.ndarray]] = {}
        # Envs filed one by one (drawn change times: ~one clock value per env) keep
        # the clock value of their next change here instead (-1: none filed); a step
        # tests them all with one comparison once any was filed.
        self._due_at = np.full(N, -1, dtype=np.int64)
        self._due_filed = False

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

    def _coefficients_written(self) -> None:
        """``_coef`` changed: what is derived from it is found again when needed."""
        self._theta_info = self._arx_coef = None

    def _arx_coefficients(self) -> tuple[Any, Any]:
        """The ``(a, b)`` arguments of :func:`arx_output` for the coefficients now.

        Floats when every env has the same coefficients (bit for bit: the fixed
        schedule's envs before and after the change), so that each product reads
        one array instead of two; else the rows of ``_coef``. Found again after
        every write of ``_coef`` (once per change or reset of an env past one).
        """
        coef, na = self._coef, self.na
        bits = coef.view(np.int64)
        if _count(bits == bits[:, :1]) == bits.size:
            first = coef[:, 0].tolist()
            return first[:na], first[na:]
        return coef[:na], coef[na:]

    # ------------------------------------------------------------------ references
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
        self._unit_stride = True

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

    def _ref_index(self) -> np.ndarray:
        """Flat index of every env's current reference sample (a scratch buffer).

        While every env reads one shared row (``_uniform_ref``), the step counter
        itself: an index into that row (see :meth:`_ref_tables`), with no arithmetic.
        """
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

    def _reference_now(self, rk: np.ndarray) -> np.ndarray:
        """Every env's reference at its current sample (fresh); ``rk``: _ref_index's."""
        return self._ref_tables(rk)[0].take(rk, mode="clip")
