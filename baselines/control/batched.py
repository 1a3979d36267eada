"""Batched scripted controllers: one ``predict`` call acts on N envs.

:class:`BatchedFixedPolePlacementController`, :class:`BatchedOracleController` and
:class:`BatchedSelfTuningController` are the controllers of
:mod:`baselines.control.controllers` vectorised over a leading env axis:
``predict`` takes observations of shape ``(N, n_obs)`` (from
:class:`eha_gym.vector_env.EHAVectorEnv`, an SB3 ``VecEnv`` or N single envs) and
returns actions of shape ``(N, 1)``, row ``i`` equal to what a single controller fed
row ``i`` alone would return (bit for bit, but for the 6x6 solves of integral action,
where numpy's and scipy's LAPACK builds differ by rounding, ~1e-16).
``episode_start`` (shape ``(N,)``) resets the rows whose episode starts.

Each algorithm is the single controllers' own, run on arrays: the state is kept in
columns (coefficient index first, env index last), so the kernels written once for
floats and arrays run unchanged on rows of N envs: the RST law
(:func:`baselines.design.pole_placement.rst_step`), the RLS step
:func:`~baselines.estimation.rls.rls_step6`,
the re-design (:class:`baselines.design.sylvester.SylvesterDesigner`, a stack of
Sylvester systems) and the innovation detector
(:class:`baselines.estimation.change_detection.BatchedInnovationDetector`, re-exported
here).

Examples
--------
>>> import gymnasium as gym
>>> import numpy as np
>>> import eha_gym
>>> envs = gym.make_vec("EHA-v0", num_envs=4, vectorization_mode="vector_entry_point")
>>> ctrl = BatchedSelfTuningController(4, env=envs)
>>> obs, _ = envs.reset(seed=0)
>>> actions, _ = ctrl.predict(obs, episode_start=np.ones(4, dtype=bool))
>>> actions.shape
(4, 1)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from baselines.control.controllers import (
    DesignEvent,
    FixedPolePlacementController,
    OracleController,
    SelfTuningController,
    single_env,
)
from baselines.design.pole_placement import design_pole_placement, rst_step
from baselines.design.sylvester import BoolArray, FloatArray, SylvesterDesigner
from baselines.estimation.change_detection import BatchedInnovationDetector
from baselines.estimation.rls import (
    UPPER6,
    BatchedRecursiveLeastSquares,
    DeferredStateMixin,
    rls_step6,
)
from baselines.estimation.robust_detection import BatchedRobustCusumDetector
from eha_gym.core.models import ARXModel, ModelSchedule, paper_schedule
from eha_gym.env import ObservationLayout

__all__ = [
    "BatchedFixedPolePlacementController",
    "BatchedOracleController",
    "BatchedSelfTuningController",
    "BatchedInnovationDetector",
]

#: "Never": a sample index far in the future (changes).
_NEVER = 1 << 60
#: P's upper triangle (UPPER6) as index arrays, and its mirror image.
_IU6 = (np.array([i for i, _ in UPPER6]), np.array([j for _, j in UPPER6]))
_IL6 = (_IU6[1], _IU6[0])


def _check_n_envs(n_envs: int) -> int:
    if isinstance(n_envs, bool) or int(n_envs) != n_envs or int(n_envs) < 1:
        raise ValueError(f"n_envs must be an integer >= 1, got {n_envs!r}")
    return int(n_envs)


class _BatchedRSTPolicy:
    """Shared machinery: observation parsing, the RST law on columns, ``predict``.

    The law is :func:`baselines.design.pole_placement.rst_step` itself, on columns:
    ``F[i]``, ``G[j]``, ``y[j]``, ``u[i]`` and ``v[i]`` are arrays of shape (N,), so
    every row gets the single controller's operations in the same order; a
    non-finite command is replaced by 0 (as the single controllers do).
    """

    def __init__(self, n_envs: int, proto: Any) -> None:
        self.n_envs = _check_n_envs(n_envs)
        self.layout: ObservationLayout = proto.layout
        self.u_max: float = proto.u_max
        self.T: FloatArray = proto.T
        self.integral: bool = proto.integral
        self._scale = self.layout.position_scale
        self._pos = self.layout.position
        self._act_sl = self.layout.action
        N = self.n_envs
        self._k = np.zeros(N, dtype=np.int64)
        F, G, _ = proto.law
        self._nF, self._nG = len(F), len(G)
        self._A_aw: tuple[float, ...] = tuple(proto.observer)
        # Columns: coefficient index first, env last.
        self._F = np.empty((self._nF, N))
        self._G = np.empty((self._nG, N))
        self._Kf = np.empty(N)
        self._v_hist = np.zeros((self._nF - 1, N))

    def _set_rows(
        self, rows: Any, F: Sequence[Any], G: Sequence[Any], Kf: ArrayLike
    ) -> None:
        """Set the law of ``rows``: F, G sequences of columns (or floats), Kf."""
        for i in range(self._nF):
            self._F[i, rows] = F[i]
        for j in range(self._nG):
            self._G[j, rows] = G[j]
        self._Kf[rows] = Kf

    def _law(self, r: FloatArray, y: FloatArray, u: FloatArray) -> FloatArray:
        vh = self._v_hist
        u_out, v = rst_step(
            self._F,
            self._G,
            self._Kf,
            r,
            y,
            u,
            vh,
            u_max=self.u_max,
            A_aw=self._A_aw,
        )
        bad = ~np.isfinite(u_out)
        if bad.any():
            u_out[bad] = 0.0
            v = v.copy()
            v[bad] = 0.0
        if self._nF > 1:
            vh[1:] = vh[:-1]
            vh[0] = v
        return np.asarray(u_out)

    def _parse(self, obs: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``r``, ``y`` columns ``[y(k), y(k-1), ...]`` [m], ``u`` columns [V]."""
        cols = np.ascontiguousarray(obs.T)
        s = self._scale
        return cols[0] * s, cols[self._pos] * s, cols[self._act_sl] * self.u_max

    def reset(self, mask: ArrayLike | None = None) -> None:
        """Forget the episode of the rows in ``mask`` (default: all rows).

        Parameters
        ----------
        mask : array_like of bool, shape (N,), optional
            Rows to reset.

        Raises
        ------
        ValueError
            If ``mask`` is not a boolean array of shape ``(N,)``.
        """
        rows = self._mask(mask)
        self._k[rows] = 0
        self._v_hist[:, rows] = 0.0
        self._reset_rows(rows)

    def _reset_rows(self, rows: BoolArray) -> None:
        pass

    def _mask(self, mask: ArrayLike | None) -> BoolArray:
        N = self.n_envs
        if mask is None:
            return np.ones(N, dtype=bool)
        m = np.asarray(mask)
        if m.shape != (N,) or m.dtype != np.bool_:
            raise ValueError(
                f"mask must be a boolean array of shape ({N},), got dtype {m.dtype} "
                f"and shape {m.shape}"
            )
        return m

    def _act(self, obs: FloatArray) -> FloatArray:  # pragma: no cover - abstract
        raise NotImplementedError

    def predict(
        self,
        observation: ArrayLike,
        state: Any = None,
        episode_start: ArrayLike | None = None,
        deterministic: bool = True,
    ) -> tuple[FloatArray, Any]:
        """SB3's signature: ``(actions, state)`` for a batch of observations.

        Parameters
        ----------
        observation : array_like, shape (N, n_obs)
            One observation per env (:class:`eha_gym.env.EHAEnv` layout).
        state : Any
            Returned unchanged (the controllers keep their own state).
        episode_start : array_like of bool, shape (N,), optional
            Rows whose episode starts with this observation: reset before acting.
        deterministic : bool
            Ignored (the controllers are deterministic).

        Returns
        -------
        actions : ndarray of float64, shape (N, 1)
            Valve commands as fractions of ``u_max``, in [-1, 1].
        state : Any
            ``state``.

        Raises
        ------
        ValueError
            If the observation has the wrong shape or is not finite.
        """
        obs = np.asarray(observation, dtype=np.float64)
        N, D = self.n_envs, self.layout.size
        if obs.shape != (N, D):
            raise ValueError(f"observation must have shape ({N}, {D}), got {obs.shape}")
        if not np.isfinite(obs).all():
            bad = np.flatnonzero(~np.isfinite(obs).all(axis=1))
            raise ValueError(f"observation must be finite; rows {bad.tolist()} are not")
        if episode_start is not None:
            es = np.asarray(episode_start).reshape(-1).astype(bool, copy=False)
            if es.shape != (N,):
                raise ValueError(
                    f"episode_start must have shape ({N},), got "
                    f"{np.shape(episode_start)}"
                )
            if es.any():
                self.reset(es)
        u = self._act(obs)
        self._k += 1
        return (u / self.u_max)[:, None], state


class BatchedFixedPolePlacementController(_BatchedRSTPolicy):
    """N copies of :class:`~baselines.control.controllers.FixedPolePlacementController`.

    Parameters
    ----------
    n_envs : int
        Number of envs N.
    model : ARXModel, optional
        Design model (default H).
    **kwargs
        As :class:`~baselines.control.controllers.FixedPolePlacementController`
        (``env`` may be a vector env).

    Examples
    --------
    >>> import numpy as np
    >>> ctrl = BatchedFixedPolePlacementController(2)
    >>> a, _ = ctrl.predict(np.zeros((2, 9)))
    >>> a.tolist()
    [[0.0], [0.0]]
    """

    def __init__(
        self, n_envs: int, model: ARXModel | None = None, **kwargs: Any
    ) -> None:
        if "env" in kwargs:
            kwargs["env"] = single_env(kwargs["env"])
        proto = FixedPolePlacementController(model, **kwargs)
        super().__init__(n_envs, proto)
        self.design = proto.design
        self._set_rows(slice(None), *proto.law)

    def _act(self, obs: FloatArray) -> FloatArray:
        return self._law(*self._parse(obs))


class BatchedOracleController(_BatchedRSTPolicy):
    """N copies of :class:`~baselines.control.controllers.OracleController`.

    Parameters
    ----------
    n_envs : int
        Number of envs N.
    schedules : ModelSchedule or sequence of ModelSchedule, optional
        The model schedule of every env (one for all, or one per env; default the
        paper's). Update it with :meth:`set_schedules` when an env's episode draws a
        new one (random scenarios): the native vector env does not expose its
        schedules.
    **kwargs
        As :class:`~baselines.control.controllers.FixedPolePlacementController`
        (``env``, ``T``, ``t1``, ``integral``, ``anti_windup``, ``u_max``, ``layout``).

    Notes
    -----
    At step k row i uses the design of the model that produces its sample k + 1, as
    the single oracle does. Designs are cached by model coefficients.
    """

    def __init__(
        self,
        n_envs: int,
        schedules: ModelSchedule | Sequence[ModelSchedule] | None = None,
        **kwargs: Any,
    ) -> None:
        if "env" in kwargs:
            kwargs["env"] = single_env(kwargs["env"])
        if schedules is None:
            first = paper_schedule()
        elif isinstance(schedules, ModelSchedule):
            first = schedules
        else:
            first = list(schedules)[0]
        proto = OracleController(schedule=first, **kwargs)
        super().__init__(n_envs, proto)
        self._cache: dict[
            bytes, tuple[tuple[float, ...], tuple[float, ...], float]
        ] = {}
        N = self.n_envs
        self._tables = np.zeros((N, 1, self._nF + self._nG + 1))
        self._changes = np.full((N, 1), _NEVER, dtype=np.int64)
        self._entry = np.zeros(N, dtype=np.int64)
        self.set_schedules(schedules if schedules is not None else paper_schedule())

    def _coefficients(self, m: ARXModel) -> tuple[float, ...]:
        key = m.A.tobytes() + b"|" + m.B.tobytes()
        hit = self._cache.get(key)
        if hit is None:
            d = design_pole_placement(m.A, m.B, self.T, integral=self.integral)
            F, G, Kf = d.control_law_coefficients()
            hit = (tuple(F), tuple(G), float(Kf))
            self._cache[key] = hit
        F, G, Kf = hit
        if len(F) != self._nF or len(G) != self._nG:
            raise ValueError(
                f"model {m} gives a design of another order (deg F = {len(F) - 1}, "
                f"deg G = {len(G) - 1}) than the first one's"
            )
        return (*F, *G, Kf)

    def set_schedules(
        self,
        schedules: ModelSchedule | Sequence[ModelSchedule],
        mask: ArrayLike | None = None,
    ) -> None:
        """Set the model schedule of the rows in ``mask`` (default: all rows).

        Parameters
        ----------
        schedules : ModelSchedule or sequence of ModelSchedule
            One schedule for all selected rows, or one per selected row (in row
            order).
        mask : array_like of bool, shape (N,), optional
            Rows to update. They restart at the schedule's first model.

        Raises
        ------
        ValueError
            If the number of schedules does not match the selected rows, or a model
            gives a design of another order.
        """
        rows = np.flatnonzero(self._mask(mask))
        if isinstance(schedules, ModelSchedule):
            per_row: list[ModelSchedule] = [schedules] * len(rows)
        else:
            per_row = list(schedules)
            if len(per_row) != len(rows):
                raise ValueError(
                    f"got {len(per_row)} schedules for {len(rows)} selected rows"
                )
        width = max(len(s.models) for s in per_row)
        if width > self._tables.shape[1]:
            N, E, C = self._tables.shape
            tables = np.zeros((N, width, C))
            tables[:, :E] = self._tables
            changes = np.full((N, width), _NEVER, dtype=np.int64)
            changes[:, :E] = self._changes
            self._tables, self._changes = tables, changes
        by_id: dict[int, tuple[FloatArray, list[int]]] = {}
        for row, sched in zip(rows.tolist(), per_row, strict=True):
            got = by_id.get(id(sched))
            if got is None:
                got = (
                    np.array([self._coefficients(m) for m in sched.models]),
                    list(sched.change_samples()),
                )
                by_id[id(sched)] = got
            table, ch = got
            self._tables[row, : len(table)] = table
            self._changes[row] = _NEVER
            self._changes[row, : len(ch)] = ch
        self._entry[rows] = 0
        self._load_entries(rows)

    def _load_entries(self, rows: Any) -> None:
        c = self._tables[rows, self._entry[rows]]
        nF, nG = self._nF, self._nG
        self._set_rows(rows, c[:, :nF].T, c[:, nF : nF + nG].T, c[:, nF + nG])

    def _reset_rows(self, rows: BoolArray) -> None:
        self._entry[rows] = 0
        self._load_entries(rows)

    def _act(self, obs: FloatArray) -> FloatArray:
        nxt = self._k + 1
        ar = np.arange(self.n_envs)
        width = self._changes.shape[1]
        while True:  # a loop: several changes may fall on one sample
            e = np.minimum(self._entry, width - 1)
            adv = (self._entry < width) & (nxt >= self._changes[ar, e])
            if not adv.any():
                break
            idx = np.flatnonzero(adv)
            self._entry[idx] += 1
            self._load_entries(idx)
        return self._law(*self._parse(obs))


class _BatchedControllerRLS(DeferredStateMixin, BatchedRecursiveLeastSquares):
    """:class:`BatchedRecursiveLeastSquares` with a masked step for the controller.

    `step` updates only the selected rows with the single controller's kernels
    (:func:`~baselines.estimation.rls.rls_step6`) run on columns: P's upper
    triangle as a (21, N) array, theta as (6, N). Between steps the state lives in
    those columns; every inherited method and property first writes it back into the
    arrays the base class works on. It returns ``phi' P phi`` (P before), for the
    detector. The plain algorithm with or without the trace guard and the robust
    clip takes the kernels; any other configuration runs `update` and restores the
    unselected rows.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.fast = self._p == 6 and self.settings.plain
        trace = self.settings.trace
        self._bound = self._max_trace if trace else np.full(self._N, np.inf)
        # A float, or one clip per row (the controller's change_error_clip).
        self.error_clip: Any = self.settings.error_clip
        self._cols: tuple[FloatArray, FloatArray] | None = None

    def _columns(self) -> tuple[FloatArray, FloatArray]:
        cols = self._cols
        if cols is None:
            cols = self._cols = (
                np.ascontiguousarray(self._P[:, _IU6[0], _IU6[1]].T),
                np.ascontiguousarray(self._theta.T),
            )
        return cols

    def _flush(self) -> None:
        cols = self._cols
        if cols is not None:
            Pc, tc = cols
            self._P[:, _IU6[0], _IU6[1]] = Pc.T
            self._P[:, _IL6[0], _IL6[1]] = Pc.T
            self._theta[:] = tc.T
            self._cols = None

    def estimate_columns(self, idx: NDArray[np.intp] | None = None) -> FloatArray:
        """The estimates of rows ``idx`` (default all) as columns, shape (6, m)."""
        tc = self._columns()[1] if self.fast else self._theta.T
        return tc.copy() if idx is None else tc[:, idx]

    def step(
        self, phi: FloatArray, y: FloatArray, rows: BoolArray
    ) -> tuple[FloatArray, FloatArray]:
        """Process one sample of the selected rows; return ``(eps, xi)`` over all rows.

        Parameters
        ----------
        phi : ndarray, shape (6, N)
            Regressors, as columns.
        y : ndarray, shape (N,)
            Measurements.
        rows : ndarray of bool, shape (N,)
            Rows to update (0 is returned for the others).

        Returns
        -------
        eps, xi : ndarray, shape (N,)
            A-priori errors and ``phi' P phi`` (P before the update).

        Raises
        ------
        ValueError
            As :meth:`BatchedRecursiveLeastSquares.update` (nothing changed then).
        """
        if not self.fast:
            return self._general_step(phi.T, y, rows)
        Pc, tc = self._columns()
        idx = np.flatnonzero(rows)
        full = idx.size == self._N
        sel: Any = slice(None) if full else idx
        P, th = list(Pc[:, sel]), list(tc[:, sel])
        yy = y[sel]
        eps, xi, th_new, P_new, _ = rls_step6(
            P,
            th,
            list(phi[:, sel]),
            yy,
            self._lambda[sel],
            self._bound[sel],
            self.error_clip
            if not isinstance(self.error_clip, np.ndarray)
            else self.error_clip[sel],
        )
        if not np.isfinite(eps).all():
            self._flush()
            self._raise_non_finite(phi.T[sel], yy)
        if th_new is None or P_new is None:
            raise ValueError(
                f"phi' P phi < 0 in rows {idx[~(xi >= 0.0)].tolist()}: the covariance "
                "is no longer positive definite in floating point (covariance "
                "windup): use a windup guard or reset the covariance"
            )
        self._n_updates += 1
        Pc[:, sel] = P_new
        tc[:, sel] = th_new
        if full:
            return eps, xi
        eps_all, xi_all = np.zeros(self._N), np.zeros(self._N)
        eps_all[idx], xi_all[idx] = eps, xi
        return eps_all, xi_all

    def _general_step(
        self, phi: FloatArray, y: FloatArray, rows: BoolArray
    ) -> tuple[FloatArray, FloatArray]:
        """`step` by `update` (any configuration); unselected rows restored."""
        theta0, P0, lam0 = self._theta.copy(), self._P.copy(), self._lambda.copy()
        Pphi = np.matmul(P0, phi[:, :, None])[:, :, 0]
        xi = np.einsum("ni,ni->n", phi, Pphi)
        eps = self.update(phi, y)
        keep = ~rows
        if keep.any():
            self._theta[keep] = theta0[keep]
            self._P[keep] = P0[keep]
            self._lambda[keep] = lam0[keep]
            eps[keep] = 0.0
            xi[keep] = 0.0
        return eps, xi


#: Options of the single self-tuning controller the batched kernel does not have,
#: with the value that turns each off (the only one accepted here).
_SINGLE_ONLY: dict[str, Any] = {
    "admissible": None,
    "design_check": None,
    "excitation_gate": 0.0,
    "estimator": "rls",
    "multiple_models": None,
    "outlier_gate": None,
}


class BatchedSelfTuningController(_BatchedRSTPolicy):
    """N copies of :class:`~baselines.control.controllers.SelfTuningController`.

    Parameters
    ----------
    n_envs : int
        Number of envs N.
    model : ARXModel, optional
        Initial estimate (default H).
    detector : {"innovation", "robust-cusum", "none"}
        The change detector (default ``"innovation"``, the single controller's, with
        its defaults ``SelfTuningController.DEFAULT_DETECTOR_KWARGS``;
        ``"robust-cusum"``: one
        :class:`~baselines.estimation.robust_detection.RobustCusumDetector` per
        row (``BatchedRobustCusumDetector``).
    **kwargs
        As :class:`~baselines.control.controllers.SelfTuningController`
        (``forgetting``, ``covariance``, ``reset_covariance``, ``detector_kwargs``,
        ``change_error_clip``, ``change_clip_samples`` (a clip per row),
        ``b1_gate``,
        ``windup_guard``, ``rls_kwargs``, ``y_scale``, ``u_scale``, ``cond_max``,
        ``env``, ``T``, ``t1``, ``integral``, ``anti_windup``, ``u_max``, ``layout``).

    Attributes
    ----------
    theta : ndarray, shape (N, 6)
        Current estimates in physical units.
    design_events : list of (int, DesignEvent)
        Failed re-designs (row, event); the row kept its last good design.

    Raises
    ------
    ValueError
        For any argument the single controller rejects, another detector
        (``"cusum"``, a detector object), or one
        of the single controller's safe-adaptation options (``admissible``,
        ``design_check``, ``excitation_gate``, ``multiple_models``) switched on:
        the batched kernel runs the paper's algorithm only.

    Notes
    -----
    Per call: the regressors of all rows, a masked RLS step (rows with ``k > 0``
    and a non-zero regressor, as the single controller), the detector on the
    normalised innovation, covariance resets of the rows that fire, a re-design of
    the rows whose estimate moved (one :class:`SylvesterDesigner` stack), then the
    law. A failed re-design goes through :func:`design_pole_placement` for its
    message.
    """

    def __init__(
        self,
        n_envs: int,
        model: ARXModel | None = None,
        *,
        detector: str = "innovation",
        detector_kwargs: dict[str, Any] | None = None,
        rls_kwargs: dict[str, Any] | None = None,
        forgetting: float = 0.99,
        windup_guard: Any = "trace",
        **kwargs: Any,
    ) -> None:
        if detector not in ("innovation", "robust-cusum", "none"):
            raise ValueError(
                "BatchedSelfTuningController supports detector 'innovation', "
                f"'robust-cusum' or 'none', got {detector!r}"
            )
        for name, off in _SINGLE_ONLY.items():
            if kwargs.get(name, off) not in (off, False):
                raise ValueError(
                    f"BatchedSelfTuningController does not support {name}="
                    f"{kwargs[name]!r} (only {off!r}); use SelfTuningController, "
                    "one per env"
                )
        if "env" in kwargs:
            kwargs["env"] = single_env(kwargs["env"])
        proto = SelfTuningController(
            model,
            detector=detector,
            detector_kwargs=detector_kwargs,
            rls_kwargs=rls_kwargs,
            forgetting=forgetting,
            windup_guard=windup_guard,
            **kwargs,
        )
        super().__init__(n_envs, proto)
        N = self.n_envs
        self.model = proto.model
        self.y_scale, self.u_scale = proto.y_scale, proto.u_scale
        self.b_factor = proto.b_factor
        self.dt = proto.dt
        self.reset_covariance = proto.reset_covariance
        self.initial_estimate_scaled = proto.initial_estimate_scaled
        self.rls = _BatchedControllerRLS(
            self.initial_estimate_scaled,
            proto.covariance0,
            forgetting,
            n_envs=N,
            windup_guard=windup_guard,
            **{**SelfTuningController.DEFAULT_RLS_KWARGS, **(rls_kwargs or {})},
        )
        self.detector: BatchedInnovationDetector | BatchedRobustCusumDetector | None
        self.detector = None
        if detector != "none":
            kw = dict(SelfTuningController.DEFAULT_DETECTOR_KWARGS.get(detector, {}))
            kw.update(detector_kwargs or {})
            cls = (
                BatchedInnovationDetector
                if detector == "innovation"
                else BatchedRobustCusumDetector
            )
            self.detector = cls(N, dt=self.dt, **kw)
        # The B(1) gate of the single controller (its _gate gives the message).
        self._proto = proto
        self.b1_gate = proto.b1_gate
        self._b1_model = proto._b1_model
        # The loose error clip after a detected change (change_error_clip): the
        # clip of each row, and the updates its loose clip has left.
        self.change_error_clip = proto.change_error_clip
        self.change_clip_samples = proto.change_clip_samples
        self._tight_clip = self.rls.error_clip
        self._loose_left = np.zeros(N, dtype=np.int64)
        if self.change_error_clip is not None:
            self.rls.error_clip = np.full(N, self._tight_clip)
        self.designer = SylvesterDesigner(
            self.T, self.integral, proto.cond_max, n_rows=N
        )
        self._law0 = proto.law
        self._set_rows(slice(None), *self._law0)
        self._last_theta = np.full((N, 6), np.nan)
        # Rows whose latest re-design failed, and why (consulted only where failed).
        self._failed = np.zeros(N, dtype=bool)
        self._fail_reason: dict[int, str] = {}
        self.design_events: list[tuple[int, DesignEvent]] = []

    @property
    def theta(self) -> FloatArray:
        """Current estimates ``[a1, a2, a3, b1, b2, b3]``, physical units, (N, 6)."""
        out = self.rls.theta
        out[:, 3:] /= self.b_factor
        return out

    def _reset_rows(self, rows: BoolArray) -> None:
        self.rls.reset(mask=rows, theta=self.initial_estimate_scaled)
        if self.detector is not None:
            self.detector.reset(rows)
        if self.change_error_clip is not None:
            self._loose_left[rows] = 0
            self.rls.error_clip[rows] = self._tight_clip
        self._set_rows(rows, *self._law0)
        self._last_theta[rows] = np.nan
        self.designer.forget(rows)
        self._failed[rows] = False
        self.design_events = [e for e in self.design_events if not rows[e[0]]]

    def _redesign(self, rows: BoolArray) -> None:
        idx = np.flatnonzero(rows)
        th = self.rls.estimate_columns(idx).T.copy()
        th[:, 3:] /= self.b_factor
        same = (th == self._last_theta[idx]).all(axis=1)
        if same.any():
            # Same estimate, same outcome; a failure is logged again (see the single).
            for i in idx[same & self._failed[idx]].tolist():
                self._log_failure(i, self._fail_reason[i])
            idx, th = idx[~same], th[~same]
        if not idx.size:
            return
        self._last_theta[idx] = th
        B1 = ((0.0 + th[:, 3]) + th[:, 4]) + th[:, 5]
        usable = np.isfinite(th).all(axis=1) & (np.abs(B1) >= 1e-6)
        if self.b1_gate is not None:
            ratio = B1 / self._b1_model
            usable &= (self.b1_gate[0] <= ratio) & (ratio <= self.b1_gate[1])
        pre = np.flatnonzero(usable)
        ok = np.zeros(idx.size, dtype=bool)
        if self.designer.usable and pre.size:
            okp, F, G, Kf = self.designer.solve_rows(idx[pre], th[pre])
            ok[pre] = okp
            if not okp.all():
                F, G = [_pick(f, okp) for f in F], [_pick(g, okp) for g in G]
                Kf = Kf[okp]
            self._set_rows(idx[pre[okp]], F, G, Kf)
        self._failed[idx[ok]] = False
        for j in np.flatnonzero(~ok).tolist():
            self._general(int(idx[j]), th[j])

    def _log_failure(self, i: int, reason: str) -> None:
        k = int(self._k[i])
        self._failed[i] = True
        self._fail_reason[i] = reason
        self.design_events.append((i, DesignEvent(k, k * self.dt, reason)))

    def _general(self, i: int, th: FloatArray) -> None:
        """The single controller's general path for row i (messages, rare cases)."""
        try:
            if not np.all(np.isfinite(th)):
                raise ValueError(f"non-finite estimate {th.tolist()}")
            B1 = 0.0 + th[3] + th[4] + th[5]
            if abs(B1) < 1e-6:
                raise ValueError(f"estimated B(1) = {B1:.3g} is too close to 0")
            if self.b1_gate is not None:
                self._proto._gate(float(B1))
            d = design_pole_placement(
                np.r_[1.0, th[:3]],
                np.r_[0.0, th[3:]],
                self.T,
                integral=self.integral,
                cond_max=self.designer.cond_max,
            )
        except ValueError as e:
            self._log_failure(i, str(e))
            return
        self._failed[i] = False
        F, G, Kf = d.control_law_coefficients()
        self._set_rows(i, F, G, Kf)

    def _update_clips(self, fire: BoolArray, rows: BoolArray) -> None:
        """The single controller's clip switch, per row (``change_error_clip``)."""
        clip, left = self.rls.error_clip, self._loose_left
        clip[fire] = self.change_error_clip
        left[fire] = self.change_clip_samples
        count = rows & ~fire & (left > 0)
        left[count] -= 1
        clip[count & (left == 0)] = self._tight_clip

    def _act(self, obs: FloatArray) -> FloatArray:
        r, y, u = self._parse(obs)
        ys, us = self.y_scale, self.u_scale
        phi = np.empty((6, self.n_envs))
        # -y / ys: the single controller computes (-y) / ys; x / -c == -x / c exactly.
        np.divide(y[1:4], -ys, out=phi[:3])
        np.divide(u[0:3], us, out=phi[3:])
        rows = (self._k > 0) & phi.any(axis=0)
        if rows.any():
            eps, xi = self.rls.step(phi, y[0] / ys, rows)
            if self.detector is not None:
                if not (np.isfinite(xi[rows]).all() and (xi[rows] > -1.0).all()):
                    raise ValueError(f"phi' P phi must be finite and > -1, got {xi}")
                fire = self.detector.update(self._k, eps / np.sqrt(1.0 + xi), rows)
                if fire.any():
                    self.rls.reset(mask=fire, covariance=self.reset_covariance)
                if self.change_error_clip is not None:
                    self._update_clips(fire, rows)
            self._redesign(rows)
        return self._law(r, y, u)


def _pick(col: Any, keep: BoolArray) -> Any:
    """``col[keep]`` for a column, ``col`` for a float (F's leading 1)."""
    return col[keep] if isinstance(col, np.ndarray) else col
