"""The policy protocol of the scripted controllers: stable-baselines3's ``predict``.

:class:`_RSTPolicy` (one env) and :class:`_BatchedRSTPolicy` (N envs, a leading
env axis) read only the observation (:class:`eha_gym.env.EHAEnv`) and return the
action ``u/u_max`` as float64. The law is the RST law of Eq. 11
(:func:`~baselines.design.pole_placement.rst_step`) on the *applied* (saturated)
past commands, optionally in anti-windup form. The controllers are
:mod:`baselines.control.fixed` (fixed and oracle) and
:mod:`baselines.control.self_tuning`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from baselines.design.pole_placement import (
    DEFAULT_T1,
    PolePlacementDesign,
    anti_windup_polynomial,
    desired_polynomial,
    rst_step,
)
from baselines.design.sylvester import BoolArray, FloatArray
from baselines.estimation.change_detection import _check_count
from eha_gym.core.models import ARXModel, paper_models
from eha_gym.env import ObservationLayout

__all__ = ["DesignEvent", "env_model", "single_env"]


@dataclass(frozen=True)
class DesignEvent:
    """A re-design that failed; the controller kept its last good design."""

    k: int
    time: float
    reason: str


def single_env(env: Any) -> Any:
    """The unwrapped eha_gym env of ``env`` or of a vector env's first env (or None).

    Accepts an env (wrapped or not), a Gymnasium ``SyncVectorEnv`` or an SB3
    ``VecEnv`` of them, or the native vector env (which has the attributes itself).

    Raises
    ------
    ValueError
        If ``env`` is none of these.
    """
    if env is None:
        return None
    base = getattr(env, "unwrapped", env)
    if hasattr(base, "observation_layout"):
        return base
    envs = getattr(env, "envs", None)  # SB3 DummyVecEnv, Gymnasium SyncVectorEnv
    if envs:
        return envs[0].unwrapped
    raise ValueError(
        f"env must be an eha_gym env, vector env or VecEnv of them, got {env!r}"
    )


_ENV_MODELS: dict[tuple[str, str], ARXModel] = {}


def env_model(env: Any) -> ARXModel:
    """The model a controller built with ``env=`` starts from.

    The paper's H for the ARX envs (and without an env); on a nonlinear plant
    (``env.unwrapped.plant == "physical"``, EHA-Physical-v1) the env's offline
    identification (:func:`~baselines.identification.identify_offline_model`, seed
    0, with the env's id and keyword arguments), computed once per (id, kwargs).
    """
    base = single_env(env)
    if base is None or getattr(base, "plant", "arx") != "physical":
        return paper_models()[0]
    spec = getattr(base, "spec", None)
    if spec is None:
        raise ValueError(
            "a physical-plant env without a gymnasium spec: pass model= (e.g. "
            "baselines.identification.identify_offline_model(...))"
        )
    kwargs = dict(spec.kwargs or {})
    key = (str(spec.id), repr(sorted(kwargs.items())))
    if key not in _ENV_MODELS:
        from baselines.identification import identify_offline_model

        _ENV_MODELS[key] = identify_offline_model(spec.id, seed=0, **kwargs)
    return _ENV_MODELS[key]


def _nonnegative(name: str, value: float) -> float:
    """``float(value)``; ValueError naming it unless it is finite and >= 0."""
    if not (math.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be >= 0 and finite, got {value!r}")
    return float(value)


class _RSTPolicy:
    """Shared machinery: observation parsing, the RST law, SB3's predict protocol."""

    def __init__(
        self,
        *,
        env: Any = None,
        u_max: float | None = None,
        T: Any = None,
        t1: float = DEFAULT_T1,
        integral: bool = False,
        anti_windup: Any = None,
    ) -> None:
        base = single_env(env)
        if base is None:  # the defaults: history 4, no preview, 10 V
            self.layout, env_u_max = ObservationLayout(4, 0), 10.0
        else:
            self.layout, env_u_max = base.observation_layout, float(base.u_max)
        self.u_max = float(u_max) if u_max is not None else env_u_max
        if not (math.isfinite(self.u_max) and self.u_max > 0):
            raise ValueError(f"u_max must be positive and finite, got {u_max!r}")
        needed = 4
        if self.layout.history_length < needed:
            raise ValueError(
                f"{type(self).__name__} needs an observation with history_length >= "
                f"{needed}, got {self.layout.history_length}"
            )
        self.T = np.asarray(
            desired_polynomial(t1) if T is None else T, dtype=np.float64
        )
        self.integral = bool(integral)
        self._aw_spec = anti_windup
        self._scale = self.layout.position_scale
        self._pos = self.layout.position
        self._act = self.layout.action
        self._size = self.layout.size
        self._design: PolePlacementDesign | None = None
        # A design known only by its law coefficients (the self-tuning fast path), or
        # a supervised controller's active candidate's: called when `design` is read.
        self._design_builder: Callable[[], PolePlacementDesign | None] | None = None
        self._coeffs: tuple[tuple[float, ...], tuple[float, ...], float] = (
            (1.0,),
            (0.0,),
            0.0,
        )
        self._A_aw: tuple[float, ...] | None = None
        self._aw_cache: dict[int, tuple[float, ...]] = {}
        self._v_hist: list[float] = []
        self._k = 0
        # Batched twins for SB3 batches of N > 1 observations (see predict), by N.
        self._batched: dict[int, Any] = {}

    def _make_batched(self, n_envs: int) -> Any:  # pragma: no cover - abstract
        raise NotImplementedError

    @property
    def law(self) -> tuple[tuple[float, ...], tuple[float, ...], float]:
        """The control law in use: ``(F, G, K_f)`` as tuples of floats."""
        return self._coeffs

    @property
    def observer(self) -> tuple[float, ...]:
        """The anti-windup observer ``A_aw`` in use (``(1, 0, ...)``: none)."""
        assert self._A_aw is not None
        return self._A_aw

    # --------------------------------------------------------------- the law
    @property
    def design(self) -> PolePlacementDesign | None:
        """The pole-placement design in use (None before the first one)."""
        if self._design is None and self._design_builder is not None:
            self._design = self._design_builder()
            self._design_builder = None
        return self._design

    def _set_design(self, design: PolePlacementDesign) -> None:
        self._design = design
        self._design_builder = None
        F, G, Kf = design.control_law_coefficients()
        nF = len(F)
        if self._aw_spec is None:
            # Deadbeat observer: the law F u = K_f r - G y run on the applied commands.
            A_aw: tuple[float, ...] = (1.0,) + (0.0,) * (nF - 1)
        else:
            A_aw = tuple(anti_windup_polynomial(design, self._aw_spec))
        # A_aw depends on the design only through deg F: reused by _set_law.
        self._aw_cache[nF] = A_aw
        self._set_coefficients(tuple(F), tuple(G), float(Kf), A_aw)

    def _set_coefficients(
        self,
        F: tuple[float, ...],
        G: tuple[float, ...],
        Kf: float,
        A_aw: tuple[float, ...],
    ) -> None:
        self._coeffs = (F, G, Kf)
        self._A_aw = A_aw
        if len(self._v_hist) != len(F) - 1:
            self._v_hist = [0.0] * (len(F) - 1)

    def _set_law(
        self,
        F: tuple[float, ...],
        G: tuple[float, ...],
        Kf: float,
        builder: Callable[[], PolePlacementDesign],
    ) -> bool:
        """Use ``(F, G, Kf)`` without building its design; False if A_aw is unknown."""
        A_aw = self._aw_cache.get(len(F))
        if A_aw is None:
            return False
        self._design = None
        self._design_builder = builder
        self._set_coefficients(F, G, Kf, A_aw)
        return True

    def _law(self, r: float, y_hist: list[float], u_hist: list[float]) -> float:
        F, G, Kf = self._coeffs
        u, v = rst_step(
            F, G, Kf, r, y_hist, u_hist, self._v_hist, u_max=self.u_max, A_aw=self._A_aw
        )
        if not math.isfinite(u):
            u, v = 0.0, 0.0
        vh = self._v_hist
        if vh:
            vh.insert(0, v)
            vh.pop()
        return u

    def _parse(self, obs: list[float]) -> tuple[float, list[float], list[float]]:
        s = self._scale
        um = self.u_max
        return (
            obs[0] * s,
            [v * s for v in obs[self._pos]],
            [v * um for v in obs[self._act]],
        )

    # ------------------------------------------------------------ SB3 protocol
    def reset(self) -> None:
        """Forget the episode (call at every episode start)."""
        self._k = 0
        self._v_hist = [0.0] * len(self._v_hist)

    def _act_one(self, obs: list[float]) -> float:
        raise NotImplementedError

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """SB3's signature: ``(action, state)``; actions in the env's [-1, 1] units.

        Accepts one observation of shape ``(n_obs,)`` (returns shape ``(1,)``) or a
        batch ``(N, n_obs)``, as SB3's ``evaluate_policy`` passes it (returns shape
        ``(N, 1)``). A batch of N > 1 goes to the batched twin of this controller
        (in the controller's module, built on first use, one per N, with the same
        settings): row i has its own state, reset where ``episode_start[i]``.
        """
        obs = observation
        if type(obs) is not np.ndarray or obs.dtype != np.float64:
            obs = np.asarray(observation, dtype=np.float64)
        batched = obs.ndim == 2
        if batched:
            if obs.shape[0] != 1:
                twin = self._batched.get(obs.shape[0])
                if twin is None:
                    twin = self._batched[obs.shape[0]] = self._make_batched(
                        obs.shape[0]
                    )
                return twin.predict(obs, state, episode_start)
            obs = obs[0]
        if obs.shape != (self._size,):
            raise ValueError(
                f"observation must have shape ({self._size},), got "
                f"{np.shape(observation)}"
            )
        o = obs.tolist()
        # One float sum tests every entry (a NaN or inf makes it non-finite); only a
        # non-finite sum pays for the entry-wise test (a huge finite sum may overflow).
        if not math.isfinite(sum(o)) and not np.all(np.isfinite(obs)):
            raise ValueError(f"observation must be finite, got {o}")
        if episode_start is not None:
            es = episode_start
            first = (
                es.item(0) if type(es) is np.ndarray else np.asarray(es).reshape(-1)[0]
            )
            if first:
                self.reset()
        u = self._act_one(o)
        self._k += 1
        a = u / self.u_max
        return (np.array([[a]]) if batched else np.array([a])), state


class _BatchedRSTPolicy:
    """Shared machinery: observation parsing, the RST law on columns, ``predict``.

    The law is :func:`baselines.design.pole_placement.rst_step` itself, on columns:
    ``F[i]``, ``G[j]``, ``y[j]``, ``u[i]`` and ``v[i]`` are arrays of shape (N,), so
    every row gets the single controller's operations in the same order; a
    non-finite command is replaced by 0 (as the single controllers do).
    """

    def __init__(self, n_envs: int, proto: Any) -> None:
        self.n_envs = _check_count(n_envs, "n_envs", 1)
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

    @property
    def law(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The laws in use: ``(F, G, K_f)``, columns: shapes (nF, N), (nG, N), (N,)."""
        return self._F, self._G, self._Kf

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
