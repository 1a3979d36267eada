"""The parts of the self-tuning controller: its estimator, detector and guards.

:class:`~baselines.control.self_tuning.SelfTuningController` is built from parts,
each a small frozen settings object checked when it is made:

- ``estimator``: :class:`RLS`, the recursive least squares of the loop;
- ``detector``: :class:`Innovation`, :class:`Cusum` or :class:`RobustCusum`, the
  change detector that triggers the covariance reset (None: no detector);
- ``guards``: :class:`Guards`, the re-design's condition limit and the optional
  guards (:class:`MultipleModels`, the outlier gate).

A part holds settings only: the controller builds its stateful estimator and
detector from them, so one part serves any number of controllers, candidates and
rows. Settings in estimation units are scaled: ``y / y_scale``, ``u / u_scale``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any, ClassVar

from baselines.control.policy import _nonnegative
from baselines.estimation.change_detection import CusumDetector, InnovationDetector
from baselines.estimation.outliers import OutlierGate
from baselines.estimation.robust_detection import RobustCusumDetector

__all__ = [
    "DETECTORS",
    "RLS",
    "Cusum",
    "Guards",
    "Innovation",
    "MultipleModels",
    "RobustCusum",
]


def _positive(name: str, value: float | None, *, optional: bool = False) -> None:
    if value is None and optional:
        return
    if value is None or not (math.isfinite(value) and value > 0):
        allowed = "positive and finite, or None" if optional else "positive and finite"
        raise ValueError(f"{name} must be {allowed}, got {value!r}")


@dataclass(frozen=True)
class RLS:
    """The estimator: recursive least squares with forgetting and covariance reset.

    The estimate is updated by the robust RLS of
    :class:`~baselines.estimation.rls.RecursiveLeastSquares` on scaled signals
    (``y / y_scale``, ``u / u_scale``, so that P is well conditioned) with the trace
    guard: ``trace(P)`` never exceeds the larger of the initial and the reset
    covariance's trace (``6 * max(covariance, reset_covariance)``).

    Parameters
    ----------
    forgetting : float
        Forgetting factor lambda in (0, 1].
    covariance : float
        Initial covariance ``P0 = covariance * I`` (scaled units, > 0).
    reset_covariance : float or None
        Covariance restored on a detected change (> 0); None: `covariance`.
    error_clip : float or None
        The robust update clips the normalised prediction error at ``+-error_clip``
        (scaled units; 0.2 is 2 mm); None: no clip.
    change_error_clip : float or None
        The clip for the `change_clip_samples` updates after each detected change
        (needs `error_clip`); None: `error_clip` throughout.
    change_clip_samples : int
        Updates the change clip lasts (>= 1).
    y_scale, u_scale : float
        Scaling of position [m] and voltage [V] for estimation (> 0).
    reidentify : int or None
        Keep the last `reidentify` samples (>= 1); on a detected change restart the
        estimate from the reset covariance on those from the detector's estimated
        change time (its ``onset``) on, with plain RLS from the estimate before them
        (:mod:`baselines.estimation.reidentify`), instead of resetting the covariance
        only. None: off.

    Raises
    ------
    ValueError
        For a setting out of range, naming it and its allowed values.
    """

    forgetting: float = 0.99
    covariance: float = 10.0
    reset_covariance: float | None = None
    error_clip: float | None = 0.2
    change_error_clip: float | None = None
    change_clip_samples: int = 50
    y_scale: float = 0.01
    u_scale: float = 1.0
    reidentify: int | None = None

    def __post_init__(self) -> None:
        lam = self.forgetting
        if not (math.isfinite(lam) and 0.0 < lam <= 1.0):
            raise ValueError(f"forgetting must be in (0, 1], got {lam!r}")
        _positive("covariance", self.covariance)
        _positive("reset_covariance", self.reset_covariance, optional=True)
        _positive("error_clip", self.error_clip, optional=True)
        _positive("change_error_clip", self.change_error_clip, optional=True)
        if self.change_error_clip is not None and self.error_clip is None:
            raise ValueError(
                f"change_error_clip={self.change_error_clip!r} needs an error_clip "
                "(a positive number), got error_clip=None"
            )
        n = self.change_clip_samples
        if isinstance(n, bool) or int(n) != n or n < 1:
            raise ValueError(f"change_clip_samples must be an integer >= 1, got {n!r}")
        _positive("y_scale", self.y_scale)
        _positive("u_scale", self.u_scale)
        r = self.reidentify
        if r is not None and (isinstance(r, bool) or int(r) != r or r < 1):
            raise ValueError(f"reidentify must be an integer >= 1 or None, got {r!r}")

    @property
    def reset_level(self) -> float:
        """The covariance restored on a detected change (scaled units)."""
        return (
            self.covariance if self.reset_covariance is None else self.reset_covariance
        )


class _DetectorPart:
    """A detector part: its settings, checked when made, build fresh detectors."""

    _detector: ClassVar[Callable[..., Any]]
    __dataclass_fields__: ClassVar[dict[str, Any]]  # the subclasses are dataclasses

    def __post_init__(self) -> None:
        self.build(1.0)  # the detector's own checks of the settings

    def build(self, dt: float) -> Any:
        """A fresh detector of these settings for sampling time ``dt`` [s]."""
        return self._detector(dt=dt, **asdict(self))


@dataclass(frozen=True)
class Innovation(_DetectorPart):
    """The paper's detector: a threshold test on the normalised innovation.

    :class:`~baselines.estimation.change_detection.InnovationDetector` with these
    settings (the same meaning; `sigma_floor` in scaled units, 2e-3 is 20 um): an
    alarm when ``|z| > threshold`` or when `window_count` of the last `window`
    samples exceed `window_level`.

    Parameters
    ----------
    threshold, sigma_floor, holdoff, warmup, window, window_count, window_level,
    outlier_lookahead, sigma_relearn, sigma_smoothing, sigma_clip
        As :class:`~baselines.estimation.change_detection.InnovationDetector`.

    Raises
    ------
    ValueError
        For a setting the detector rejects, with its message.
    """

    threshold: float = 4.0
    sigma_floor: float = 2e-3
    holdoff: int = 50
    warmup: int = 20
    window: int = 10
    window_count: int = 3
    window_level: float = 3.0
    outlier_lookahead: int = 0
    sigma_relearn: bool = False
    sigma_smoothing: float = 0.01
    sigma_clip: float = 3.0

    _detector = InnovationDetector


@dataclass(frozen=True)
class Cusum(_DetectorPart):
    """A two-sided CUSUM test on the normalised innovation (single loops only).

    :class:`~baselines.estimation.change_detection.CusumDetector` with these
    settings (`sigma_floor` in scaled units).

    Parameters
    ----------
    nu, h, sigma_floor, holdoff, warmup, sigma_smoothing, sigma_clip
        As :class:`~baselines.estimation.change_detection.CusumDetector`.

    Raises
    ------
    ValueError
        For a setting the detector rejects, with its message.
    """

    nu: float = 0.5
    h: float = 10.0
    sigma_floor: float = 2e-3
    holdoff: int = 50
    warmup: int = 20
    sigma_smoothing: float = 0.01
    sigma_clip: float = 3.0

    _detector = CusumDetector


@dataclass(frozen=True)
class RobustCusum(_DetectorPart):
    """A CUSUM on Huber-clipped, MAD-normalised innovations: it ignores spikes.

    :class:`~baselines.estimation.robust_detection.RobustCusumDetector` with these
    settings (`sigma_floor` in scaled units). It tests a shift of the innovations'
    mean, so a change whose innovations alternate in sign (a gain change of B) can
    go unseen.

    Parameters
    ----------
    window, clip, nu, h, holdoff, warmup, sigma_floor
        As :class:`~baselines.estimation.robust_detection.RobustCusumDetector`.

    Raises
    ------
    ValueError
        For a setting the detector rejects, with its message.
    """

    window: int = 100
    clip: float = 3.0
    nu: float = 0.5
    h: float = 10.0
    holdoff: int = 50
    warmup: int = 20
    sigma_floor: float = 2e-3

    _detector = RobustCusumDetector


#: The detector parts (or None: no detector).
DETECTORS = (Innovation, Cusum, RobustCusum)


@dataclass(frozen=True)
class MultipleModels:
    """Settings of the two-model supervisor of the self-tuning controller (a guard).

    After a detected change the controller has two models: the *held* one, the
    estimate its design in use was made from (frozen at the covariance reset), and
    the *fresh* one, the estimator restarted by the reset. Each is scored by
    Narendra and Balakrishnan's monitoring signal on its a-priori prediction error
    ``e_i(k)`` (scaled units: ``y / y_scale``),

    ``J_i(k) = a e_i(k)^2 + b sum_{j=k0}^{k} l^(k-j) e_i(j)^2``,

    from the first sample after the reset (``k0``). The fresh model takes over when
    ``(1 + hysteresis) J_fresh(k) < J_held(k)``, at least `min_samples` updates
    after the reset; from then on the design follows the estimate every sample
    until the next detected change. Until then the fresh estimate is designed on
    only if its ``B(1)`` lies within `b1_ratio` times the held model's.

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
    The defaults were chosen on the stress suite (docs/STRESS.md).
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


@dataclass(frozen=True)
class Guards:
    """The loop's guards: the re-design's condition limit and two optional guards.

    Parameters
    ----------
    cond_max : float
        Largest accepted condition number of the re-design's Sylvester matrix
        (> 0); a re-design above it fails and the last good design is kept.
    multiple_models : MultipleModels or None
        After each detected change keep the design in use until the restarted
        estimate predicts better
        (:class:`MultipleModels`); None: off.
    outlier_gate : OutlierGate or None
        Replace single-sample outliers by the estimate's prediction
        (:class:`~baselines.estimation.outliers.OutlierGate`); None: off.

    Raises
    ------
    ValueError
        For a setting out of range or of the wrong type, naming it and the allowed.
    """

    cond_max: float = 1e8
    multiple_models: MultipleModels | None = None
    outlier_gate: OutlierGate | None = None

    def __post_init__(self) -> None:
        _positive("cond_max", self.cond_max)
        _check_part("multiple_models", self.multiple_models, (MultipleModels, None))
        _check_part("outlier_gate", self.outlier_gate, (OutlierGate, None))


def _check_part(name: str, value: Any, allowed: tuple[Any, ...]) -> None:
    """ValueError naming ``value`` and the ``allowed`` types (None: None allowed)."""
    types = tuple(t for t in allowed if t is not None)
    if isinstance(value, types) or (value is None and None in allowed):
        return
    names = [t.__name__ if t is not None else "None" for t in allowed]
    raise ValueError(f"{name} must be one of {', '.join(names)}; got {value!r}")


#: The parts of one loop: name -> the allowed (None: None allowed).
_PARTS: dict[str, tuple[Any, ...]] = {
    "estimator": (RLS,),
    "detector": (*DETECTORS, None),
    "guards": (Guards,),
}


def _loop_parts(parts: dict[str, Any]) -> dict[str, Any]:
    """The parts of one loop, checked, with the defaults of those left out."""
    unknown = sorted(set(parts) - set(_PARTS))
    if unknown:
        raise ValueError(f"unknown parts {unknown}; a loop has {sorted(_PARTS)}")
    out = {"estimator": RLS(), "detector": Innovation(), "guards": Guards(), **parts}
    for name, value in out.items():
        _check_part(name, value, _PARTS[name])
    return out
