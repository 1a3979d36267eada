"""Scripted controllers with stable-baselines3's ``predict`` protocol.

- :class:`FixedPolePlacementController`: the paper's conventional controller, designed
  once on H with ``T = 1 - 0.8 z^-1`` and never updated.
- :class:`SelfTuningController`: the paper's contribution. Recursive least squares with
  forgetting and covariance resetting estimates ``theta``; every sample the
  pole-placement controller is re-designed from the estimate (indirect self-tuning,
  certainty equivalence). It is not told when the plant changes: a change detector on
  the prediction error triggers the covariance reset.
- :class:`OracleController`: the same design re-done from the true model in force.

All three read only the observation (see :class:`eha_gym.env.EHAEnv`: the reference
``r(k)``, the measured positions ``y(k)..y(k-h+1)`` and the applied actions
``a(k-1)..a(k-h)``) and return the action ``u/u_max`` as float64 (the valve command is
computed in float64; float32 rounding of the action would itself perturb the loop by
~1e-9 m). The control law is the RST law of Eq. 11,

``F(z^-1) u(k) = K_f r(k) - G(z^-1) y(k)``,

evaluated with the *applied* (saturated) past commands, optionally in the anti-windup
form ``A_aw v = K_f r - G y + (A_aw - F) u``, ``u = sat(v)``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

from baselines.design.admissible import AdmissibleSet, check_design, project_arx
from baselines.design.pole_placement import (
    DEFAULT_T1,
    PolePlacementDesign,
    anti_windup_polynomial,
    design_pole_placement,
    desired_polynomial,
    rst_step,
)
from baselines.design.sylvester import SylvesterDesigner
from baselines.estimation.change_detection import (
    CusumDetector,
    InnovationDetector,
    NoReset,
    ResetEvent,
)
from baselines.estimation.outliers import OutlierFilter, OutlierGate
from baselines.estimation.rls import (
    UPPER6,
    DeferredStateMixin,
    RecursiveLeastSquares,
    rls_step6,
)
from baselines.estimation.robust_detection import RobustCusumDetector
from baselines.optimal import OracleMPCController
from eha_gym.core.models import ARXModel, ModelSchedule, paper_models
from eha_gym.env import ObservationLayout

_T = TypeVar("_T")

__all__ = [
    "FixedPolePlacementController",
    "SelfTuningController",
    "OracleController",
    "DesignEvent",
    "make_detector",
    "env_model",
    "SafeAdaptation",
    "MultipleModels",
    "MonitoringSignal",
    "OracleMPCController",
]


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


def _layout_from(
    env: Any, layout: ObservationLayout | None
) -> tuple[ObservationLayout, float]:
    base = single_env(env)
    if base is not None:
        return base.observation_layout, float(base.u_max)
    return (layout or ObservationLayout(4, 0)), 10.0


class _RSTPolicy:
    """Shared machinery: observation parsing, the RST law, SB3's predict protocol."""

    def __init__(
        self,
        *,
        env: Any = None,
        layout: ObservationLayout | None = None,
        u_max: float | None = None,
        T: Any = None,
        t1: float = DEFAULT_T1,
        integral: bool = False,
        anti_windup: Any = None,
    ) -> None:
        self.layout, env_u_max = _layout_from(env, layout)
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
        # A design known only by its law coefficients (the self-tuning fast path):
        # built as a PolePlacementDesign when `design` is read.
        self._design_builder: Callable[[], PolePlacementDesign] | None = None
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

    @design.setter
    def design(self, design: PolePlacementDesign) -> None:
        self._set_design(design)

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
        nF = len(F)
        if self._aw_spec is None:
            A_aw: tuple[float, ...] = (1.0,) + (0.0,) * (nF - 1)
        else:
            cached = self._aw_cache.get(nF)
            if cached is None:
                return False
            A_aw = cached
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
        (:mod:`baselines.control.batched`, built on first use, one per N, with the
        same settings): row i has its own state, reset where ``episode_start[i]``.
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


class FixedPolePlacementController(_RSTPolicy):
    """The paper's fixed pole-placement controller: designed once, never updated.

    Parameters
    ----------
    model : ARXModel, optional
        Design model (default: :func:`env_model` of `env`: the paper's H,
        sign-consistent reading, on the ARX envs and without an env; the env's
        offline identification on EHA-Physical-v1).
    env : gymnasium.Env, optional
        Read the observation layout and ``u_max`` from it (else the defaults:
        history 4, no preview, 10 V).
    T : array_like, optional
        Desired closed-loop polynomial (default ``1 + t1 z^-1``).
    t1 : float
        The paper's single closed-loop pole parameter, default -0.8 (pole at 0.8).
    integral : bool
        Impose ``(1 - z^-1)`` in F (no offset under model error). Off: the paper has
        none.
    anti_windup : array_like, optional
        Monic stable observer polynomial ``A_aw`` of the anti-windup form. Default:
        the law run on the applied commands (``A_aw = 1``).

    Examples
    --------
    >>> ctrl = FixedPolePlacementController()
    >>> [round(float(x), 4) for x in ctrl.design.F]
    [1.0, -3.1728, 2.3199]
    """

    def __init__(self, model: ARXModel | None = None, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._kwargs = kwargs
        self.model = model if model is not None else env_model(kwargs.get("env"))
        self._set_design(
            design_pole_placement(
                self.model.A, self.model.B, self.T, integral=self.integral
            )
        )

    def _make_batched(self, n_envs: int) -> Any:
        from baselines.control.batched import BatchedFixedPolePlacementController

        return BatchedFixedPolePlacementController(n_envs, self.model, **self._kwargs)

    def _act_one(self, obs: list[float]) -> float:
        r, y, u = self._parse(obs)
        return self._law(r, y, u)


class OracleController(_RSTPolicy):
    """Pole placement re-designed from the true model in force (knows the schedule).

    Parameters
    ----------
    env : gymnasium.Env, optional
        At every episode start the oracle reads the episode's schedule from
        ``env.unwrapped.schedule`` (so random scenarios work).
    schedule : ModelSchedule, optional
        A fixed schedule instead of an env (default: the paper's).
    delay : int
        Samples (>= 0) after each change before the oracle uses the new model's
        design (default 0). With ``delay=d`` it is the best a controller that
        learns of a change ``d`` samples late and then knows the new plant
        exactly could do: a bound on what any detection-based adaptive controller
        reaches (``oracle_delay1``, ``oracle_delay5`` of the stress suite).
    **kwargs
        As :class:`FixedPolePlacementController`.

    Notes
    -----
    At step k the command u(k) first acts on y(k+1), so the oracle uses the design of
    the model that produces sample k+1.
    """

    def __init__(
        self,
        env: Any = None,
        schedule: ModelSchedule | None = None,
        delay: int = 0,
        **kwargs: Any,
    ) -> None:
        if isinstance(delay, bool) or int(delay) != delay or delay < 0:
            raise ValueError(f"delay must be an integer >= 0, got {delay!r}")
        self.delay = int(delay)
        super().__init__(env=env, **kwargs)
        self._kwargs = kwargs
        self._env = single_env(env)
        self._fixed_schedule = schedule
        self._cache: dict[int, PolePlacementDesign] = {}
        self._load_schedule()

    def _load_schedule(self) -> None:
        env = self._env
        if env is not None and getattr(env.unwrapped, "step_index", -1) >= 0:
            sched = self._env.unwrapped.schedule
        elif self._fixed_schedule is not None:
            sched = self._fixed_schedule
        else:
            from eha_gym.core.models import paper_schedule

            sched = paper_schedule()
        self.schedule = sched
        self._designs = [
            design_pole_placement(m.A, m.B, self.T, integral=self.integral)
            for m in sched.models
        ]
        self._changes = list(sched.change_samples())
        self._entry = 0
        self._set_design(self._designs[0])

    def reset(self) -> None:
        """Start an episode: re-read the schedule from the env."""
        super().reset()
        self._load_schedule()

    def _make_batched(self, n_envs: int) -> Any:
        """The batched oracle, every row on the schedule this oracle holds now.

        (A vector env of random scenarios draws a schedule per env: give those to
        :meth:`BatchedOracleController.set_schedules` directly.)
        """
        from baselines.control.batched import BatchedOracleController

        if self.delay:
            raise ValueError(
                f"BatchedOracleController does not support delay={self.delay} "
                "(only 0); use OracleController, one per env"
            )

        return BatchedOracleController(
            n_envs, schedules=self.schedule, env=self._env, **self._kwargs
        )

    def _act_one(self, obs: list[float]) -> float:
        nxt = self._k + 1 - self.delay
        while self._entry < len(self._changes) and nxt >= self._changes[self._entry]:
            self._entry += 1
            self._set_design(self._designs[self._entry])
        r, y, u = self._parse(obs)
        return self._law(r, y, u)


def make_detector(name: str = "innovation", dt: float = 0.05, **kwargs: Any) -> Any:
    """A change detector by name.

    ``"innovation"`` (:class:`InnovationDetector`), ``"cusum"``
    (:class:`CusumDetector`), ``"robust-cusum"``
    (:class:`~baselines.estimation.robust_detection.RobustCusumDetector`) or
    ``"none"``; ``kwargs`` go to its constructor.
    """
    factories: dict[str, Callable[..., Any]] = {
        "innovation": InnovationDetector,
        "cusum": CusumDetector,
        "robust-cusum": RobustCusumDetector,
        "none": NoReset,
    }
    if name not in factories:
        raise ValueError(
            f"unknown detector {name!r}; expected one of {sorted(factories)}"
        )
    return factories[name](dt=dt, **kwargs)


class _History:
    """Per-sample records of a self-tuning episode.

    Attributes
    ----------
    theta : list of ndarray, shape (6,)
        The estimate after each sample, physical units (converted when read).
    eps : list of float
        A-priori prediction error [m] (0 where no update was made).
    trace : list of float
        ``trace(P)`` after each sample (scaled units).
    """

    def __init__(self, b_factor: float = 1.0) -> None:
        self._b_factor = float(b_factor)
        self._theta_scaled: list[list[float]] = []
        self._theta: list[np.ndarray] = []
        self.eps: list[float] = []
        self.trace: list[float] = []

    def record(self, theta_scaled: list[float], eps: float, trace: float) -> None:
        """Append one sample: estimate (scaled units), error [m], ``trace(P)``."""
        self._theta_scaled.append(theta_scaled)
        self.eps.append(eps)
        self.trace.append(trace)

    @property
    def theta(self) -> list[np.ndarray]:
        """Estimates in physical units, one per sample."""
        done = len(self._theta)
        for th in self._theta_scaled[done:]:
            out = np.array(th)
            out[3:] /= self._b_factor
            self._theta.append(out)
        return self._theta


#: Upper triangle of a 6x6 matrix, row by row (UPPER6), and its mirror image.
_IU6 = (np.array([i for i, _ in UPPER6]), np.array([j for _, j in UPPER6]))
_IL6 = (_IU6[1], _IU6[0])


class _ControllerRLS(DeferredStateMixin, RecursiveLeastSquares):
    """:class:`RecursiveLeastSquares` with a fast step for the controller's loop.

    `step` does what `update` does, on plain floats (the kernels
    :func:`~baselines.estimation.rls.rls_step6`, which the batched controller runs
    on arrays), and also returns what the controller needs next: ``xi = phi' P phi``
    (P before the update, for the detector's normalisation) and ``trace(P)`` after it
    (for the history). Between steps the state lives in those floats; every inherited
    method and property first writes it back into the arrays the base class works
    on, so the object behaves as a plain :class:`RecursiveLeastSquares`. Only the
    plain algorithm, with or without the trace guard and the robust clip, for p = 6,
    takes the fast step; any other configuration runs `update` and computes the two
    extras separately.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.fast = self._theta.size == 6 and self.settings.plain
        self.step_bound = self._max_trace if self.settings.trace else math.inf
        self.error_clip = self.settings.error_clip
        # (P's upper triangle, theta) as floats while they are ahead of the arrays.
        self._floats: tuple[list[float], list[float]] | None = None

    def _flush(self) -> None:
        floats = self._floats
        if floats is not None:
            Pu, th = floats
            self._theta[:] = th
            self._P[_IU6] = Pu
            self._P[_IL6] = Pu
            self._floats = None

    def theta_list(self) -> list[float]:
        """The current estimate as a list of floats."""
        floats = self._floats
        return list(floats[1]) if floats is not None else self._theta.tolist()

    def set_theta(self, theta: list[float]) -> None:
        """Replace the estimate (P, lambda and the counters unchanged)."""
        self._flush()
        self._theta[:] = theta

    def step(self, phi: list[float], y: float) -> tuple[float, float, float]:
        """Process one sample; return ``(eps, xi, trace(P))``.

        Parameters
        ----------
        phi : list of float, length p
            Regressor (not validated: the caller builds it).
        y : float
            Measurement.

        Returns
        -------
        eps : float
            A-priori prediction error (Eq. 8).
        xi : float
            ``phi' P phi`` with P before the update.
        trace : float
            ``trace(P)`` after the update.

        Raises
        ------
        ValueError
            As `update` (the state is unchanged then).
        """
        if not self.fast:
            P_prior = self.covariance
            phi_arr = np.array(phi)
            eps = self.update(phi_arr, y)
            return eps, float(phi_arr @ P_prior @ phi_arr), float(self._P.trace())
        floats = self._floats
        if floats is None:
            floats = (self._P[_IU6].tolist(), self._theta.tolist())
        Pu, th = floats
        eps, xi, th_new, P_new, tr = rls_step6(
            Pu, th, phi, y, self._lambda, self.step_bound, self.error_clip
        )
        if th_new is None or P_new is None or not math.isfinite(eps):
            self._floats = floats
            self._flush()
            if not math.isfinite(eps):
                self._raise_non_finite(np.array(phi), y)
            self._raise_not_pd(xi)
        self._floats = (P_new, th_new)
        self._n_updates += 1
        self._n_since_reset += 1
        return eps, xi, tr


class _ControllerELS:
    """Extended least squares behind the controller's estimator interface.

    :class:`~baselines.estimation.els.ExtendedLeastSquares` with what the
    controller uses of its RLS (``step``, ``theta_list``, ``set_theta``, ``reset``,
    ``covariance``) and the "trace" guard.

    C of order 3 (white sensor noise on y gives C = A), its projection radius
    0.9995 (A has a root at 0.998 on the paper's plant); the design uses the
    A and B part. The error clip is not applied (ELS has none).
    """

    def __init__(
        self, theta0: np.ndarray, covariance: float, forgetting: float
    ) -> None:
        from baselines.estimation.els import ExtendedLeastSquares

        self.els = ExtendedLeastSquares(
            3,
            3,
            3,
            np.r_[theta0, 0.0, 0.0, 0.0],
            covariance,
            forgetting,
            c_radius=0.9995,
        )
        self.covariance0 = float(covariance)
        self.max_trace = 9.0 * self.covariance0
        self.error_clip = None

    @property
    def covariance(self) -> np.ndarray:
        """The A-B block of P, shape (6, 6)."""
        return self.els.covariance[:6, :6].copy()

    def theta_list(self) -> list[float]:
        """The A-B estimate (scaled units) as floats."""
        return [float(v) for v in self.els.theta[:6]]

    def set_theta(self, theta: list[float]) -> None:
        """Replace the A-B estimate (C, P and the residuals kept)."""
        self.els.theta[:6] = theta

    def step(self, phi: list[float], y: float) -> tuple[float, float, float]:
        """One ELS update: ``(eps, xi, trace(P))`` as `_ControllerRLS.step`."""
        els = self.els
        varphi = els.regressor(phi)
        xi = float(varphi @ els.covariance @ varphi)
        eps = els.update(phi, y)
        tr = float(np.trace(els.covariance))
        if tr > self.max_trace:
            els.covariance *= self.max_trace / tr
            tr = self.max_trace
        return eps, xi, tr

    def reset(
        self, theta: np.ndarray | None = None, covariance: float | None = None
    ) -> None:
        """P back to ``covariance I`` (default the initial one); theta as given."""
        p = self.els.theta.size
        c = self.covariance0 if covariance is None else float(covariance)
        self.els.covariance = c * np.eye(p)
        if theta is not None:
            self.els.theta[:6] = theta
            self.els.theta[6:] = 0.0
            self.els.residuals[:] = 0.0
            self.els.psi_history[:] = 0.0


def _check_positive(**values: float) -> None:
    """ValueError naming the first value that is not positive and finite."""
    for name, value in values.items():
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be positive and finite, got {value!r}")


#: Detectors the controller hands the normalised innovation (and P = None).
_NORMALISED_HERE = (InnovationDetector, CusumDetector, RobustCusumDetector)


def _nonnegative(name: str, value: float) -> float:
    """``float(value)``; ValueError naming it unless it is finite and >= 0."""
    if not (math.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be >= 0 and finite, got {value!r}")
    return float(value)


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


def _admissible_set(
    admissible: AdmissibleSet | bool | None, model: ARXModel
) -> AdmissibleSet | None:
    """The admissible set of the option: None, as given, or around ``model``."""
    if admissible is None or admissible is False:
        return None
    if isinstance(admissible, AdmissibleSet):
        return admissible
    if admissible is not True:
        raise ValueError(
            f"admissible must be an AdmissibleSet, True or None, got {admissible!r}"
        )
    b1 = float(np.sum(model.B))
    if not (math.isfinite(b1) and b1 != 0.0):
        raise ValueError(f"admissible=True needs a model with B(1) != 0, got {b1!r}")
    lo, hi = sorted((0.1 * b1, 10.0 * b1))
    return AdmissibleSet(b1_range=(lo, hi))


class SafeAdaptation:
    """The safe-adaptation guards of :class:`SelfTuningController`.

    Parameters
    ----------
    admissible : AdmissibleSet or None
        Project every estimate onto this set before designing on it (and write the
        projection back into the estimator); None: no projection.
    design_radius : float or None
        Accept a candidate design only if
        :func:`~baselines.design.admissible.check_design` passes: Sylvester
        condition at most `cond_max`, every closed-loop pole of modulus below
        `design_radius` on the model it was made for and on the model of the last
        accepted design; otherwise keep the last accepted design. None: no check.
    cond_max : float
        Sylvester condition bound of the check.
    model : ARXModel
        The model of the initial design (the first "last accepted" model).

    Attributes
    ----------
    previous : tuple of ndarray
        ``(A, B)`` of the last accepted design.
    n_projected, n_rejected : int
        Estimates projected and candidates rejected this episode.
    """

    def __init__(
        self,
        admissible: AdmissibleSet | None,
        design_radius: float | None,
        cond_max: float,
        model: ARXModel,
    ) -> None:
        if design_radius is not None and not (0.0 < float(design_radius) <= 1.0):
            raise ValueError(f"design_check must be in (0, 1], got {design_radius!r}")
        self.admissible = admissible
        self.design_radius = None if design_radius is None else float(design_radius)
        self.cond_max = float(cond_max)
        self.model = model
        self.reset()

    def reset(self) -> None:
        """Start an episode: the initial model is the last accepted one."""
        self.previous = (np.asarray(self.model.A), np.asarray(self.model.B))
        self.n_projected = 0
        self.n_rejected = 0

    def project(self, th: list[float]) -> list[float] | None:
        """The projection of ``th`` (physical units), or None if it is admissible."""
        if self.admissible is None:
            return None
        out = project_arx(th, 3, self.admissible)
        if not out.changed:
            return None
        self.n_projected += 1
        return [float(v) for v in out.theta]

    def check(self, th: list[float], F: Any, G: Any) -> str | None:
        """None if the candidate ``(F, G)`` for ``th`` is accepted, else the reason."""
        if self.design_radius is None:
            return None
        A, B = np.r_[1.0, th[:3]], np.r_[0.0, th[3:]]
        res = check_design(
            (A, B),
            (F, G),
            self.previous,
            radius=self.design_radius,
            cond_max=self.cond_max,
        )
        if not res.accepted:
            self.n_rejected += 1
            return "design check: " + "; ".join(res.reasons)
        self.previous = (A, B)
        return None


@dataclass(frozen=True)
class MultipleModels:
    """Settings of the two-model supervisor of :class:`SelfTuningController`.

    After a detected change the controller has two models: the *held* one, the
    estimate its design in use was made from (frozen at the covariance reset), and
    the *fresh* one, the estimator restarted by the reset. Each is scored by
    Narendra and Balakrishnan's monitoring signal on its a-priori prediction error
    ``e_i(k)`` (scaled units: ``y / y_scale``),

    ``J_i(k) = a e_i(k)^2 + b sum_{j=k0}^{k} l^(k-j) e_i(j)^2``,

    from the first sample after the reset (``k0``). The fresh model takes over when
    ``(1 + hysteresis) J_fresh(k) < J_held(k)``, at least `min_samples` updates
    after the reset; from then on the design follows the estimate every sample, as
    without the option, until the next detected change. Until then a candidate
    (the fresh estimate of the sample) is designed on only if its ``B(1)`` lies
    within `b1_ratio` times the held model's (a trust region around the model in
    use, not a prior on the plant: the switch releases it); otherwise the design
    in use is kept. Right after a reset the estimate passes through a ``B(1)``
    near 0 or of the wrong sign, and the design on it drives the valve to +-10 V.

    Parameters
    ----------
    a, b : float
        Weights of the instantaneous and of the accumulated squared error (>= 0,
        not both 0).
    forgetting : float
        ``l`` in [0, 1]: the memory of the accumulated term.
    hysteresis : float
        ``h >= 0``: the fresh model must score below ``J_held / (1 + h)``.
    min_samples : int
        Updates after the reset before the switch is allowed (>= 1).
    b1_ratio : (float, float) or None
        ``(lo, hi)``, ``0 < lo < hi``: the candidates used before the switch. None:
        the design in use is kept until the switch.

    Notes
    -----
    The defaults were chosen on the stress suite (``self_tuning_mm``, 100 seeds of
    each ARX family, with :meth:`SelfTuningController.robust`; episodes above
    1.2x the oracle, of 1000, none lost in any row): 144 at these settings; 150 /
    150 at ``min_samples`` 2 / 4 and 1 and 2 lost at 6 and 10; 145 at hysteresis
    1; 166 at ``min_samples=1``, 176 at ``min_samples=1, hysteresis=0``, 202 at
    ``b1_ratio=(0.5, 2)``; without ``b1_ratio`` (hysteresis 0.5, ``min_samples``
    1) 277: the first samples after a change, often at a reference step, cost
    most under the design of the old plant. ``robust()`` alone: 192.
    """

    a: float = 1.0
    b: float = 1.0
    forgetting: float = 0.9
    hysteresis: float = 2.0
    min_samples: int = 3
    b1_ratio: tuple[float, float] | None = (0.33, 3.0)

    def __post_init__(self) -> None:
        for name in ("a", "b"):
            _nonnegative(name, getattr(self, name))
        if self.a == 0.0 and self.b == 0.0:
            raise ValueError("MultipleModels needs a > 0 or b > 0, got a = b = 0")
        if not (0.0 <= self.forgetting <= 1.0):
            raise ValueError(f"forgetting must be in [0, 1], got {self.forgetting!r}")
        _nonnegative("hysteresis", self.hysteresis)
        if int(self.min_samples) != self.min_samples or self.min_samples < 1:
            raise ValueError(
                f"min_samples must be an integer >= 1, got {self.min_samples!r}"
            )
        if self.b1_ratio is not None:
            lo, hi = (float(v) for v in self.b1_ratio)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo < hi):
                raise ValueError(
                    f"b1_ratio must be (lo, hi) with 0 < lo < hi, got {self.b1_ratio!r}"
                )


class MonitoringSignal:
    """``J(k) = a e(k)^2 + b S(k)``, ``S(k) = l S(k-1) + e(k)^2``, ``S = 0`` at start.

    Parameters
    ----------
    a, b, forgetting : float
        As :class:`MultipleModels`.
    """

    def __init__(self, a: float, b: float, forgetting: float) -> None:
        self.a, self.b, self.forgetting = float(a), float(b), float(forgetting)
        self.reset()

    def reset(self) -> None:
        """Forget the past: ``S = 0``, ``J = 0``."""
        self.sum = 0.0
        self.value = 0.0

    def update(self, e: float) -> float:
        """Add the error ``e`` of one sample; return ``J(k)``."""
        e2 = e * e
        self.sum = self.forgetting * self.sum + e2
        self.value = self.a * e2 + self.b * self.sum
        return self.value


class _Supervisor:
    """The held and the fresh model after a detected change, and the switch."""

    def __init__(self, settings: MultipleModels) -> None:
        self.settings = settings
        self.held = MonitoringSignal(settings.a, settings.b, settings.forgetting)
        self.fresh = MonitoringSignal(settings.a, settings.b, settings.forgetting)
        self.threshold = 1.0 + settings.hysteresis
        self.switches: list[int] = []
        self.reset()

    def reset(self) -> None:
        """Start an episode: no change pending."""
        self.active = False
        self.theta: list[float] = []
        self.n = 0
        self.switches = []

    def start(self, theta_held_scaled: list[float]) -> None:
        """A detected change: hold the model of the design in use, scores at 0."""
        self.active = True
        self.theta = list(theta_held_scaled)
        self.n = 0
        self.held.reset()
        self.fresh.reset()

    def trusts(self, theta_scaled: list[float]) -> bool:
        """Whether a candidate's B(1) is within ``b1_ratio`` times the held one's."""
        rng = self.settings.b1_ratio
        if rng is None:
            return False
        th = self.theta
        held = th[3] + th[4] + th[5]
        if held == 0.0:
            return False
        ratio = (theta_scaled[3] + theta_scaled[4] + theta_scaled[5]) / held
        return rng[0] <= ratio <= rng[1]

    def update(self, k: int, phi: list[float], y: float, eps_fresh: float) -> bool:
        """Score one sample (scaled units); True when the fresh model takes over."""
        th = self.theta
        e_held = y - (
            phi[0] * th[0]
            + phi[1] * th[1]
            + phi[2] * th[2]
            + phi[3] * th[3]
            + phi[4] * th[4]
            + phi[5] * th[5]
        )
        j_held = self.held.update(e_held)
        j_fresh = self.fresh.update(eps_fresh)
        self.n += 1
        if self.n >= self.settings.min_samples and self.threshold * j_fresh < j_held:
            self.active = False
            self.switches.append(k)
            return True
        return False


def _settings_or_none(name: str, value: Any, kind: type[_T]) -> _T | None:
    """An option given as settings, ``True`` (the defaults) or None/False (off)."""
    if value is True:
        return kind()
    if value is None or value is False:
        return None
    if not isinstance(value, kind):
        article = "an" if kind.__name__[0] in "AEIOU" else "a"
        raise ValueError(
            f"{name} must be {article} {kind.__name__}, True or None, got {value!r}"
        )
    return value


class SelfTuningController(_RSTPolicy):
    """The paper's indirect self-tuning pole-placement controller.

    Every sample: read ``phi(k) = [-y(k-1), -y(k-2), -y(k-3), u(k-1), u(k-2), u(k-3)]``
    and ``y(k)`` from the observation, update the RLS estimate (Eqs. 8-10), let the
    change detector decide on a covariance reset, re-design ``F``, ``G`` and ``K_f``
    from the estimate (Eqs. 12-14, the correct Sylvester system), and apply the RST
    law. Estimation runs on scaled signals (``y / y_scale``, ``u / u_scale``) so that
    P is well conditioned; :attr:`theta` is reported in physical units.

    Parameters
    ----------
    model : ARXModel, optional
        Initial estimate (default :func:`env_model` of ``env``: H on the ARX envs,
        as the paper initialises from its offline model; the env's offline
        identification on EHA-Physical-v1).
    forgetting : float
        RLS forgetting factor lambda (default 0.99).
    covariance : float
        Initial covariance ``P0 = covariance * I`` in scaled units.
    reset_covariance : float, optional
        Covariance restored on a detected change (scaled units; default =
        covariance). The "trace" guard's bound stays ``trace(P0)``: set
        ``rls_kwargs={"max_trace": ...}`` to let a larger reset last beyond its
        first update.
    detector : str or object
        ``"innovation"`` (default), ``"cusum"``, ``"robust-cusum"``, ``"none"``, or
        a detector object with ``update(k, eps, phi, P) -> bool``, ``reset()`` and
        ``events``. ``"robust-cusum"`` (with ``rls_kwargs={"error_clip": 3 *
        noise / y_scale}``) ignores sensor spikes (in the loop, 50 um noise and
        the spikes fault, 10 seeds: 5.0 false alarms an hour against 924 for
        ``"innovation"``, none lost, delay 4 samples median, 6 max), but its
        persistence delays every reset: on the stress suite (20 seeds a family)
        it lost 33 episodes against 14 (with its own defaults). On the noisy
        nonlinear rig it is the better choice (:attr:`RIG_SETTINGS`). It tests a
        shift of the innovations' mean: changes whose innovations alternate in
        sign (a gain change of B) can go unseen (:attr:`SPIKE_SETTINGS`).
    detector_kwargs : dict, optional
        Arguments of the named detector.
    windup_guard : str
        RLS guard (default ``"trace"``: trace(P) never exceeds its reset level).
    rls_kwargs : dict, optional
        Further arguments of the estimator
        (:class:`~baselines.estimation.rls.RecursiveLeastSquares`), merged over
        :attr:`DEFAULT_RLS_KWARGS`. Its units are the scaled ones it estimates in:
        ``y / y_scale``, so ``dead_zone=5e-3`` is a 50 um zone on the raw prediction
        error at the default ``y_scale`` of 1 cm.
    y_scale, u_scale : float
        Scaling of position [m] and voltage [V] for estimation.
    cond_max : float
        Largest accepted condition number of the re-design's Sylvester matrix
        (default 1e8); a re-design above it fails and the last good one is kept.
    admissible : AdmissibleSet, bool or None
        Projection of the estimate onto an admissible set before each re-design
        (:func:`~baselines.design.admissible.project_arx`, written back into the
        estimator). ``True``: the set around the initial model (its B(1) times
        0.1..10, pole radius 1.3, zero radius 0.95). Default None (off: the paper
        has none). Measured on the stress suite (20 seeds a family, 200
        episodes): 10 lost where the oracle survives, 14 without; not in
        :attr:`ROBUST_SETTINGS`, whose faster re-identification loses none.
    design_check : float or None
        Closed-loop pole radius bound of the design check
        (:class:`SafeAdaptation`): a candidate that fails it on the estimate or
        on the model of the last accepted design is rejected and the last good
        design kept. Default None (off). Measured at 0.98 (20 seeds a family):
        14 lost, as without it, and median ratios up to 23x: after a large
        change every step of the estimate fails against the stale model, so the
        stale design is kept.
    excitation_gate : float
        Skip the estimator's update (and the detector) on samples where the
        applied command barely moved: ``max |u(k-i) - u(k-i-1)|``, i = 1..3,
        below this level [V]. Without excitation the data say nothing about B,
        and forgetting lets the estimate drift. Default 0 (off). Measured at
        0.05 V (20 seeds a family): 9 lost against 14, but higher medians
        (``two_changes`` 1.52x against 1.15x) and Table 2 moved by 1.6e-3.
    estimator : {"rls", "els"}
        ``"rls"`` (default, the paper's) or ``"els"``: extended least squares
        (:class:`~baselines.estimation.els.ExtendedLeastSquares`, C of order 3,
        the "trace" guard at 9 times the initial covariance, no error clip,
        ``rls_kwargs`` not accepted), consistent where the equation error is
        coloured (sensor noise). Measured (20 seeds a family): ``noise`` median
        1.003x the oracle (RLS 1.027x, worst 1.02x against 1.10x), 1 episode of
        200 lost where the oracle survives (RLS 14); on the retired EHA-Physical-v0
        (20 seeds) mean cost 1148.8 against RLS 1161.4, fixed 1140.4, oracle 1106.7.
    change_error_clip : float or None
        Error clip of the estimator's robust update (scaled units, as
        ``rls_kwargs["error_clip"]``) for the `change_clip_samples` updates after
        each detected change; its own clip (``rls_kwargs``) on the others. A tight
        clip keeps sensor spikes out of the estimate while the plant holds; a
        change confirmed by the detector then re-identifies at the loose clip.
        Needs the plain RLS with an error clip. Default None (off).
    change_clip_samples : int
        Updates the loose clip lasts after a detected change (default 50: the
        detectors' hold-off, 2.5 s at 20 Hz).
    b1_gate : (float, float) or None
        A candidate design is used only if its model's ``B(1) = sum(b)`` lies
        within ``lo .. hi`` times the initial model's; otherwise the design in use
        is kept (a :class:`DesignEvent` logs it) and the estimate is left alone.
        Right after a covariance reset the estimate passes through a B(1) near 0
        or of the wrong sign (``at_step`` seed 19: from 3.0e-3 to -0.7e-3 in two
        samples), and the design on it drives the valve to +-10 V. Default None
        (off). Measured with :meth:`robust` at (0.33, 10) (``self_tuning_gated``,
        docs/STRESS.md, 100 seeds a family): the worst ratio per family falls
        from 7.6 / 6.2 / 3.9 / 2.6 to 2.5 / 2.1 / 2.8 / 1.2 on
        ``three_changes`` / ``at_step`` / ``two_changes`` / ``random``, but on
        ``plant_stable`` and ``plant_unstable``, whose plants reach B(1) of 0.08x
        H, 1 and 5 episodes are lost (the gate rejects the true plant). At (0.05,
        20) none of those is lost but the plant families' medians and worst cases
        are worse than without the gate.
    multiple_models : MultipleModels, bool or None
        After each detected change keep the design in use (the *held* model) until
        the restarted estimate predicts better by the monitoring signal of
        :class:`MultipleModels` (``True``: its defaults); a candidate near the held
        model's B(1) is used before that. Default None (off). Measured with
        :meth:`robust` (``self_tuning_mm``, docs/STRESS.md, 100 seeds a family):
        none of 1000 episodes lost (as ``robust()``); the worst ratio per family
        falls from 7.6 / 7.2 / 6.2 / 5.3 / 3.9 / 2.6 to 2.7 / 2.6 / 1.6 / 2.4 / 2.7
        / 1.4 on ``three_changes`` / ``plant_unstable`` / ``at_step`` /
        ``plant_stable`` / ``two_changes`` / ``random`` (1.53 / 1.26 / 1.47 / 1.14
        to 1.51 / 1.13 / 1.47 / 1.14 on the others); 144 episodes above 1.2x the
        oracle against 192, but ``three_changes`` has fewer seeds within 1.2x (66 %
        against 71 %). Not in :meth:`robust`: issue 13's 1.2x is still not met.
    outlier_gate : OutlierGate, bool or None
        Validate each reading against the estimate's one-step prediction before
        the estimator, the detector and the law see it
        (:class:`~baselines.estimation.outliers.OutlierGate`; ``True``: its
        defaults): a single-sample outlier is replaced by the prediction, an error
        that persists to the next sample is the plant's and goes back into the
        history. Default None (off); :meth:`spikes` has it. Measured there
        (``scripts/reliability.py --parts spikes``, seeds 0-99): none of 200
        spike episodes lost against 1 + 1 without it.
    **kwargs
        As :class:`FixedPolePlacementController` (``env``, ``T``, ``t1``,
        ``integral``, ``anti_windup``, ``u_max``, ``layout``).

    Attributes
    ----------
    theta : ndarray, shape (6,)
        Current estimate ``[a1, a2, a3, b1, b2, b3]`` in physical units.
    reset_events : list of ResetEvent
        Covariance resets of this episode.
    design_events : list of DesignEvent
        Re-designs that failed (the last good design was kept).
    safety : SafeAdaptation
        The projection and the design check in use, with their counters.

    Notes
    -----
    With env= on a nonlinear plant (``EHA-Physical-v1``) and no `model`,
    the initial model is the env's offline identification
    (:func:`~baselines.identification.identify_offline_model`, seed 0, the env's
    id and keyword arguments), not the paper's H: H starts the loop far from the
    rig (measured on the retired EHA-Physical-v0: cost 2506 from H against 1164 from the
    offline model).
    """

    #: Detector defaults. The noise-level floor of 2e-3 (scaled units: 20 um) sits at a
    #: wire sensor's resolution: a lower floor on the noise-free plant makes the
    #: detector fire again on the small residual mismatch of a still-converging
    #: estimate (measured: 5 resets after the paper's change at floor 1 um, 1 at 20 um).
    DEFAULT_DETECTOR_KWARGS: dict[str, dict[str, Any]] = {
        "innovation": {"sigma_floor": 2e-3},
        "cusum": {"sigma_floor": 2e-3},
    }
    #: Estimator defaults: the robust update clips the normalised prediction error at
    #: 0.2 (scaled units: 2 mm), so that one sensor outlier moves the estimate by a
    #: bounded amount. The level is a trade-off, measured: after a 1 m spike the
    #: largest parameter jump is 3.6 unclipped, 0.70 at 0.2, 0.17 at 0.05; but a clip
    #: of 0.05 or 0.1 slows re-convergence after the large changes of EHA-Random-v0
    #: enough to lose the loop (2 of 20 seeds terminated at 0.1, 0 at 0.2). On the
    #: stress suite 0.2 is itself too tight (see :attr:`ROBUST_SETTINGS`).
    DEFAULT_RLS_KWARGS: dict[str, Any] = {"error_clip": 0.2}

    #: The settings of :meth:`robust`, chosen with the stress suite
    #: (``scripts/stress.py``; while choosing, 20 seeds of each of its 10 families:
    #: episodes lost where the oracle survives, out of 200; the defaults lose 14).
    #: Faster re-identification after a change is what saves them: an error clip of
    #: 1.0 instead of 0.2 (alone: 1 lost; no clip: 2) and a reset to 100 whose trace
    #: bound (600) lets it last (with the clip: 0 lost; with clip 1.0 and a reset
    #: to 30: 1 lost; with clip 0.2, a reset to 3: 31 lost). Over 100 seeds
    #: (docs/STRESS.md) these settings lose 0 of 1000 episodes, the defaults 49.
    #: Not the default: it moves the paper's Table 2 by 3e-4 (relative; the clip
    #: alone leaves it identical), and with the innovation detector a 1 m sensor
    #: spike kicks the estimate by 2.0 (0.70 with the defaults) and loses the loop.
    #: The batched controller runs it too.
    ROBUST_SETTINGS: dict[str, Any] = {
        "reset_covariance": 100.0,
        "rls_kwargs": {"error_clip": 1.0, "max_trace": 600.0},
    }

    #: The settings of :meth:`rig`, chosen with the stress suite's rig families
    #: (``EHA-Physical-v1`` with its 50 um sensor noise; ``docs/STRESS.md``): the
    #: MAD-scaled, clipped CUSUM detector in place of the innovation detector, the
    #: estimator's defaults otherwise. On the rig the innovation detector fires at
    #: nearly every reference step (the nonlinear plant's residual at a step, e.g.
    #: 9 resets in 37 s on ``rig_entrained_air`` seed 18, before its change), and
    #: every reset lets the noisy estimate wander: on ``rig_entrained_air`` and
    #: ``rig_pump_flow_loss`` the defaults end up worse than the fixed design.
    #: Measured while choosing (20 seeds a rig family; the mean ratio to the
    #: oracle's post-change cost; fixed 1.06 / 1.08): entrained air 1.028 (defaults
    #: 1.089, ``robust()`` 1.067, ``estimator="els"`` 1.090, forgetting 0.995
    #: 1.123, ``excitation_gate=0.05`` 1.088), pump flow loss 1.027 on 14 seeds
    #: (defaults 1.091, ``robust()`` 1.172); with the robust-cusum's recommended
    #: error clip (3 x noise, 0.015 scaled) one ``rig_supply_pressure_drop``
    #: episode of 20 costs 804 times the oracle's; the clip alone (innovation
    #: detector) gives 1.38 on entrained air. Over 100 seeds a family
    #: (``docs/STRESS.md``, rig section) it closes 90 / 87 / 56 / 87 / 36 / 76 % of
    #: the fixed-oracle gap on ``rig``, supply drop, entrained air, seal wear, load
    #: mass and pump flow loss (the defaults: 91 / 87 / -10 / 74 / 6 / -66 %) and
    #: costs 1.002 times the fixed design on valve wear, where the oracle is no
    #: better than fixed (defaults 1.016). Not the default: the paper's
    #: algorithm (Table 2) has the innovation detector, and on the ARX plants
    #: ``robust-cusum``'s persistence delays the resets (its ``detector`` entry).
    RIG_SETTINGS: dict[str, Any] = {"detector": "robust-cusum"}

    #: The settings of :meth:`spikes`, for a sensor with rare large outliers
    #: (:class:`~eha_gym.faults.SensorSpikes`, 50 um noise): the outlier gate
    #: (:class:`~baselines.estimation.outliers.OutlierGate`: a reading far from the
    #: estimate's one-step prediction, by a robust scale, is replaced by the
    #: prediction, in the estimator's data, its regressors and the law, unless the
    #: next sample shows the error persists), the robust-cusum detector
    #: (persistence: a spike alone cannot fire it), a tight error clip of 3 x the
    #: noise (0.015 scaled) while no change is detected, and :attr:`ROBUST_SETTINGS`'
    #: reset with a clip of 1.0 for the 50 updates after a detected change
    #: (``change_error_clip``). Measured by ``scripts/reliability.py --parts
    #: spikes`` (docs/RELIABILITY.md, "Spikes"; the paper's change under
    #: SensorSpikes() and 50 um noise, 1 change episode and 1 no-change episode of
    #: 120 s per seed): seeds 0-99 none of 200 lost, 0.3 false alarms an hour,
    #: delay 0.25 s median and max; unseen seeds 100-199 (``--first-seed 100``) none
    #: lost, 0.9 an hour, 0.25 s median, 0.5 s max. Without the gate: 1 + 1 lost
    #: (seeds 100-199: 4 + 0), each by a spike inside the loose window after a
    #: detected change (seed 1: a1 from -1.83 to -1.28 at one spike at 9.55 s, 2.25
    #: s after a reset); the defaults lose 12 + 9 (967 false alarms an hour),
    #: :meth:`robust` 9 + 17 (796 an hour). Not for plant changes without spikes:
    #: the detector tests a shift of the innovations' mean and misses changes whose
    #: innovations alternate in sign, so on the stress suite (docs/STRESS.md) it is
    #: close to the fixed design on ``gain_b``.
    SPIKE_SETTINGS: dict[str, Any] = {
        "detector": "robust-cusum",
        "reset_covariance": 100.0,
        "rls_kwargs": {"error_clip": 0.015, "max_trace": 600.0},
        "change_error_clip": 1.0,
        "change_clip_samples": 50,
        "outlier_gate": OutlierGate(),
    }

    @classmethod
    def spikes(
        cls, model: ARXModel | None = None, **kwargs: Any
    ) -> SelfTuningController:
        """The controller with :attr:`SPIKE_SETTINGS` (``kwargs`` override them)."""
        return cls(model, **{**cls.SPIKE_SETTINGS, **kwargs})

    @classmethod
    def rig(cls, model: ARXModel | None = None, **kwargs: Any) -> SelfTuningController:
        """The controller with :attr:`RIG_SETTINGS` (``kwargs`` override them).

        For the nonlinear rig with a noisy sensor (``EHA-Physical-v1``); the ARX
        scenarios keep :meth:`robust` or the defaults.
        """
        return cls(model, **{**cls.RIG_SETTINGS, **kwargs})

    @classmethod
    def robust(
        cls, model: ARXModel | None = None, **kwargs: Any
    ) -> SelfTuningController:
        """The controller with :attr:`ROBUST_SETTINGS` (``kwargs`` override them).

        A keyword given replaces the setting whole (``rls_kwargs`` too: pass
        ``max_trace`` with it). The paper's scenario is the default
        configuration's (``SelfTuningController()``).
        """
        return cls(model, **{**cls.ROBUST_SETTINGS, **kwargs})

    def __init__(
        self,
        model: ARXModel | None = None,
        *,
        forgetting: float = 0.99,
        covariance: float = 10.0,
        reset_covariance: float | None = None,
        detector: Any = "innovation",
        detector_kwargs: dict[str, Any] | None = None,
        windup_guard: Any = "trace",
        rls_kwargs: dict[str, Any] | None = None,
        y_scale: float = 0.01,
        u_scale: float = 1.0,
        cond_max: float = 1e8,
        admissible: AdmissibleSet | bool | None = None,
        design_check: float | None = None,
        excitation_gate: float = 0.0,
        estimator: str = "rls",
        change_error_clip: float | None = None,
        change_clip_samples: int = 50,
        b1_gate: tuple[float, float] | None = None,
        multiple_models: MultipleModels | bool | None = None,
        outlier_gate: OutlierGate | bool | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        if estimator not in ("rls", "els"):
            raise ValueError(f"estimator must be 'rls' or 'els', got {estimator!r}")
        self.estimator = estimator
        self.model = model if model is not None else env_model(kwargs.get("env"))
        if self.model.na != 3 or self.model.nb != 3:
            raise ValueError(
                "SelfTuningController estimates a 3rd-order ARX; got "
                f"na={self.model.na}, nb={self.model.nb}"
            )
        reset = covariance if reset_covariance is None else reset_covariance
        _check_positive(
            y_scale=y_scale,
            u_scale=u_scale,
            covariance=covariance,
            reset_covariance=reset,
        )
        self.excitation_gate = _nonnegative("excitation_gate", excitation_gate)
        # The settings, for the batched twin (predict on a batch).
        self._kwargs = dict(
            forgetting=forgetting,
            covariance=covariance,
            reset_covariance=reset_covariance,
            detector=detector,
            detector_kwargs=detector_kwargs,
            windup_guard=windup_guard,
            rls_kwargs=rls_kwargs,
            y_scale=y_scale,
            u_scale=u_scale,
            cond_max=cond_max,
            **kwargs,
        )
        if change_error_clip is not None:
            self._kwargs.update(
                change_error_clip=change_error_clip,
                change_clip_samples=change_clip_samples,
            )
        # The safe-adaptation options only when on: the batched twin refuses them.
        safe: dict[str, Any] = {
            "admissible": admissible,
            "design_check": design_check,
            "excitation_gate": excitation_gate,
            "estimator": None if estimator == "rls" else estimator,
            "multiple_models": multiple_models or None,
            "outlier_gate": outlier_gate or None,
        }
        self._kwargs.update({k: v for k, v in safe.items() if v not in (None, 0.0)})
        self.y_scale, self.u_scale = float(y_scale), float(u_scale)
        self._b_factor = self.u_scale / self.y_scale  # b_scaled = b * u_scale / y_scale
        self.covariance0 = float(covariance)
        self.reset_covariance = float(reset)
        self.cond_max = float(cond_max)
        self._build_parts(
            (detector, detector_kwargs),
            (forgetting, windup_guard, rls_kwargs),
            (admissible, design_check),
        )
        self._set_change_clip(change_error_clip, change_clip_samples)
        self._set_b1_gate(b1_gate)
        self._set_multiple_models(multiple_models)
        self._set_outlier_gate(outlier_gate)
        # The estimate of the latest re-design and its outcome (None: it failed, with
        # that reason), to skip the work when the estimate has not moved.
        self._last_theta: list[float] | None = None
        self._last_failure: str | None = None
        # Known detectors get the innovation normalised here (P = None): the same z,
        # without a copy of P and a second phi' P phi.
        self._normalise_here = type(self.detector) in _NORMALISED_HERE

    def _build_parts(
        self,
        detection: tuple[Any, dict[str, Any] | None],
        estimation: tuple[float, Any, dict[str, Any] | None],
        safety: tuple[AdmissibleSet | bool | None, float | None],
    ) -> None:
        """The detector, the estimator, the initial design, the designer, the guards."""
        dt = self.dt = self.model.dt
        self.detector = self._build_detector(*detection, dt)
        self._theta0_scaled = self._to_scaled(self.model.theta)
        forgetting, windup_guard, rls_kwargs = estimation
        if self.estimator == "els":
            if rls_kwargs:
                raise ValueError(
                    f"rls_kwargs {rls_kwargs!r} given with estimator='els'"
                )
            self.rls: Any = _ControllerELS(
                self._theta0_scaled, self.covariance0, forgetting
            )
        else:
            self.rls = _ControllerRLS(
                self._theta0_scaled,
                self.covariance0,
                forgetting,
                windup_guard=windup_guard,
                **{**self.DEFAULT_RLS_KWARGS, **(rls_kwargs or {})},
            )
        self._initial_design = design_pole_placement(
            self.model.A, self.model.B, self.T, integral=self.integral
        )
        self._set_design(self._initial_design)
        self.design_events: list[DesignEvent] = []
        self.history = _History(self._b_factor)
        self.designer = SylvesterDesigner(self.T, self.integral, self.cond_max)
        admissible, design_check = safety
        self.safety = SafeAdaptation(
            _admissible_set(admissible, self.model),
            design_check,
            self.cond_max,
            self.model,
        )

    def _set_b1_gate(self, gate: tuple[float, float] | None) -> None:
        """Check and keep ``b1_gate`` (and the initial model's B(1) it scales)."""
        self.b1_gate: tuple[float, float] | None = None
        self._b1_model = float(np.sum(self.model.B))
        if gate is None:
            return
        lo, hi = (float(v) for v in gate)
        if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo < hi):
            raise ValueError(f"b1_gate must be (lo, hi) with 0 < lo < hi, got {gate!r}")
        if not (math.isfinite(self._b1_model) and self._b1_model != 0.0):
            raise ValueError(
                f"b1_gate needs an initial model with B(1) != 0, got {self._b1_model!r}"
            )
        self.b1_gate = (lo, hi)
        self._kwargs["b1_gate"] = self.b1_gate

    def _set_multiple_models(self, mm: MultipleModels | bool | None) -> None:
        """Check and keep ``multiple_models`` (its supervisor, or None)."""
        self.multiple_models = _settings_or_none("multiple_models", mm, MultipleModels)
        self.supervisor = (
            None if self.multiple_models is None else _Supervisor(self.multiple_models)
        )
        # The estimate (scaled) of the design in use: the held model at a reset.
        self._design_theta = list(self._theta0_scaled.tolist())

    def _set_outlier_gate(self, gate: OutlierGate | bool | None) -> None:
        """Check and keep ``outlier_gate`` (its filter, or None)."""
        self.outlier_gate = _settings_or_none("outlier_gate", gate, OutlierGate)
        self._outliers = (
            None if self.outlier_gate is None else OutlierFilter(self.outlier_gate)
        )

    @property
    def replaced_samples(self) -> list[int]:
        """Samples ``k`` the outlier gate replaced this episode (none without it)."""
        return [] if self._outliers is None else list(self._outliers.replaced)

    def _set_change_clip(self, clip: float | None, samples: int) -> None:
        """Check and keep the loose clip after a change (``change_error_clip``)."""
        self.change_error_clip = None if clip is None else float(clip)
        if int(samples) != samples or samples < 1:
            raise ValueError(
                f"change_clip_samples must be an integer >= 1, got {samples!r}"
            )
        self.change_clip_samples = int(samples)
        self._loose_left = 0
        if clip is None:
            return
        _check_positive(change_error_clip=float(clip))
        if not getattr(self.rls, "fast", False) or self.rls.error_clip is None:
            raise ValueError(
                "change_error_clip needs the plain RLS estimator with an error clip "
                "(rls_kwargs error_clip set, no other option); got estimator="
                f"{self.estimator!r}, rls_kwargs={self._kwargs['rls_kwargs']!r}"
            )
        self._tight_clip = self.rls.error_clip

    def _build_detector(
        self, detector: Any, detector_kwargs: dict[str, Any] | None, dt: float
    ) -> Any:
        if isinstance(detector, str):
            kw = dict(self.DEFAULT_DETECTOR_KWARGS.get(detector, {}))
            kw.update(detector_kwargs or {})
            return make_detector(detector, dt=dt, **kw)
        if detector_kwargs:
            raise ValueError("detector_kwargs given with a detector object")
        return detector

    def _make_batched(self, n_envs: int) -> Any:
        from baselines.control.batched import BatchedSelfTuningController

        return BatchedSelfTuningController(n_envs, self.model, **self._kwargs)

    @property
    def b_factor(self) -> float:
        """``u_scale / y_scale``: ``b_scaled = b * b_factor`` (a's are unscaled)."""
        return self._b_factor

    @property
    def initial_estimate_scaled(self) -> np.ndarray:
        """The estimate every episode starts from, scaled units, shape (6,)."""
        return self._theta0_scaled.copy()

    def _to_scaled(self, theta: np.ndarray) -> np.ndarray:
        out = np.array(theta, dtype=np.float64)
        out[3:] *= self._b_factor
        return out

    @property
    def theta(self) -> np.ndarray:
        """Current estimate ``[a1, a2, a3, b1, b2, b3]`` in physical units."""
        out = np.array(self.rls.theta_list())
        out[3:] /= self._b_factor
        return out

    @property
    def reset_events(self) -> list[ResetEvent]:
        """Covariance resets of this episode (time, statistic, reason)."""
        return list(self.detector.events)

    def reset(self) -> None:
        """Start an episode from the initial model H with the initial covariance."""
        super().reset()
        self.rls.reset(theta=self._theta0_scaled, covariance=self.covariance0)
        self.detector.reset()
        self._set_design(self._initial_design)
        self.design_events = []
        self.history = _History(self._b_factor)
        self._last_theta = None
        self._last_failure = None
        self.safety.reset()
        if self.supervisor is not None:
            self.supervisor.reset()
            self._design_theta = list(self._theta0_scaled.tolist())
        if self.change_error_clip is not None:
            self._loose_left = 0
            self.rls.error_clip = self._tight_clip
        if self._outliers is not None:
            self._outliers.reset()

    def _redesign(self) -> None:
        ts = self.rls.theta_list()
        bf = self._b_factor
        th = [ts[0], ts[1], ts[2], ts[3] / bf, ts[4] / bf, ts[5] / bf]
        safety = self.safety
        projected = (
            safety.project(th)
            if safety.admissible is not None and math.isfinite(sum(th))
            else None
        )
        if projected is not None:
            th = projected
            self.rls.set_theta([*th[:3], th[3] * bf, th[4] * bf, th[5] * bf])
        if th == self._last_theta:
            # Same estimate, same outcome: nothing to re-do (a failure is logged again,
            # as a fresh attempt would).
            if self._last_failure is not None:
                self.design_events.append(
                    DesignEvent(self._k, self._k * self.dt, self._last_failure)
                )
            return
        self._last_theta = th
        self._last_failure = None
        try:
            if not math.isfinite(sum(th)):
                raise ValueError(f"non-finite estimate {th}")
            B1 = 0.0 + th[3] + th[4] + th[5]
            if abs(B1) < 1e-6:
                raise ValueError(f"estimated B(1) = {B1:.3g} is too close to 0")
            if self.b1_gate is not None:
                self._gate(B1)
            fast = self.designer.solve(th) if self.designer.usable else None
            if fast is not None:
                F, G, Kf = fast
                if safety.design_radius is not None:
                    self._check(th, F, G)
                if self._set_law(F, G, Kf, self._design_builder_for(th, F, G, Kf)):
                    self._designed(th)
                    return
            A = np.r_[1.0, th[:3]]
            B = np.r_[0.0, th[3:]]
            design = design_pole_placement(
                A, B, self.T, integral=self.integral, cond_max=self.cond_max
            )
            if fast is None:
                self._check(th, design.F, design.G)
        except ValueError as e:  # NotCoprimeError is a ValueError
            self._last_failure = str(e)
            self.design_events.append(DesignEvent(self._k, self._k * self.dt, str(e)))
            return
        self._set_design(design)
        self._designed(th)

    def _designed(self, th: list[float]) -> None:
        """Keep the estimate (physical units) of the design now in use."""
        if self.supervisor is not None:
            bf = self._b_factor
            self._design_theta = [*th[:3], th[3] * bf, th[4] * bf, th[5] * bf]

    def _gate(self, B1: float) -> None:
        """The B(1) gate: ValueError (the last design is kept) outside its range."""
        lo, hi = self.b1_gate  # type: ignore[misc]
        ratio = B1 / self._b1_model
        if not lo <= ratio <= hi:
            raise ValueError(
                f"B(1) gate: estimated B(1) = {B1:.3g} is {ratio:.3g} times the "
                f"initial model's, outside [{lo:g}, {hi:g}]"
            )

    def _check(self, th: list[float], F: Any, G: Any) -> None:
        """The design check: ValueError (the candidate is not used) if it fails."""
        reason = self.safety.check(th, F, G)
        if reason is not None:
            raise ValueError(reason)

    def _design_builder_for(
        self,
        th: list[float],
        F: tuple[float, ...],
        G: tuple[float, ...],
        Kf: float,
    ) -> Callable[[], PolePlacementDesign]:
        def build() -> PolePlacementDesign:
            cond = float(np.linalg.cond(self.designer.sylvester(th)))
            return PolePlacementDesign(
                A=np.r_[1.0, th[:3]],
                B=np.r_[0.0, th[3:]],
                T=self.T,
                F=np.array(F),
                G=np.array(G),
                Kf=Kf,
                integral=self.integral,
                condition_number=cond,
            )

        return build

    def _act_one(self, obs: list[float]) -> float:
        r, y, u = self._parse(obs)
        ys, us = self.y_scale, self.u_scale
        rls = self.rls
        outlier = False
        if self._outliers is not None:  # y(k) may be replaced by its prediction
            y, outlier = self._outliers.validate(
                self._k, y, u, rls.theta_list(), ys, us
            )
        phi = [-y[1] / ys, -y[2] / ys, -y[3] / ys, u[0] / us, u[1] / us, u[2] / us]
        gate = self.excitation_gate
        if outlier:
            phi = []  # an outlier: no update, no detection
        elif gate and max(abs(u[0] - u[1]), abs(u[1] - u[2]), abs(u[2] - u[3])) < gate:
            phi = []  # not excited: no update, no detection, the design kept
        if self._k > 0 and any(phi):
            if self._normalise_here:
                eps, xi, tr = rls.step(phi, y[0] / ys)
                # The detector's own normalisation (its _prepare), from the RLS's xi.
                if not (math.isfinite(xi) and xi > -1.0):
                    raise ValueError(f"phi' P phi must be finite and > -1, got {xi!r}")
                fire = self.detector.update(
                    self._k, eps / math.sqrt(1.0 + xi), phi, None
                )
            else:
                P_prior = rls.covariance
                eps, _, tr = rls.step(phi, y[0] / ys)
                fire = self.detector.update(self._k, eps, np.array(phi), P_prior)
            sup = self.supervisor
            if fire:
                rls.reset(covariance=self.reset_covariance)
                tr = float(np.trace(rls.covariance))
                if self.change_error_clip is not None:
                    rls.error_clip = self.change_error_clip
                    self._loose_left = self.change_clip_samples
                if sup is not None:
                    sup.start(self._design_theta)
            elif self._loose_left:
                self._loose_left -= 1
                if not self._loose_left:
                    rls.error_clip = self._tight_clip
            if sup is None or not sup.active:
                self._redesign()
            elif not fire and sup.update(self._k, phi, y[0] / ys, eps):
                self._redesign()  # the fresh model takes over
            elif sup.trusts(rls.theta_list()):
                self._redesign()  # a candidate near the held model, used
        else:
            eps = 0.0
            tr = float(np.trace(rls.covariance))
        self.history.record(rls.theta_list(), eps * ys, tr)
        return self._law(r, y, u)
