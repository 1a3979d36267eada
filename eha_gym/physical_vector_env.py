"""HydraulicVectorEnv: the native vector env of the physical rig (``EHA-Physical-v1``).

The rig's loop is compiled where numba is installed (:mod:`eha_gym.core.jit`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from eha_gym.core import hydraulic_physics as physics
from eha_gym.core import hydraulics as hyd
from eha_gym.core.config import OBS_BOUND, POSITION_SCALE, PhysicalSchedule
from eha_gym.vector_env import _NEVER, EHAVectorEnv

__all__ = ["HydraulicVectorEnv"]


class HydraulicVectorEnv(EHAVectorEnv):
    r"""``num_envs`` independent copies of ``EHA-Physical-v1``, batched.

    What :class:`~eha_gym.vector_env.EHAVectorEnv` specifies (spaces, autoreset,
    seeding, batched info) holds; the plant of every env is the rig of
    :mod:`eha_gym.core.hydraulics`, starting at the single plant's initial state,
    and ``info["theta"]`` is the reference ARX model of the parameters in force,
    as in the single env. Every rig is advanced by
    :func:`~eha_gym.core.hydraulics.step_rows`, the period of the single env's
    :class:`~eha_gym.core.hydraulics.HydraulicPlant` row by row, with the
    coefficients the single plant has in force at each sample (a step or a drift
    of any parameter, blended as the plant blends them), so env ``i``'s plant is its
    single env's bit for bit. Besides:

    - the plant's own episode ends: an end-stop impact faster than
      ``max_impact_velocity`` or a chamber above ``pressure_rating`` terminates the
      env (``termination_reason`` ``"end_stop_impact"`` / ``"overpressure"``, the
      reward that of the single env's failed step);
    - the position sensor (anti-aliasing filter, gain, bias, drift, resolution)
      turns ``y + noise`` into ``info["measured_position"]`` and the observation,
      as :meth:`HydraulicPlant.measure` does;
    - ``info`` adds the single env's ``state_info`` per env: ``velocity`` [m/s],
      ``pressure_a``, ``pressure_b``, ``load_pressure`` [Pa], ``spool_position``
      and ``filtered_position`` [m].

    ``gym.make_vec("EHA-Physical-v1", num_envs=N)`` builds it.

    Parameters
    ----------
    num_envs, max_episode_steps, autoreset_mode, render_mode
        As :class:`~eha_gym.vector_env.EHAVectorEnv`'s.
    **env_kwargs
        The single env's keyword arguments, with ``plant="physical"`` (the default
        here).

    Raises
    ------
    ValueError
        For another plant, and what EHAVectorEnv rejects.

    Notes
    -----
    The state rows of the envs whose state became non-finite are kept, and those
    envs terminate with ``"non_finite"``, as the single plant's FloatingPointError
    does.

    Examples
    --------
    >>> import numpy as np
    >>> from gymnasium import make_vec
    >>> import eha_gym  # registers the ids
    >>> envs = make_vec("EHA-Physical-v1", 2, vectorization_mode="vector_entry_point")
    >>> obs, info = envs.reset(seed=0)
    >>> obs.shape, info["position"].tolist()
    ((2, 9), [0.075, 0.075])
    >>> obs, *_, info = envs.step(np.full((2, 1), 0.1, np.float32))
    >>> bool((info["position"] > 0.075).all()), info["pressure_a"].shape
    (True, (2,))
    >>> for _ in range(10):  # full voltage drives the rod into its top stop
    ...     *_, terminated, _, info = envs.step(np.ones((2, 1), np.float32))
    ...     if terminated.any():
    ...         break
    >>> info["termination_reason"].tolist()
    ['end_stop_impact', 'end_stop_impact']
    """

    _PLANT = "physical"

    def _init_streams(self) -> None:
        # (the last of EHAVectorEnv.__init__'s steps, with the config resolved)
        super()._init_streams()
        N = self.num_envs
        # Parameter sets (one per schedule spec seen), per env the one it runs, and
        # the initial state of each set.
        self._psets: list[tuple[Any, ...]] = []
        self._pset_of: dict[int, tuple[PhysicalSchedule, int]] = {}
        self._x0: list[np.ndarray] = []
        self._substeps = 1
        self._pset = np.zeros(N, dtype=np.intp)
        self._x = np.zeros((N, hyd.NX))
        # Per sample index k (0 .. max_steps + 1: a finished env steps once more
        # before its next-step autoreset) and parameter set, the record of the
        # coefficients the single plant has in force: _gkey[pset, k]. A record is
        # an entry of a schedule, or a sample inside a drift.
        self._kmax = self.max_steps + 1
        self._const_rows: list[np.ndarray] = []  # the records' constants, as rows
        self._const_tab: np.ndarray | None = None  # (stacked when first needed)
        self._record_of: dict[tuple[int, str, int], int] = {}
        self._gkey = np.zeros((0, self._kmax + 1), dtype=np.intp)
        self._sensor_tab = np.zeros((0, 4))  # gain, bias, drift, resolution
        self._limit_tab = np.zeros((0, 2))  # max_impact_velocity, pressure_rating
        self._area_tab = np.zeros((0, 2))  # annulus, piston area (load pressure)
        self._p0: list[np.ndarray] = []
        self._h = self.dt
        self._press = np.zeros((N, 2))  # chamber pressures of the state, Pa
        self._key = np.zeros(N, dtype=np.intp)  # the records of this step
        self._fail: np.ndarray | None = None  # failure reasons of this step

    # ------------------------------------------------------------------ reset
    def _register(self, spec: PhysicalSchedule) -> int:
        """The index of ``spec``'s parameter set (its records built once per spec)."""
        cached = self._pset_of.get(id(spec))
        if cached is not None and cached[0] is spec:
            return cached[1]
        plant = hyd.HydraulicPlant(  # as EHAEnv builds it
            spec.entries, dt=self.dt, substeps=spec.substeps
        )
        i = len(self._psets)
        self._psets.append(tuple(p for _, p, *_ in spec.entries))
        self._x0.append(plant.state)
        self._p0.append(np.array(plant.initial_pressures))
        self._substeps, self._h = plant.substeps, plant.dt / plant.substeps
        sched = plant.schedule
        keys = []
        for k in range(self._kmax + 1):
            # HydraulicPlant.step's constants for sample k (reset: entry 0)
            j, cv, drifting = plant.constants_at(k)
            tag = (i, "drift", k) if drifting else (i, "entry", j)
            rid = self._record_of.get(tag)
            if rid is None:
                rid = self._add_record(cv, sched[j][1])
                self._record_of[tag] = rid
            keys.append(rid)
        self._gkey = np.vstack([self._gkey, np.array(keys, dtype=np.intp)])
        self._pset_of[id(spec)] = (spec, i)
        return i

    def _add_record(self, cv: tuple[Any, Any, Any], params: Any) -> int:
        """File the constants ``cv`` (coefficients, valve, sensor) of ``params``."""
        c, vl, sn = cv
        self._const_rows.append(physics.table([(c, vl)])[0])  # step_rows' layout
        self._const_tab = None
        self._sensor_tab = np.vstack([self._sensor_tab, np.array(sn, dtype=float)])
        limits = [params.max_impact_velocity, params.pressure_rating]
        self._limit_tab = np.vstack([self._limit_tab, limits])
        areas = [params.annulus_area, params.piston_area]
        self._area_tab = np.vstack([self._area_tab, areas])
        return len(self._const_rows) - 1

    def _reset_schedules(self, idx: np.ndarray, schedule: Any) -> int | None:
        """The reference ARX tables (``info["theta"]``) and the parameter sets.

        ``schedule``: a PhysicalSchedule (what ``EnvConfig`` resolves one to).
        """
        i = self._register(schedule)
        self._pset[idx] = i
        self._x[idx] = self._x0[i]
        self._press[idx] = self._p0[i]
        rows, ch = self._fixed_schedule(schedule.models)
        self._set_fixed_schedule(idx, rows, ch)
        return ch[0] if ch else _NEVER

    def _reset_state(
        self, idx: np.ndarray, ym: np.ndarray, first_change: int | None = None
    ) -> None:
        """At rest at the initial position ``y0``: past positions ``y0`` (scaled).

        ``ym`` is the reset's measurement noise of envs ``idx``.
        """
        y0 = self._x[idx, 0]
        # The sensor's reading at reset (the step counts are not reset yet).
        measured = self._reading(y0 + ym, self._gkey[self._pset[idx], 0], 0, idx)
        super()._reset_state(idx, measured, first_change)
        w = self._hist_row
        scaled = np.clip(y0 * (1.0 / POSITION_SCALE), -OBS_BOUND, OBS_BOUND)
        self._obs_hist[w + 1 : w + self._depth, 0, idx] = scaled
        # the newest row: the measured y0 (+ noise), as EHAEnv's (clipped) entry
        self._obs_hist[w, 0, idx] = np.clip(
            measured * (1.0 / POSITION_SCALE), -OBS_BOUND, OBS_BOUND
        )
        self._position[idx] = y0

    def _records_now(self) -> np.ndarray:
        """Every env's record at its current sample index."""
        k = np.minimum(self._steps, self._kmax)
        if self._gkey.shape[0] == 1:
            return self._gkey[0].take(k)
        return self._gkey[self._pset, k]

    def _reading(
        self, noisy: np.ndarray, key: np.ndarray, k: Any, rows: Any = slice(None)
    ) -> np.ndarray:
        """:meth:`HydraulicPlant.measure` of the envs ``rows``, of ``noisy = y + n``."""
        gain, bias, drift, q = self._sensor_tab[key].T
        x = self._x[rows]
        y_f = x[:, 6] + (noisy - x[:, 0])
        ym = gain * y_f + bias + drift * k * self.dt
        with np.errstate(all="ignore"):  # q = 0: not rounded
            rounded = q * np.floor(ym / np.where(q > 0.0, q, 1.0) + 0.5)
        return np.where(q > 0.0, rounded, ym)

    # ------------------------------------------------------------------ step
    def _plant_output(self, w: int, u: np.ndarray) -> np.ndarray:
        """Advance every rig one period under ``u(k-1)``; ``y(k)`` (NaN if failed).

        As :meth:`HydraulicPlant.step`: a non-finite new state is not taken (the
        env terminates with ``"non_finite"``); a finite one is, and then an impact
        or an overpressure ends the episode with that reason.
        """
        key = self._key = self._records_now()
        tab = self._const_tab
        if tab is None:  # the records' constants, one row each (table's)
            tab = self._const_tab = np.ascontiguousarray(self._const_rows, np.float64)
        new, impact, peak, press = hyd.step_rows(
            tab, key, self._x, u, self._substeps, self._h
        )
        N = self.num_envs
        x = self._x
        pa, pb = press[:, 0], press[:, 1]
        ok = np.isfinite(new[:, 0] + new[:, 1] + new[:, 2] + new[:, 3])
        limits = self._limit_tab[key]
        hit = impact > limits[:, 0]
        over = np.maximum(np.maximum(pa, pb), peak) > limits[:, 1]
        failed = ok & (hit | over)
        y = new[:, 0].copy()
        self._fail = None
        if int(np.count_nonzero(ok)) < N:
            bad = ~ok
            new[bad] = x[bad]  # the non-finite plants keep their state
            y[bad] = np.nan
            self._press[ok, 0], self._press[ok, 1] = pa[ok], pb[ok]
        else:
            self._press = np.stack([pa, pb], axis=1)
        if int(np.count_nonzero(failed)):
            y[failed] = np.nan
            fail = np.empty(N, dtype=object)
            fail[failed & over] = "overpressure"
            fail[failed & hit] = "end_stop_impact"  # checked first by the plant
            self._fail = fail
        self._x = new
        self._plant_hist[w, 1] = u
        self._plant_hist[w, 0] = y
        return y

    def _measure(self, y: np.ndarray, k: np.ndarray) -> np.ndarray:
        """The sensor's reading of ``y + noise(k)`` (fresh)."""
        return self._reading(super()._measure(y, k), self._key, k)

    def _termination_reasons(
        self, terminated: np.ndarray, finite: np.ndarray | None
    ) -> np.ndarray:
        reason = super()._termination_reasons(terminated, finite)
        if self._fail is not None:
            rows = terminated & (self._fail != None)  # noqa: E711 (elementwise)
            reason[rows] = self._fail[rows]
        return reason

    def _plant_info(self, info: dict[str, Any]) -> None:
        """The plant state of every env, as the single env's ``state_info``."""
        cols = self._x.T.copy()  # fresh: the state rows are written at resets
        pa, pb = self._press.T.copy()
        areas = self._area_tab[self._records_now()]
        values = {
            "position": cols[0],
            "velocity": cols[1],
            "pressure_a": pa,
            "pressure_b": pb,
            "load_pressure": pa - pb * areas[:, 0] / areas[:, 1],
            "spool_position": cols[4],
            "filtered_position": cols[6],
        }
        for key, value in values.items():
            info[key] = value
            info[f"_{key}"] = self._all_true.copy()
