"""The paper's indirect self-tuning pole-placement controller, single and batched.

:class:`SelfTuningController`: recursive least squares with forgetting and
covariance resetting estimates ``theta``; every sample the pole-placement controller
is re-designed from the estimate (indirect self-tuning, certainty equivalence). It is
not told when the plant changes: a change detector on the prediction error triggers
the covariance reset. Its parts (estimator, detector, guards) are the settings
objects of :mod:`baselines.control.parts`. :class:`BatchedSelfTuningController`
runs N of them in one ``predict`` call.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict
from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines.control.batched_design import _BatchedRedesign, check_static_gain
from baselines.control.estimators import (
    _NORMALISED_HERE,
    _BatchedControllerRLS,
    _ControllerRLS,
    _History,
)
from baselines.control.parts import (
    RLS,
    Cusum,
    Guards,
    Innovation,
    RobustCusum,
    _check_part,
    _loop_parts,
)
from baselines.control.policy import (
    DesignEvent,
    _BatchedRSTPolicy,
    _RSTPolicy,
    env_model,
    single_env,
)
from baselines.control.presets import preset
from baselines.control.supervision import (
    DEFAULT_SUPERVISOR,
    Supervisor,
    _BatchedSupervisor,
    _BatchedSwitching,
    _Supervisor,
    _Switching,
    closed_loop_spec,
)
from baselines.control.withdrawal import _BatchedWithdrawal, _Withdrawal
from baselines.design.pole_placement import (
    DEFAULT_T1,
    PolePlacementDesign,
    design_pole_placement,
)
from baselines.design.sylvester import BoolArray, FloatArray, SylvesterDesigner
from baselines.estimation.batched_detection import BatchedInnovationDetector
from baselines.estimation.change_detection import (
    InnovationDetector,
    NoReset,
    ResetEvent,
)
from baselines.estimation.outliers import BatchedOutlierFilter, OutlierFilter
from baselines.estimation.reidentify import BatchedSampleBuffer, SampleBuffer
from baselines.estimation.robust_detection import BatchedRobustCusumDetector
from eha_gym.core.models import ARXModel

__all__ = ["DEFAULT_SUPERVISOR", "BatchedSelfTuningController", "SelfTuningController"]

IntArray = NDArray[np.int_]


class _Default:
    """Marks an argument left out: its documented default applies."""

    def __repr__(self) -> str:
        return "<default>"


#: An argument left out: its documented default applies.
_DEFAULT: Any = _Default()


class SelfTuningController(_Withdrawal, _RSTPolicy):
    """The indirect self-tuning pole-placement controller: the paper's, or supervised.

    One *loop* is the paper's algorithm. Every sample: read ``phi(k) = [-y(k-1),
    -y(k-2), -y(k-3), u(k-1), u(k-2), u(k-3)]`` and ``y(k)`` from the observation,
    update the RLS estimate (Eqs. 8-10), let the change detector decide on a
    covariance reset, re-design ``F``, ``G`` and ``K_f`` from the estimate (Eqs.
    12-14, the correct Sylvester system), and apply the RST law. Estimation runs on
    scaled signals (``y / y_scale``, ``u / u_scale``) so that P is well
    conditioned; :attr:`theta` is reported in physical units.

    A loop is built from three parts (:mod:`baselines.control.parts`); with the
    defaults it is the paper's (:meth:`paper`). ``SelfTuningController()`` runs
    :data:`DEFAULT_SUPERVISOR` over complete loops
    (:class:`~baselines.control.supervision.Supervisor`); any part given without
    `supervisor` makes one loop of them. The presets are named parts
    (:data:`~baselines.control.presets.PRESETS`, :meth:`preset`); what they do on
    which plant is measured in docs/STRESS.md and docs/RELIABILITY.md.

    Parameters
    ----------
    model : ARXModel, optional
        Initial estimate (default :func:`~baselines.control.policy.env_model` of
        ``env``). The default supervisor's loops hold it until their detector
        fires: give the model of the plant in use (its identification).
    estimator : RLS, optional
        The estimator (default ``RLS()``: forgetting 0.99, P0 = 10 I, error clip
        0.2).
    detector : Innovation, Cusum, RobustCusum or None, optional
        The change detector that triggers the covariance reset (default
        ``Innovation()``); None: no detector, no reset. The controller builds its
        detector with the part's ``build(dt)``.
    guards : Guards, optional
        The re-design's condition limit, the multiple models and the outlier gate
        (default ``Guards()``: limit 1e8, neither guard).
    supervisor : Supervisor or None, optional
        The supervisor over candidate loops, or None for one loop of the parts
        above. Default: :data:`DEFAULT_SUPERVISOR` when no part is given, one loop
        otherwise (parts with a supervisor: ValueError).
    env, T, t1, integral, anti_windup, u_max
        As :class:`~baselines.control.fixed.FixedPolePlacementController`.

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

    Raises
    ------
    ValueError
        For a part of the wrong type or a supervisor with parts, naming the value
        and what is allowed.
    """

    @classmethod
    def preset(
        cls, name: str, model: ARXModel | None = None, **kwargs: Any
    ) -> SelfTuningController:
        """The loop of :data:`~baselines.control.presets.PRESETS` ``name``.

        ``kwargs`` are the constructor's; a part given replaces the preset's whole.
        ValueError for an unknown name, listing them.
        """
        return cls(model, **{"supervisor": None, **preset(name), **kwargs})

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
        estimator: RLS = _DEFAULT,
        detector: Innovation | Cusum | RobustCusum | None = _DEFAULT,
        guards: Guards = _DEFAULT,
        supervisor: Supervisor | None = _DEFAULT,
        env: Any = None,
        T: Any = None,
        t1: float = DEFAULT_T1,
        integral: bool = False,
        anti_windup: Any = None,
        u_max: float | None = None,
    ) -> None:
        given = {
            name: part
            for name, part in (
                ("estimator", estimator),
                ("detector", detector),
                ("guards", guards),
            )
            if part is not _DEFAULT
        }
        if supervisor is _DEFAULT:
            supervisor = None if given else DEFAULT_SUPERVISOR
        _check_part("supervisor", supervisor, (Supervisor, None))
        if supervisor is not None and given:
            raise ValueError(
                f"parts of a single loop {sorted(given)} given with a supervisor: "
                "put them in its candidates (Supervisor(candidates=...)) or set "
                "supervisor=None"
            )
        rst = dict(
            env=env, T=T, t1=t1, integral=integral, anti_windup=anti_windup, u_max=u_max
        )
        super().__init__(**rst)
        self.model = model if model is not None else env_model(env)
        self._switching: _Switching | None = None
        if supervisor is None:
            self._init_loop(_loop_parts(given), rst)
        else:
            self._init_supervised(supervisor, rst)

    def _init_loop(self, parts: dict[str, Any], rst: dict[str, Any]) -> None:
        """One loop of the parts."""
        if self.model.na != 3 or self.model.nb != 3:
            raise ValueError(
                "SelfTuningController estimates a 3rd-order ARX; got "
                f"na={self.model.na}, nb={self.model.nb}"
            )
        # The settings, for the batched twin (predict on a batch).
        self._settings: dict[str, Any] = dict(parts, supervisor=None, **rst)
        est, guards = parts["estimator"], parts["guards"]
        self.y_scale, self.u_scale = float(est.y_scale), float(est.u_scale)
        #: ``u_scale / y_scale``: ``b_scaled = b * b_factor`` (a's are unscaled).
        self.b_factor = self.u_scale / self.y_scale
        self.covariance0 = float(est.covariance)
        self.reset_covariance = float(est.reset_level)
        self.cond_max = float(guards.cond_max)
        dt = self.dt = self.model.dt
        part = parts["detector"]
        self.detector = NoReset(dt=dt) if part is None else part.build(dt)
        self._theta0_scaled = self._to_scaled(self.model.theta)
        self.rls = _ControllerRLS(
            self._theta0_scaled,
            self.covariance0,
            est.forgetting,
            max_trace=6.0 * max(self.covariance0, self.reset_covariance),
            error_clip=est.error_clip,
        )
        self._initial_design = design_pole_placement(
            self.model.A, self.model.B, self.T, integral=self.integral
        )
        self._set_design(self._initial_design)
        self.design_events: list[DesignEvent] = []
        self.history = _History(self.b_factor)
        self.designer = SylvesterDesigner(self.T, self.integral, self.cond_max)
        # The sign of the initial model's B(1), which a re-design's estimate must keep.
        self._b1_sign = math.copysign(1.0, float(np.sum(self.model.B)))
        # The loose clip after a detected change, and the updates it has left.
        self.change_error_clip = est.change_error_clip
        self.change_clip_samples = est.change_clip_samples
        self._tight_clip = self.rls.error_clip
        self._loose_left = 0
        mm = self.multiple_models = guards.multiple_models
        self.supervisor = None if mm is None else _Supervisor(mm)
        # The estimate (scaled) of the design in use: the held model at a reset.
        self._design_theta = list(self._theta0_scaled.tolist())
        gate = self.outlier_gate = guards.outlier_gate
        self._outliers = None if gate is None else OutlierFilter(gate)
        n = est.reidentify
        self._buffer = None if n is None else SampleBuffer(n)
        # The estimate of the latest re-design and its outcome (None: it failed, with
        # that reason), to skip the work when the estimate has not moved.
        self._last_theta: list[float] | None = None
        self._last_failure: str | None = None
        # Known detectors get the innovation normalised here (P = None): the same z,
        # without a copy of P and a second phi' P phi.
        self._normalise_here = type(self.detector) in _NORMALISED_HERE
        # An innovation detector that withdraws outliers' alarms: the loop's state
        # of before a tentative alarm, restored if it is withdrawn.
        det = self.detector
        self._screen: InnovationDetector | None = None
        if isinstance(det, InnovationDetector) and det.outlier_lookahead > 0:
            self._screen = det
        self._tentative: dict[str, Any] | None = None
        #: The reset withdrawn at this sample, or None; and if it was an outlier's.
        self.withdrawn: ResetEvent | None = None
        self.saw_outlier = False

    def _init_supervised(self, sup: Supervisor, rst: dict[str, Any]) -> None:
        """The candidates and the switching logic of a supervised controller."""
        self.candidates = [
            SelfTuningController(self.model, **parts, supervisor=None, **rst)
            for parts in sup.loops()
        ]
        first = self.candidates[0]
        self.dt = first.dt
        self._settings = dict(supervisor=sup, **rst)
        spec = closed_loop_spec(first.initial_design)
        self._switching = _Switching(sup, len(self.candidates), *spec)
        self._follow(first)
        self._events: list[ResetEvent] = []
        # The candidate that gates outliers (the first, if several), or None.
        self._gated = next(
            (i for i, c in enumerate(self.candidates) if c.outlier_gate is not None),
            None,
        )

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
        for c in self.candidates:  # a reset taken back
            if c.withdrawn is None:
                continue
            if c.withdrawn in self._events:
                self._events.remove(c.withdrawn)
                sw.release()
            if c.saw_outlier and self._gated is not None:
                sw.hand_over(self._k, self._gated)  # the sensor throws outliers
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

    def _make_batched(self, n_envs: int) -> Any:
        return BatchedSelfTuningController(n_envs, self.model, **self._settings)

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
        self._tentative = None
        self.withdrawn = None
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
        if self._buffer is not None:
            self._buffer.clear()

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
            check_static_gain(th, self._b1_sign)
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
        self.withdrawn = None
        self.saw_outlier = False
        if self._k > 0 and any(phi):
            if self._buffer is not None:
                self._buffer.append(self._k, phi, y[0] / ys, rls.theta_list())
            if self._screen is not None:
                if self._tentative is not None:
                    self._confirm(phi, y[0] / ys)
                before = rls.snapshot()
            if self._normalise_here:
                eps, xi, tr = rls.step(phi, y[0] / ys)
                # The detector's own normalisation (its _prepare), from the RLS's xi.
                if not (math.isfinite(xi) and xi > -1.0):
                    raise ValueError(f"phi' P phi must be finite and > -1, got {xi!r}")
                e = eps / math.sqrt(1.0 + xi)
                if self._screen is not None:
                    fire = self._screen.update(self._k, e, phi, None, before[1][:3])
                    if fire and self._screen.pending:
                        self._tentative = self._loop_state(before)
                else:
                    fire = self.detector.update(self._k, e, phi, None)
            else:
                P_prior = rls.covariance
                eps, _, tr = rls.step(phi, y[0] / ys)
                fire = self.detector.update(self._k, eps, np.array(phi), P_prior)
            sup = self.supervisor
            if fire:
                if self._buffer is None:
                    rls.reset(covariance=self.reset_covariance)
                else:  # the samples from the estimated change time on
                    onset = getattr(self.detector, "onset", None)
                    since = self._buffer.since(self._k if onset is None else onset)
                    rls.restart(self.reset_covariance, *since)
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


class BatchedSelfTuningController(
    _BatchedWithdrawal, _BatchedRedesign, _BatchedRSTPolicy
):
    """N copies of :class:`~baselines.control.self_tuning.SelfTuningController`.

    Parameters
    ----------
    n_envs : int
        Number of envs N.
    model : ARXModel, optional
        Initial estimate (default H).
    **kwargs
        As :class:`~baselines.control.self_tuning.SelfTuningController`: the same
        parts, the same default (the supervisor; each candidate is then a batched
        loop and the switching runs per row). One loop runs on columns with the
        detector ``Innovation``, ``RobustCusum``
        (:class:`~baselines.estimation.robust_detection.BatchedRobustCusumDetector`)
        or None, the outlier gate, the change clip and the multiple models' held
        model per row.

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
        For any argument the single controller rejects and, for one loop, the
        parts the kernel has not (the detector ``Cusum`` or another, the
        estimator's ``reidentify`` with a detector other than ``Innovation``),
        naming the part.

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
        proto = SelfTuningController(model, **kwargs)
        super().__init__(n_envs, proto)
        self._switching: _BatchedSwitching | None = None
        if proto._switching is not None:
            self._init_supervised(proto)
            return
        parts = proto._settings
        est, detector = parts["estimator"], parts["detector"]
        if detector is not None and type(detector) not in (Innovation, RobustCusum):
            raise ValueError(
                "BatchedSelfTuningController runs the detector Innovation, "
                f"RobustCusum or None; got detector={detector!r}"
            )
        if est.reidentify is not None and type(detector) is not Innovation:
            raise ValueError(
                f"BatchedSelfTuningController re-identifies (reidentify="
                f"{est.reidentify!r}) with the detector Innovation only; got "
                f"detector={detector!r}: use SelfTuningController, one per env"
            )
        N = self.n_envs
        gate = self.outlier_gate = parts["guards"].outlier_gate
        self._gate = None if gate is None else BatchedOutlierFilter(gate, N)
        self.model = proto.model
        self.y_scale, self.u_scale = proto.y_scale, proto.u_scale
        self.b_factor = proto.b_factor
        self.dt = proto.dt
        self.reset_covariance = proto.reset_covariance
        self.initial_estimate_scaled = proto.initial_estimate_scaled
        self.rls = _BatchedControllerRLS(
            self.initial_estimate_scaled,
            proto.covariance0,
            est.forgetting,
            n_envs=N,
            max_trace=proto.rls.max_trace,
            error_clip=est.error_clip,
        )
        self._buffer = None
        if est.reidentify is not None:
            self._buffer = BatchedSampleBuffer(N, est.reidentify)
        self.detector: Any = None
        if detector is not None:
            cls = (
                BatchedInnovationDetector
                if type(detector) is Innovation
                else BatchedRobustCusumDetector
            )
            self.detector = cls(N, dt=self.dt, **asdict(detector))
        # Withdrawn outliers' alarms (as the single's): the loop of before each
        # tentative alarm, by row, and this sample's withdrawn events.
        self._screens = bool(getattr(detector, "outlier_lookahead", 0))
        self._saved: dict[str, Any] = {}
        #: Row -> the reset withdrawn at this sample; the rows where an outlier's.
        self.withdrawn: dict[int, Any] = {}
        self.saw_outlier = np.zeros(N, dtype=bool)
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
        self._init_redesign(proto.cond_max, float(np.sum(proto.model.B)))
        self._law0 = proto.law
        self._set_rows(slice(None), *self._law0)

    def _init_supervised(self, proto: SelfTuningController) -> None:
        """The candidates as batched loops, and the switching of each row."""
        self.model, self.dt = proto.model, proto.dt
        self.candidates = [
            BatchedSelfTuningController(self.n_envs, self.model, **c._settings)
            for c in proto.candidates
        ]
        sup = proto._settings["supervisor"]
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
        if self._buffer is not None:
            self._buffer.clear(rows)
        if self._gate is not None:
            self._gate.reset(rows)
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
        outlier = None
        if self._gate is not None:  # y(k) of some rows replaced by its prediction
            theta = self.rls.estimate_columns()
            y, outlier = self._gate.validate(self._k, y, u, theta, ys, us)
        phi = np.empty((6, self.n_envs))
        # -y / ys: the single controller computes (-y) / ys; x / -c == -x / c exactly.
        np.divide(y[1:4], -ys, out=phi[:3])
        np.divide(u[0:3], us, out=phi[3:])
        rows = (self._k > 0) & phi.any(axis=0)
        if outlier is not None:
            rows &= ~outlier  # an outlier: no update, no detection
        fire = np.zeros(self.n_envs, dtype=bool)
        if self._screens:
            self.withdrawn = {}
            self.saw_outlier[:] = False
        if rows.any():
            y0 = y[0] / ys
            buffer = self._buffer
            if buffer is not None:
                idx = np.flatnonzero(rows)
                theta = self.rls.estimate_columns(idx)  # before the update
                buffer.append(idx, self._k, phi, y0, theta)
            if self._screens:
                if (rows & self.detector.pending).any():
                    self._confirm(phi, y0, rows)
                before = self.rls.snapshot()
            eps, xi = self.rls.step(phi, y0, rows)
            if self.detector is not None:
                if not (np.isfinite(xi[rows]).all() and (xi[rows] > -1.0).all()):
                    raise ValueError(f"phi' P phi must be finite and > -1, got {xi}")
                e = eps / np.sqrt(1.0 + xi)
                if self._screens:
                    fire = self.detector.update(self._k, e, rows, before[1][:3])
                    new = fire & self.detector.pending
                    if new.any():
                        self._save_rows(new, before)
                else:
                    fire = self.detector.update(self._k, e, rows)
                if fire.any() and buffer is None:
                    self.rls.reset(mask=fire, covariance=self.reset_covariance)
                elif fire.any():  # the samples from the estimated change time on
                    assert buffer is not None  # (the branch above takes buffer None)
                    for i in np.flatnonzero(fire).tolist():
                        theta0, samples = buffer.since(i, int(self.detector.onset[i]))
                        self.rls.restart(i, self.reset_covariance, theta0, samples)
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
