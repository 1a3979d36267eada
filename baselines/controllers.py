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
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from baselines.change_detection import CusumDetector, InnovationDetector, NoReset, ResetEvent
from baselines.pole_placement import (
    DEFAULT_T1,
    PolePlacementDesign,
    anti_windup_polynomial,
    design_pole_placement,
    desired_polynomial,
    rst_step,
)
from baselines.optimal import OracleMPCController
from baselines.rls import RecursiveLeastSquares
from eha_gym.env import POSITION_SCALE, ObservationLayout
from eha_gym.models import ARXModel, ModelSchedule, paper_models

__all__ = [
    "FixedPolePlacementController",
    "SelfTuningController",
    "OracleController",
    "DesignEvent",
    "make_detector",
    "OracleMPCController",
]


@dataclass(frozen=True)
class DesignEvent:
    """A re-design that failed; the controller kept its last good design."""

    k: int
    time: float
    reason: str


def _layout_from(env: Any, layout: ObservationLayout | None) -> tuple[ObservationLayout, float]:
    if env is not None:
        base = env.unwrapped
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
        self.T = np.asarray(desired_polynomial(t1) if T is None else T, dtype=np.float64)
        self.integral = bool(integral)
        self._aw_spec = anti_windup
        self._scale = self.layout.position_scale
        self._pos = self.layout.position
        self._act = self.layout.action
        self.design: PolePlacementDesign | None = None
        self._coeffs: tuple[tuple[float, ...], tuple[float, ...], float] = ((1.0,), (0.0,), 0.0)
        self._A_aw: tuple[float, ...] | None = None
        self._v_hist: list[float] = []
        self._k = 0

    # --------------------------------------------------------------- the law
    def _set_design(self, design: PolePlacementDesign) -> None:
        self.design = design
        F, G, Kf = design.control_law_coefficients()
        self._coeffs = (tuple(F), tuple(G), float(Kf))
        if self._aw_spec is None:
            # Deadbeat observer: the law F u = K_f r - G y run on the applied commands.
            A_aw: tuple[float, ...] = (1.0,) + (0.0,) * (len(F) - 1)
        else:
            A_aw = tuple(anti_windup_polynomial(design, self._aw_spec))
        self._A_aw = A_aw
        if len(self._v_hist) != len(F) - 1:
            self._v_hist = [0.0] * (len(F) - 1)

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

    def _parse(self, obs: np.ndarray) -> tuple[float, list[float], list[float]]:
        s = self._scale
        r = float(obs[0]) * s
        y = [float(v) * s for v in obs[self._pos]]
        u = [float(v) * self.u_max for v in obs[self._act]]
        return r, y, u

    # ------------------------------------------------------------ SB3 protocol
    def reset(self) -> None:
        """Forget the episode (call at every episode start)."""
        self._k = 0
        self._v_hist = [0.0] * len(self._v_hist)

    def _act_one(self, obs: np.ndarray) -> float:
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
        batch of one, ``(1, n_obs)``, as SB3's ``evaluate_policy`` passes it.
        """
        obs = np.asarray(observation, dtype=np.float64)
        batched = obs.ndim == 2
        if batched:
            if obs.shape[0] != 1:
                raise ValueError(
                    f"{type(self).__name__} acts on one env at a time; got a batch of "
                    f"{obs.shape[0]} observations"
                )
            obs = obs[0]
        if obs.shape != (self.layout.size,):
            raise ValueError(
                f"observation must have shape ({self.layout.size},), got {np.shape(observation)}"
            )
        if not np.all(np.isfinite(obs)):
            raise ValueError(f"observation must be finite, got {obs.tolist()}")
        if episode_start is not None and bool(np.asarray(episode_start).reshape(-1)[0]):
            self.reset()
        u = self._act_one(obs)
        self._k += 1
        a = np.array([u / self.u_max])
        return (a[None, :] if batched else a), state


class FixedPolePlacementController(_RSTPolicy):
    """The paper's fixed pole-placement controller: designed once, never updated.

    Parameters
    ----------
    model : ARXModel, optional
        Design model (default: the paper's H, sign-consistent reading).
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
        self.model = model if model is not None else paper_models()[0]
        self._set_design(
            design_pole_placement(self.model.A, self.model.B, self.T, integral=self.integral)
        )

    def _act_one(self, obs: np.ndarray) -> float:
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
    **kwargs
        As :class:`FixedPolePlacementController`.

    Notes
    -----
    At step k the command u(k) first acts on y(k+1), so the oracle uses the design of
    the model that produces sample k+1.
    """

    def __init__(self, env: Any = None, schedule: ModelSchedule | None = None, **kwargs: Any) -> None:
        super().__init__(env=env, **kwargs)
        self._env = env
        self._fixed_schedule = schedule
        self._cache: dict[int, PolePlacementDesign] = {}
        self._load_schedule()

    def _load_schedule(self) -> None:
        if self._env is not None and getattr(self._env.unwrapped, "_k", -1) >= 0:
            sched = self._env.unwrapped.schedule
        elif self._fixed_schedule is not None:
            sched = self._fixed_schedule
        else:
            from eha_gym.models import paper_schedule

            sched = paper_schedule()
        self.schedule = sched
        self._designs = [
            design_pole_placement(m.A, m.B, self.T, integral=self.integral) for m in sched.models
        ]
        self._changes = list(sched.change_samples())
        self._entry = 0
        self._set_design(self._designs[0])

    def reset(self) -> None:
        """Start an episode: re-read the schedule from the env."""
        super().reset()
        self._load_schedule()

    def _act_one(self, obs: np.ndarray) -> float:
        nxt = self._k + 1
        while self._entry < len(self._changes) and nxt >= self._changes[self._entry]:
            self._entry += 1
            self._set_design(self._designs[self._entry])
        r, y, u = self._parse(obs)
        return self._law(r, y, u)


def make_detector(name: str = "innovation", dt: float = 0.05, **kwargs: Any) -> Any:
    """A change detector by name: ``"innovation"``, ``"cusum"`` or ``"none"``."""
    factories: dict[str, Callable[..., Any]] = {
        "innovation": InnovationDetector,
        "cusum": CusumDetector,
        "none": NoReset,
    }
    if name not in factories:
        raise ValueError(f"unknown detector {name!r}; expected one of {sorted(factories)}")
    return factories[name](dt=dt, **kwargs)


@dataclass
class _History:
    theta: list[np.ndarray] = field(default_factory=list)
    eps: list[float] = field(default_factory=list)
    trace: list[float] = field(default_factory=list)


class SelfTuningController(_RSTPolicy):
    """The paper's self-tuning pole-placement controller (indirect, certainty equivalence).

    Every sample: read ``phi(k) = [-y(k-1), -y(k-2), -y(k-3), u(k-1), u(k-2), u(k-3)]``
    and ``y(k)`` from the observation, update the RLS estimate (Eqs. 8-10), let the
    change detector decide on a covariance reset, re-design ``F``, ``G`` and ``K_f``
    from the estimate (Eqs. 12-14, the correct Sylvester system), and apply the RST
    law. Estimation runs on scaled signals (``y / y_scale``, ``u / u_scale``) so that
    P is well conditioned; :attr:`theta` is reported in physical units.

    Parameters
    ----------
    model : ARXModel, optional
        Initial estimate (default H: the paper initialises from the offline model).
    forgetting : float
        RLS forgetting factor lambda (default 0.99).
    covariance : float
        Initial covariance ``P0 = covariance * I`` in scaled units.
    reset_covariance : float
        Covariance restored on a detected change (scaled units; default = covariance).
    detector : str or object
        ``"innovation"`` (default), ``"cusum"``, ``"none"``, or a detector object with
        ``update(k, eps, phi, P) -> bool``, ``reset()`` and ``events``.
    detector_kwargs : dict, optional
        Arguments of the named detector.
    windup_guard : str
        RLS guard (default ``"trace"``: trace(P) never exceeds its reset level).
    y_scale, u_scale : float
        Scaling of position [m] and voltage [V] for estimation.
    min_design_samples : int
        Keep the initial design for the first samples of an episode.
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
    """

    #: Detector defaults. The noise-level floor of 2e-3 (scaled units: 20 um) sits at a
    #: wire sensor's resolution: a lower floor on the noise-free plant makes the
    #: detector fire again on the small residual mismatch of a still-converging
    #: estimate (measured: 5 resets after the paper's change at floor 1 um, 1 at 20 um).
    DEFAULT_DETECTOR_KWARGS: dict[str, dict[str, Any]] = {
        "innovation": {"sigma_floor": 2e-3},
        "cusum": {"sigma_floor": 2e-3},
    }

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
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        self.model = model if model is not None else paper_models()[0]
        if self.model.na != 3 or self.model.nb != 3:
            raise ValueError(
                f"SelfTuningController estimates a 3rd-order ARX; got na={self.model.na}, "
                f"nb={self.model.nb}"
            )
        for name, value in (("y_scale", y_scale), ("u_scale", u_scale), ("covariance", covariance)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive and finite, got {value!r}")
        self.y_scale, self.u_scale = float(y_scale), float(u_scale)
        self._b_factor = self.u_scale / self.y_scale  # b_scaled = b * u_scale / y_scale
        self.covariance0 = float(covariance)
        self.reset_covariance = float(reset_covariance if reset_covariance is not None else covariance)
        self.cond_max = float(cond_max)
        dt = self.model.dt
        self.dt = dt
        if isinstance(detector, str):
            kw = dict(self.DEFAULT_DETECTOR_KWARGS.get(detector, {}))
            kw.update(detector_kwargs or {})
            self.detector = make_detector(detector, dt=dt, **kw)
        else:
            if detector_kwargs:
                raise ValueError("detector_kwargs given with a detector object")
            self.detector = detector
        self._theta0_scaled = self._to_scaled(self.model.theta)
        self.rls = RecursiveLeastSquares(
            self._theta0_scaled,
            self.covariance0,
            forgetting,
            windup_guard=windup_guard,
            **(rls_kwargs or {}),
        )
        self._initial_design = design_pole_placement(
            self.model.A, self.model.B, self.T, integral=self.integral
        )
        self._set_design(self._initial_design)
        self.design_events: list[DesignEvent] = []
        self.history = _History()

    def _to_scaled(self, theta: np.ndarray) -> np.ndarray:
        out = np.array(theta, dtype=np.float64)
        out[3:] *= self._b_factor
        return out

    @property
    def theta(self) -> np.ndarray:
        """Current estimate ``[a1, a2, a3, b1, b2, b3]`` in physical units."""
        out = self.rls.theta.copy()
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
        self.history = _History()

    def _redesign(self) -> None:
        th = self.theta
        A = np.r_[1.0, th[:3]]
        B = np.r_[0.0, th[3:]]
        try:
            if not np.all(np.isfinite(th)):
                raise ValueError(f"non-finite estimate {th.tolist()}")
            if abs(B.sum()) < 1e-6:
                raise ValueError(f"estimated B(1) = {B.sum():.3g} is too close to 0")
            design = design_pole_placement(A, B, self.T, integral=self.integral, cond_max=self.cond_max)
        except ValueError as e:  # NotCoprimeError is a ValueError
            self.design_events.append(DesignEvent(self._k, self._k * self.dt, str(e)))
            return
        self._set_design(design)

    def _act_one(self, obs: np.ndarray) -> float:
        r, y, u = self._parse(obs)
        ys, us = self.y_scale, self.u_scale
        phi = np.array([-y[1] / ys, -y[2] / ys, -y[3] / ys, u[0] / us, u[1] / us, u[2] / us])
        hist = self.history
        if self._k > 0 and np.any(phi):
            P_prior = self.rls.covariance
            eps = self.rls.update(phi, y[0] / ys)
            if self.detector.update(self._k, eps, phi, P_prior):
                self.rls.reset(covariance=self.reset_covariance)
            self._redesign()
        else:
            eps = 0.0
        hist.theta.append(self.theta)
        hist.eps.append(eps * ys)
        hist.trace.append(float(np.trace(self.rls.covariance)))
        return self._law(r, y, u)
