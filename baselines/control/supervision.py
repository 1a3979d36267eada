"""The supervisory guards of the self-tuning controller.

- the B(1) gate: a candidate design is used only near the initial model's B(1);
- :class:`SafeAdaptation`: projection of the estimate onto an admissible set and a
  check of each candidate design;
- :class:`MultipleModels`, :class:`MonitoringSignal`: the two-model supervisor that
  keeps the design in use after a detected change until the restarted estimate
  predicts better;
- :class:`Supervisor`: switching among complete loops by their unfalsified cost.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from baselines.control.policy import _nonnegative
from baselines.design.admissible import AdmissibleSet, check_design, project_arx
from eha_gym.core.models import ARXModel

__all__ = ["MonitoringSignal", "MultipleModels", "SafeAdaptation", "Supervisor"]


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


def _b1_gate_range(
    gate: tuple[float, float] | None, b1_model: float
) -> tuple[float, float] | None:
    """The option ``b1_gate`` checked: ``(lo, hi)`` or None (off).

    ``b1_model`` is the initial model's B(1), which the range scales.
    """
    if gate is None:
        return None
    lo, hi = (float(v) for v in gate)
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo < hi):
        raise ValueError(f"b1_gate must be (lo, hi) with 0 < lo < hi, got {gate!r}")
    if not (math.isfinite(b1_model) and b1_model != 0.0):
        raise ValueError(
            f"b1_gate needs an initial model with B(1) != 0, got {b1_model!r}"
        )
    return (lo, hi)


def _check_b1_gate(B1: float, gate: tuple[float, float], b1_model: float) -> None:
    """The B(1) gate: ValueError (the last design is kept) outside its range."""
    lo, hi = gate
    ratio = B1 / b1_model
    if not lo <= ratio <= hi:
        raise ValueError(
            f"B(1) gate: estimated B(1) = {B1:.3g} is {ratio:.3g} times the "
            f"initial model's, outside [{lo:g}, {hi:g}]"
        )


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
    The defaults were chosen on the stress suite (``self_tuning_mm``, with
    :meth:`~baselines.control.self_tuning.SelfTuningController.robust`;
    docs/STRESS.md).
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


@dataclass(frozen=True)
class Supervisor:
    """Switching among complete self-tuning loops by their unfalsified cost.

    Every candidate (a complete :class:`SelfTuningController` loop: its own
    estimator, detector and guards) runs on the recorded data and learns from the
    applied command; one, the *active* one, is in the loop. Each candidate ``i`` is
    scored on the data through its *fictitious reference* (Safonov and Tsao 1997):
    the reference for which its law ``F_i u = K_fi r_i - G_i y`` reproduces the
    recorded ``u`` and ``y``,

    ``r_i(k) = r(k) + (u(k) - v_i(k)) / K_fi``,  ``v_i(k) = K_fi r(k) - G_i y(k) -
    sum_{j>=1} f_ij u(k-j)``,

    and the error of the recorded output against the desired closed loop driven by
    it, ``e_i(k) = y(k) - M r_i(k)``, with ``M = K_f0 B_0 / (A_0 F_0 + B_0 G_0)`` the
    initial design's closed loop (a change of B's gain leaves it unchanged). The
    monitoring signal is ``J_i(k) = l J_i(k-1) + e_i(k)^2`` [m^2]. The supervisor
    switches to the best candidate when

    ``(1 + h) J_best(k) + floor < J_active(k)``

    (scale-independent hysteresis, Hespanha, Liberzon and Morse 2003, with a floor
    for noise-free data). For `hold` samples after the active candidate's detector
    fires, ``h`` is `hold_hysteresis`: right after a change the fictitious
    reference of a candidate that kept the old law absorbs the active one's new
    commands and flatters it, so only a candidate far better (the active one
    losing the loop) is switched to.

    Parameters
    ----------
    candidates : tuple of (str or dict)
        Names of :data:`~baselines.control.presets.PRESETS` or keyword arguments of
        :class:`SelfTuningController` (a loop each). The first starts in the loop.
    forgetting : float
        ``l`` in (0, 1): the memory of the monitoring signal.
    hysteresis : float
        ``h >= 0``.
    floor : float
        ``>= 0`` [m^2].
    hold : int
        Samples of the raised hysteresis after a detection (>= 0).
    hold_hysteresis : float
        ``h`` during the hold (``>= 0``).

    Raises
    ------
    ValueError
        For an empty or ill-typed candidate list or a setting out of range.

    References
    ----------
    .. [1] M. G. Safonov and T.-C. Tsao, "The unfalsified control concept and
       learning", IEEE TAC 42(6), 1997.
    .. [2] J. P. Hespanha, D. Liberzon and A. S. Morse, "Hysteresis-based switching
       algorithms for supervisory control of uncertain systems", Automatica 39,
       2003.
    """

    candidates: tuple[Any, ...] = ("mm", "rig_fast_mm")
    forgetting: float = 0.995
    hysteresis: float = 1.0
    floor: float = 2e-9
    hold: int = 40
    hold_hysteresis: float = 10.0

    def __post_init__(self) -> None:
        c = self.candidates
        if isinstance(c, (str, dict)) or not isinstance(c, (tuple, list)) or not c:
            raise ValueError(
                "Supervisor needs a non-empty tuple of candidates (preset names or "
                f"dicts of SelfTuningController keyword arguments), got {c!r}"
            )
        for one in c:
            if not isinstance(one, (str, dict)):
                raise ValueError(
                    "a candidate must be a preset name (str) or a dict of "
                    f"SelfTuningController keyword arguments, got {one!r}"
                )
        if not (0.0 < self.forgetting < 1.0):
            raise ValueError(f"forgetting must be in (0, 1), got {self.forgetting!r}")
        for name in ("hysteresis", "floor", "hold_hysteresis"):
            _nonnegative(name, getattr(self, name))
        if int(self.hold) != self.hold or self.hold < 0:
            raise ValueError(f"hold must be an integer >= 0, got {self.hold!r}")


class _Switching:
    """The monitoring signals of the candidates and the switching logic."""

    def __init__(self, settings: Supervisor, n: int, num: Any, den: Any) -> None:
        self.settings = settings
        self.n = n
        self.num = [float(v) for v in num]  # K_f0 B_0, num[0] = 0
        self.den = [float(v) for v in den]  # monic
        self.reset()

    def reset(self) -> None:
        """Start an episode: candidate 0 in the loop, no cost."""
        self.active = 0
        self.J = [0.0] * self.n
        self._r: list[list[float]] | None = None  # r_i(k-1), r_i(k-2), ...
        self._m: list[list[float]] = []  # ym_i(k-1), ym_i(k-2), ...
        self._held = 0
        self.switches: list[tuple[int, int]] = []

    def choose(self, k: int, y: float, fired: bool) -> int:
        """Score the output ``y(k)``; return the candidate for ``u(k)``.

        ``fired``: a candidate's detector fired at this sample; for `hold` samples
        from then on the scores stand still and no switch is made.
        """
        nn, dd = self.num, self.den
        if self._r is None:  # at rest: M(1) = 1
            self._r = [[y] * (len(nn) - 1) for _ in range(self.n)]
            self._m = [[y] * (len(dd) - 1) for _ in range(self.n)]
        lam = self.settings.forgetting
        for i in range(self.n):
            ri, mi = self._r[i], self._m[i]
            ym = sum(nn[j + 1] * ri[j] for j in range(len(ri))) - sum(
                dd[j + 1] * mi[j] for j in range(len(mi))
            )
            mi.insert(0, ym)
            mi.pop()
            e = y - ym
            self.J[i] = lam * self.J[i] + e * e
        if fired:
            self._held = self.settings.hold
        h = self.settings.hysteresis
        if self._held:
            self._held -= 1
            h = self.settings.hold_hysteresis
        J, a = self.J, self.active
        best = min(range(self.n), key=J.__getitem__)
        if best != a and (1.0 + h) * J[best] + self.settings.floor < J[a]:
            self.active = best
            self.switches.append((k, best))
        return self.active

    def record(self, r: float, y: list[float], u: list[float], laws: list[Any]) -> None:
        """Each candidate's fictitious reference ``r_i(k)`` from ``u(k) = u[0]``."""
        assert self._r is not None
        for i, (F, G, Kf) in enumerate(laws):
            v = Kf * r
            for j, g in enumerate(G):
                v -= g * y[j]
            for j in range(1, len(F)):
                v -= F[j] * u[j]
            ri = r + (u[0] - v) / Kf if Kf else math.inf
            if not math.isfinite(ri):
                ri = 1e3  # a law that cannot have produced the data: falsified
            hist = self._r[i]
            hist.insert(0, ri)
            hist.pop()
