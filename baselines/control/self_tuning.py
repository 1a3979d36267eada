"""The paper's indirect self-tuning pole-placement controller, single and batched.

:class:`SelfTuningController`: recursive least squares with forgetting and
covariance resetting estimates ``theta``; every sample the pole-placement controller
is re-designed from the estimate (indirect self-tuning, certainty equivalence). It is
not told when the plant changes: a change detector on the prediction error triggers
the covariance reset. :class:`BatchedSelfTuningController` runs N of them in one
``predict`` call.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines.control.batched_design import _BatchedRedesign
from baselines.control.estimators import (
    _NORMALISED_HERE,
    _BatchedControllerRLS,
    _ControllerRLS,
    _History,
    make_detector,
)
from baselines.control.policy import (
    DesignEvent,
    _BatchedRSTPolicy,
    _check_positive,
    _RSTPolicy,
    _settings_or_none,
    env_model,
    single_env,
)
from baselines.control.supervision import (
    DEFAULT_SUPERVISOR,
    MultipleModels,
    Supervisor,
    _BatchedSupervisor,
    _BatchedSwitching,
    _resolve_supervisor,
    _Supervisor,
    _Switching,
    candidate_settings,
    closed_loop_spec,
)
from baselines.design.pole_placement import PolePlacementDesign, design_pole_placement
from baselines.design.sylvester import BoolArray, FloatArray, SylvesterDesigner
from baselines.estimation.change_detection import BatchedInnovationDetector, ResetEvent
from baselines.estimation.outliers import OutlierFilter, OutlierGate
from baselines.estimation.robust_detection import BatchedRobustCusumDetector
from eha_gym.core.models import ARXModel

__all__ = ["DEFAULT_SUPERVISOR", "BatchedSelfTuningController", "SelfTuningController"]

IntArray = NDArray[np.int_]


class SelfTuningController(_RSTPolicy):
    """The indirect self-tuning pole-placement controller: the paper's, or supervised.

    One *loop* is the paper's algorithm. Every sample: read ``phi(k) = [-y(k-1),
    -y(k-2), -y(k-3), u(k-1), u(k-2), u(k-3)]`` and ``y(k)`` from the observation,
    update the RLS estimate (Eqs. 8-10), let the change detector decide on a
    covariance reset, re-design ``F``, ``G`` and ``K_f`` from the estimate (Eqs.
    12-14, the correct Sylvester system), and apply the RST law. Estimation runs on
    scaled signals (``y / y_scale``, ``u / u_scale``) so that P is well
    conditioned; :attr:`theta` is reported in physical units.

    ``SelfTuningController()`` (no option of a loop given) runs
    :data:`DEFAULT_SUPERVISOR` over complete loops
    (:class:`~baselines.control.supervision.Supervisor`); :meth:`paper` is the
    paper's algorithm alone. Measured effects: docs/STRESS.md, docs/RELIABILITY.md.

    Parameters
    ----------
    model : ARXModel, optional
        Initial estimate (default :func:`~baselines.control.policy.env_model` of
        ``env``).
    supervisor : Supervisor, None or "auto"
        The supervisor over candidates, or None for one loop with the options
        below. ``"auto"`` (default): :data:`DEFAULT_SUPERVISOR` when no option of a
        loop is given, one loop otherwise (a supervisor with them: ValueError).
    forgetting : float
        RLS forgetting factor lambda (default 0.99).
    covariance : float
        Initial covariance ``P0 = covariance * I`` in scaled units.
    reset_covariance : float, optional
        Covariance restored on a detected change (scaled units; default =
        covariance). The "trace" guard's bound stays ``trace(P0)``
        (``rls_kwargs={"max_trace": ...}`` sets it).
    detector : str or object
        ``"innovation"`` (default), ``"cusum"``, ``"robust-cusum"``, ``"none"``, or
        a detector object with ``update(k, eps, phi, P) -> bool``, ``reset()`` and
        ``events``. ``"robust-cusum"`` ignores sensor spikes but tests a shift of the
        innovations' mean, so a change whose innovations alternate in sign (a gain
        change of B) can go unseen.
    detector_kwargs : dict, optional
        Arguments of the named detector.
    windup_guard : str
        RLS guard (default ``"trace"``: trace(P) never exceeds its reset level).
    rls_kwargs : dict, optional
        Further arguments of the estimator
        (:class:`~baselines.estimation.rls.RecursiveLeastSquares`), merged over
        :attr:`DEFAULT_RLS_KWARGS`, in scaled units (``y / y_scale``).
    y_scale, u_scale : float
        Scaling of position [m] and voltage [V] for estimation.
    cond_max : float
        Largest accepted condition number of the re-design's Sylvester matrix
        (default 1e8); a re-design above it fails and the last good one is kept.
    change_error_clip : float or None
        Error clip of the estimator's robust update (scaled units) for the
        `change_clip_samples` updates after each detected change; its own clip
        (``rls_kwargs``) on the others. Needs an error clip in ``rls_kwargs``.
        Default None (off).
    change_clip_samples : int
        Updates the loose clip lasts after a detected change (default 50).
    multiple_models : MultipleModels, bool or None
        After each detected change keep the design in use until the restarted
        estimate predicts better
        (:class:`~baselines.control.supervision.MultipleModels`; ``True``: its
        defaults). Default None (off).
    outlier_gate : OutlierGate, bool or None
        Replace single-sample outliers by the estimate's prediction
        (:class:`~baselines.estimation.outliers.OutlierGate`; ``True``: its
        defaults). Default None (off).
    **kwargs
        As :class:`~baselines.control.fixed.FixedPolePlacementController` (``env``,
        ``T``, ``t1``, ``integral``, ``anti_windup``, ``u_max``).

    Attributes
    ----------
    theta : ndarray, shape (6,)
        Current estimate ``[a1, a2, a3, b1, b2, b3]`` in physical units (of the
        active candidate under a supervisor, as every attribute of a loop).
    candidates : list of SelfTuningController
        The candidates of the supervisor (absent for one loop); :attr:`active` is
        the one in the loop, :attr:`switches` its changes.
    reset_events : list of ResetEvent
        Covariance resets of this episode.
    design_events : list of DesignEvent
        Re-designs that failed (the last good design was kept).
    """

    #: Defaults of the named detectors (not "none"): the noise-level floor (scaled
    #: units: 20 um).
    DEFAULT_DETECTOR_KWARGS: dict[str, Any] = {"sigma_floor": 2e-3}
    #: Estimator defaults: the robust update's clip (scaled units: 2 mm).
    DEFAULT_RLS_KWARGS: dict[str, Any] = {"error_clip": 0.2}

    @classmethod
    def preset(
        cls, name: str, model: ARXModel | None = None, **kwargs: Any
    ) -> SelfTuningController:
        """The controller of :data:`~baselines.control.presets.PRESETS` ``name``.

        ``kwargs`` override the preset's settings (a keyword replaces a setting
        whole: ``rls_kwargs`` too). ValueError for an unknown name, listing them.
        """
        from baselines.control.presets import preset

        return cls(model, **{**preset(name), **kwargs})

    @classmethod
    def paper(
        cls, model: ARXModel | None = None, **kwargs: Any
    ) -> SelfTuningController:
        """``preset("paper", ...)``: the paper's algorithm, one loop."""
        return cls.preset("paper", model, **kwargs)

    def __init__(
        self,
        model: ARXModel | None = None,
        *,
        supervisor: Supervisor | None | str = "auto",
        **kwargs: Any,
    ) -> None:
        sup = _resolve_supervisor(supervisor, [k for k in kwargs if k in _LOOP])
        self._switching: _Switching | None = None
        if sup is None:
            self._init_loop(model, **kwargs)
        else:
            super().__init__(**kwargs)
            self._init_supervised(model, sup, kwargs)

    def _init_loop(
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
        change_error_clip: float | None = None,
        change_clip_samples: int = 50,
        multiple_models: MultipleModels | bool | None = None,
        outlier_gate: OutlierGate | bool | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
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
            change_error_clip=change_error_clip,
            change_clip_samples=change_clip_samples,
            multiple_models=multiple_models,
            outlier_gate=outlier_gate,
            **kwargs,
        )
        self.y_scale, self.u_scale = float(y_scale), float(u_scale)
        #: ``u_scale / y_scale``: ``b_scaled = b * b_factor`` (a's are unscaled).
        self.b_factor = self.u_scale / self.y_scale
        self.covariance0 = float(covariance)
        self.reset_covariance = float(reset)
        self.cond_max = float(cond_max)
        dt = self.dt = self.model.dt
        self.detector = self._build_detector(detector, detector_kwargs, dt)
        self._theta0_scaled = self._to_scaled(self.model.theta)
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
        self.history = _History(self.b_factor)
        self.designer = SylvesterDesigner(self.T, self.integral, self.cond_max)
        self._set_change_clip(change_error_clip, change_clip_samples)
        mm = _settings_or_none("multiple_models", multiple_models, MultipleModels)
        self.multiple_models = mm
        self.supervisor = None if mm is None else _Supervisor(mm)
        # The estimate (scaled) of the design in use: the held model at a reset.
        self._design_theta = list(self._theta0_scaled.tolist())
        gate = _settings_or_none("outlier_gate", outlier_gate, OutlierGate)
        self.outlier_gate = gate
        self._outliers = None if gate is None else OutlierFilter(gate)
        # The estimate of the latest re-design and its outcome (None: it failed, with
        # that reason), to skip the work when the estimate has not moved.
        self._last_theta: list[float] | None = None
        self._last_failure: str | None = None
        # Known detectors get the innovation normalised here (P = None): the same z,
        # without a copy of P and a second phi' P phi.
        self._normalise_here = type(self.detector) in _NORMALISED_HERE

    def _init_supervised(
        self, model: ARXModel | None, sup: Supervisor, common: dict[str, Any]
    ) -> None:
        """The candidates and the switching logic of a supervised controller."""
        self.model = model if model is not None else env_model(common.get("env"))
        self.candidates = [
            SelfTuningController(self.model, **candidate_settings(c, common))
            for c in sup.candidates
        ]
        first = self.candidates[0]
        self.dt = first.dt
        self._kwargs = dict(common, supervisor=sup)
        spec = closed_loop_spec(first.initial_design)
        self._switching = _Switching(sup, len(self.candidates), *spec)
        self._follow(first)
        self._events: list[ResetEvent] = []

    def __getattr__(self, name: str) -> Any:
        # A supervised controller reads what it does not hold from its active
        # candidate (theta, rls, detector, history, reset_events, ...).
        d = self.__dict__
        if name.startswith("__") or d.get("_switching") is None:
            raise AttributeError(name)
        return getattr(d["candidates"][d["_switching"].active], name)

    @property
    def active(self) -> SelfTuningController | None:
        """The candidate in the loop (None: a single loop)."""
        sw = self._switching
        return None if sw is None else self.candidates[sw.active]

    @property
    def switches(self) -> list[tuple[int, int]]:
        """``(k, candidate)`` of each switch of this episode (none: a single loop)."""
        return [] if self._switching is None else list(self._switching.switches)

    def _follow(self, cand: SelfTuningController) -> None:
        """Report the active candidate's law as this controller's."""
        self._coeffs, self._A_aw = cand.law, cand.observer
        self._design = None
        self._design_builder = lambda: cand.design

    @property
    def initial_design(self) -> PolePlacementDesign:
        """The design every episode starts from (the initial model's)."""
        return self._initial_design

    def step(self, obs: list[float]) -> tuple[float, bool]:
        """One sample on an observation list: the command [V], and a reset acted.

        What :meth:`predict` does, without its checks and its scaling to [-1, 1].
        """
        n = len(self.reset_events)
        u = self._act_one(obs)
        self._k += 1
        return u, len(self.reset_events) > n

    def _act_supervised(self, obs: list[float]) -> float:
        sw = self._switching
        assert sw is not None
        r, y, u = self._parse(obs)
        proposals, fired = zip(*(c.step(obs) for c in self.candidates), strict=True)
        a = sw.choose(self._k, y[0], fired[sw.active])
        if fired[a]:  # a reset that acts on the loop
            self._events.append(self.candidates[a].reset_events[-1])
        sw.record(r, y, [proposals[a], *u], [c.law for c in self.candidates])
        self._follow(self.candidates[a])
        return proposals[a]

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
        if self.rls.error_clip is None:
            raise ValueError(
                "change_error_clip needs rls_kwargs with an error_clip; got "
                f"rls_kwargs={self._kwargs['rls_kwargs']!r}"
            )
        self._tight_clip = self.rls.error_clip

    def _build_detector(
        self, detector: Any, detector_kwargs: dict[str, Any] | None, dt: float
    ) -> Any:
        if isinstance(detector, str):
            kw = {} if detector == "none" else dict(self.DEFAULT_DETECTOR_KWARGS)
            kw.update(detector_kwargs or {})
            return make_detector(detector, dt=dt, **kw)
        if detector_kwargs:
            raise ValueError("detector_kwargs given with a detector object")
        missing = [m for m in ("update", "reset", "events") if not hasattr(detector, m)]
        if missing:
            raise ValueError(
                f"detector must be a name ('innovation', 'cusum', 'robust-cusum', "
                f"'none') or an object with update, reset and events; got "
                f"{detector!r} (no {', '.join(missing)})"
            )
        return detector

    def _make_batched(self, n_envs: int) -> Any:
        return BatchedSelfTuningController(n_envs, self.model, **self._kwargs)

    @property
    def initial_estimate_scaled(self) -> np.ndarray:
        """The estimate every episode starts from, scaled units, shape (6,)."""
        return self._theta0_scaled.copy()

    def _to_scaled(self, theta: np.ndarray) -> np.ndarray:
        out = np.array(theta, dtype=np.float64)
        out[3:] *= self.b_factor
        return out

    @property
    def theta(self) -> np.ndarray:
        """Current estimate ``[a1, a2, a3, b1, b2, b3]`` in physical units."""
        out = np.array(self.rls.theta_list())
        out[3:] /= self.b_factor
        return out

    @property
    def reset_events(self) -> list[ResetEvent]:
        """Covariance resets of this episode (time, statistic, reason).

        Under a supervisor: the resets of the candidate in the loop at the time.
        """
        if self._switching is not None:
            return list(self._events)
        return list(self.detector.events)

    def reset(self) -> None:
        """Start an episode from the initial model H with the initial covariance."""
        super().reset()
        if self._switching is not None:
            for c in self.candidates:
                c.reset()
            self._switching.reset()
            self._follow(self.candidates[0])
            self._events = []
            return
        self.rls.reset(theta=self._theta0_scaled, covariance=self.covariance0)
        self.detector.reset()
        self._set_design(self._initial_design)
        self.design_events = []
        self.history = _History(self.b_factor)
        self._last_theta = None
        self._last_failure = None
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
        bf = self.b_factor
        th = [ts[0], ts[1], ts[2], ts[3] / bf, ts[4] / bf, ts[5] / bf]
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
            fast = self.designer.solve(th) if self.designer.usable else None
            if fast is not None:
                F, G, Kf = fast
                if self._set_law(F, G, Kf, self._design_builder_for(th, F, G, Kf)):
                    self._designed(th)
                    return
            A = np.r_[1.0, th[:3]]
            B = np.r_[0.0, th[3:]]
            design = design_pole_placement(
                A, B, self.T, integral=self.integral, cond_max=self.cond_max
            )
        except ValueError as e:  # NotCoprimeError is a ValueError
            self._last_failure = str(e)
            self.design_events.append(DesignEvent(self._k, self._k * self.dt, str(e)))
            return
        self._set_design(design)
        self._designed(th)

    def _designed(self, th: list[float]) -> None:
        """Keep the estimate (physical units) of the design now in use."""
        if self.supervisor is not None:
            bf = self.b_factor
            self._design_theta = [*th[:3], th[3] * bf, th[4] * bf, th[5] * bf]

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
        if self._switching is not None:
            return self._act_supervised(obs)
        r, y, u = self._parse(obs)
        ys, us = self.y_scale, self.u_scale
        rls = self.rls
        outlier = False
        if self._outliers is not None:  # y(k) may be replaced by its prediction
            y, outlier = self._outliers.validate(
                self._k, y, u, rls.theta_list(), ys, us
            )
        phi = [-y[1] / ys, -y[2] / ys, -y[3] / ys, u[0] / us, u[1] / us, u[2] / us]
        if outlier:
            phi = []  # an outlier: no update, no detection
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


#: The options of a single loop (any of them given: no supervisor).
_LOOP = frozenset(inspect.signature(SelfTuningController._init_loop).parameters) - {
    "self",
    "model",
    "kwargs",
}


class BatchedSelfTuningController(_BatchedRedesign, _BatchedRSTPolicy):
    """N copies of :class:`~baselines.control.self_tuning.SelfTuningController`.

    Parameters
    ----------
    n_envs : int
        Number of envs N.
    model : ARXModel, optional
        Initial estimate (default H).
    **kwargs
        As :class:`~baselines.control.self_tuning.SelfTuningController`. One loop
        runs on columns: the detector ``"innovation"``, ``"robust-cusum"``
        (:class:`~baselines.estimation.robust_detection.BatchedRobustCusumDetector`)
        or ``"none"``, with ``forgetting``, ``covariance``,
        ``reset_covariance``, ``detector_kwargs``, ``change_error_clip``,
        ``change_clip_samples`` (a clip per row), ``multiple_models`` (a held
        model per row), ``windup_guard``, ``rls_kwargs``, ``y_scale``,
        ``u_scale``, ``cond_max``, ``env``, ``T``, ``t1``, ``integral``,
        ``anti_windup``, ``u_max``. Under a supervisor (the default)
        each candidate is such a batched loop and the switching runs per row.

    Attributes
    ----------
    theta : ndarray, shape (N, 6)
        Current estimates in physical units (of each row's active candidate under
        a supervisor).
    design_events : list of (int, DesignEvent)
        Failed re-designs (row, event); the row kept its last good design. Under a
        supervisor: those of each row's active candidate.
    candidates : list of BatchedSelfTuningController
        The candidates of the supervisor (absent for one loop); :attr:`active` is
        each row's candidate in the loop, :attr:`switches` its changes.
    detector : object
        Its ``events``: ``(row, k, time, statistic, reason)`` of the covariance
        resets of each row's episode (under a supervisor: those of the candidate
        in the loop at the time, as the single controller's ``reset_events``).

    Raises
    ------
    ValueError
        For any argument the single controller rejects and, for one loop, another
        detector (``"cusum"``, a detector object) or the single controller's
        ``outlier_gate``: the kernel has none.

    Notes
    -----
    Every row gets the single controller's operations in the same order (one
    masked RLS step, detector, re-design stack and law per call; under a
    supervisor, every candidate's call, then each row's switching).
    """

    def __init__(
        self, n_envs: int, model: ARXModel | None = None, **kwargs: Any
    ) -> None:
        if "env" in kwargs:
            kwargs["env"] = single_env(kwargs["env"])
        sup = _resolve_supervisor(
            kwargs.get("supervisor", "auto"), [k for k in kwargs if k in _LOOP]
        )
        proto = SelfTuningController(model, **kwargs)
        super().__init__(n_envs, proto)
        self._switching: _BatchedSwitching | None = None
        if sup is not None:
            self._init_supervised(proto, sup, kwargs)
            return
        detector = kwargs.pop("detector", "innovation")
        detector_kwargs = kwargs.pop("detector_kwargs", None)
        rls_kwargs = kwargs.pop("rls_kwargs", None)
        forgetting = kwargs.pop("forgetting", 0.99)
        windup_guard = kwargs.pop("windup_guard", "trace")
        kwargs.pop("supervisor", None)
        if detector not in ("innovation", "robust-cusum", "none"):
            raise ValueError(
                "BatchedSelfTuningController supports detector 'innovation', "
                f"'robust-cusum' or 'none', got {detector!r}"
            )
        if kwargs.get("outlier_gate") not in (None, False):
            raise ValueError(
                "BatchedSelfTuningController does not support outlier_gate="
                f"{kwargs['outlier_gate']!r} (only None); use SelfTuningController, "
                "one per env"
            )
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
        self.detector: Any = None
        if detector != "none":
            kw = dict(SelfTuningController.DEFAULT_DETECTOR_KWARGS)
            kw.update(detector_kwargs or {})
            cls = (
                BatchedInnovationDetector
                if detector == "innovation"
                else BatchedRobustCusumDetector
            )
            self.detector = cls(N, dt=self.dt, **kw)
        # The loose error clip after a detected change (change_error_clip): the
        # clip of each row, and the updates its loose clip has left.
        self.change_error_clip = proto.change_error_clip
        self.change_clip_samples = proto.change_clip_samples
        self._tight_clip = self.rls.error_clip
        self._loose_left = np.zeros(N, dtype=np.int64)
        if self.change_error_clip is not None:
            self.rls.error_clip = np.full(N, self._tight_clip)
        # multiple_models: a held model per row, and the estimate (scaled
        # columns) of each row's design in use.
        self.multiple_models = proto.multiple_models
        self.supervisor: _BatchedSupervisor | None = None
        if self.multiple_models is not None:
            self.supervisor = _BatchedSupervisor(self.multiple_models, N)
            self._design_theta = np.repeat(
                self.initial_estimate_scaled[:, None], N, axis=1
            )
        self._init_redesign(proto.cond_max)
        self._law0 = proto.law
        self._set_rows(slice(None), *self._law0)

    def _init_supervised(
        self, proto: SelfTuningController, sup: Supervisor, kwargs: dict[str, Any]
    ) -> None:
        """The candidates as batched loops, and the switching of each row."""
        self.model, self.dt = proto.model, proto.dt
        common = {k: v for k, v in kwargs.items() if k != "supervisor"}
        self.candidates = [
            BatchedSelfTuningController(
                self.n_envs, self.model, **candidate_settings(c, common)
            )
            for c in sup.candidates
        ]
        spec = closed_loop_spec(proto.candidates[0].initial_design)
        self._switching = _BatchedSwitching(sup, self.candidates, *spec)
        self.detector = self._switching  # its events: the resets that acted

    @property
    def active(self) -> IntArray | None:
        """Each row's candidate in the loop, shape (N,) (None: one loop)."""
        sw = self._switching
        return None if sw is None else sw.active.copy()

    @property
    def switches(self) -> list[list[tuple[int, int]]]:
        """Per row: ``(k, candidate)`` of each switch this episode (one loop: none)."""
        sw = self._switching
        if sw is None:
            return [[] for _ in range(self.n_envs)]
        return [list(s) for s in sw.switches]

    @property
    def design_events(self) -> list[tuple[int, DesignEvent]]:
        """Failed re-designs ``(row, event)`` (of each row's active candidate)."""
        sw = self._switching
        return self._design_events if sw is None else sw.design_events()

    @property
    def theta(self) -> FloatArray:
        """Current estimates ``[a1, a2, a3, b1, b2, b3]``, physical units, (N, 6)."""
        if self._switching is not None:
            return self._switching.theta()
        out = self.rls.estimate_columns().T.copy()
        out[:, 3:] /= self.b_factor
        return out

    def _reset_rows(self, rows: BoolArray) -> None:
        if self._switching is not None:
            self._switching.reset(rows)
            return
        self.rls.reset(mask=rows, theta=self.initial_estimate_scaled)
        if self.detector is not None:
            self.detector.reset(rows)
        if self.change_error_clip is not None:
            self._loose_left[rows] = 0
            self.rls.error_clip[rows] = self._tight_clip
        if self.supervisor is not None:
            self.supervisor.reset(rows)
            self._design_theta[:, rows] = self.initial_estimate_scaled[:, None]
        self._set_rows(rows, *self._law0)
        self._forget_designs(rows)

    def _update_clips(self, fire: BoolArray, rows: BoolArray) -> None:
        """The single controller's clip switch, per row (``change_error_clip``)."""
        clip, left = self.rls.error_clip, self._loose_left
        clip[fire] = self.change_error_clip
        left[fire] = self.change_clip_samples
        count = rows & ~fire & (left > 0)
        left[count] -= 1
        clip[count & (left == 0)] = self._tight_clip

    def _act(self, obs: FloatArray) -> FloatArray:
        return self._sample(obs)[0]

    def step(self, obs: FloatArray) -> tuple[FloatArray, BoolArray]:
        """One sample on observations (N, n_obs): the commands [V], where a reset acted.

        What :meth:`predict` does, without its checks and its scaling to [-1, 1]
        (the single controller's :meth:`SelfTuningController.step`, on rows).
        """
        out = self._sample(obs)
        self._k += 1
        return out

    def _sample(self, obs: FloatArray) -> tuple[FloatArray, BoolArray]:
        if self._switching is not None:
            return self._switching.step(obs, self._k, *self._parse(obs))
        return self._step(obs)

    def _step(self, obs: FloatArray) -> tuple[FloatArray, BoolArray]:
        """One sample of one loop: the commands [V], the rows whose detector fired."""
        r, y, u = self._parse(obs)
        ys, us = self.y_scale, self.u_scale
        phi = np.empty((6, self.n_envs))
        # -y / ys: the single controller computes (-y) / ys; x / -c == -x / c exactly.
        np.divide(y[1:4], -ys, out=phi[:3])
        np.divide(u[0:3], us, out=phi[3:])
        rows = (self._k > 0) & phi.any(axis=0)
        fire = np.zeros(self.n_envs, dtype=bool)
        if rows.any():
            y0 = y[0] / ys
            eps, xi = self.rls.step(phi, y0, rows)
            if self.detector is not None:
                if not (np.isfinite(xi[rows]).all() and (xi[rows] > -1.0).all()):
                    raise ValueError(f"phi' P phi must be finite and > -1, got {xi}")
                fire = self.detector.update(self._k, eps / np.sqrt(1.0 + xi), rows)
                if fire.any():
                    self.rls.reset(mask=fire, covariance=self.reset_covariance)
                if self.change_error_clip is not None:
                    self._update_clips(fire, rows)
            redo = rows
            sup = self.supervisor
            if sup is not None:
                if fire.any():
                    sup.start(fire, self._design_theta)
                held = rows & sup.active
                redo = rows & ~held
                if held.any():
                    took = sup.update(self._k, held & ~fire, phi, y0, eps)
                    rest = held & ~took
                    trusted = sup.trusts(rest, self.rls.estimate_columns())
                    redo = redo | took | trusted
            if redo.any():
                self._redesign(redo)
        return self._law(r, y, u), fire
