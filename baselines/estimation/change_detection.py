"""Change detectors that decide when to reset the estimator's covariance.

Each detector watches the a-priori prediction error ``eps`` of a recursive estimator and
answers, sample by sample, "reset now?". All share one interface (`ChangeDetector`)::

    fire = detector.update(k, eps, phi, P)   # True: reset the covariance now
    detector.events                          # list of ResetEvent, one per True
    detector.reset()                         # forget state and log, keep config

Units: ``eps`` is in the estimator's output units (for the project's ARX estimator, the
units of ``y`` it is fed); ``sigma`` and ``sigma_floor`` are in the same units; ``P``
is the estimator's covariance (unscaled by the noise variance, as
`baselines.estimation.rls.RecursiveLeastSquares` keeps it), so ``phi' P phi`` is
dimensionless.
Sample index ``k`` is an integer, time is ``k * dt`` seconds.

Which ``P``: the prediction error of sample k was made with the covariance *before*
the update of sample k, so pass ``rls.covariance`` read before ``rls.update`` (or
``None`` to normalise by ``sigma`` alone).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "GROSS_OUTLIER",
    "ChangeDetector",
    "CusumDetector",
    "InnovationDetector",
    "NoReset",
    "ResetEvent",
]

#: Default sampling time of the project's plant, seconds.
DEFAULT_DT = 0.05
#: 1 / Phi^-1(3/4): ``1.4826 median |e|`` estimates sigma for Gaussian e.
MAD_TO_SIGMA = 1.482602218505602
#: "Never": a sample index far in the past (the batched hold-off).
_NEVER = 1 << 60


def robust_sigma2(warm: Any, sigma_floor: float) -> Any:
    """Initial noise variance from the warm-up errors (last axis), floored.

    ``max(1.4826 median |e|, sigma_floor)^2``: the median absolute value (1.4826
    MAD about 0) is insensitive to the large errors of an estimator still
    converging. A list or 1-D array gives a float, a 2-D array one value per row.
    """
    s = MAD_TO_SIGMA * np.median(np.abs(np.asarray(warm)), axis=-1)
    if np.ndim(s) == 0:
        return max(float(s), sigma_floor) ** 2
    return np.maximum(s, sigma_floor) ** 2


def learn_sigma2(
    sigma2: Any, e: Any, smoothing: float, clip: float, sigma_floor: float
) -> Any:
    """One EWMA step of the noise variance on the clipped ``e^2``, floored.

    ``max((1 - a) s2 + a min(e^2, (clip sigma)^2), floor^2)``; floats or arrays.
    """
    c2 = clip**2 * sigma2
    if isinstance(sigma2, np.ndarray):
        s2 = (1.0 - smoothing) * sigma2 + smoothing * np.minimum(e * e, c2)
        return np.maximum(s2, sigma_floor**2)
    s2 = (1.0 - smoothing) * sigma2 + smoothing * min(e * e, c2)
    return max(s2, sigma_floor**2)


@dataclass(frozen=True)
class ResetEvent:
    """One covariance reset requested by a detector.

    Attributes
    ----------
    k : int
        Sample index at which the detector fired.
    time : float
        ``k * dt``, seconds.
    statistic : float or None
        Value of the test statistic that fired (``|z|`` for a threshold alarm, the
        count for an n-of-m alarm, the CUSUM sum for CUSUM), or None.
    reason : str
        Human-readable cause, e.g. ``"|z| > 4"`` or ``"cusum+ > 10"``.
    """

    k: int
    time: float
    statistic: float | None
    reason: str


@runtime_checkable
class ChangeDetector(Protocol):
    """Interface shared by all detectors."""

    events: list[ResetEvent]

    def update(self, k: int, eps: float, phi: ArrayLike, P: ArrayLike | None) -> bool:
        """Process sample k; return True when the covariance should be reset now."""
        ...

    def reset(self) -> None:
        """Forget the detector's state and its event log (the configuration stays)."""
        ...


def normalised_error(eps: float, phi: ArrayLike, P: ArrayLike | None) -> float:
    """The prediction error over its uncertainty factor, ``eps / sqrt(1 + phi' P phi)``.

    Parameters
    ----------
    eps : float
        A-priori prediction error, units of y.
    phi : array_like, shape (p,)
        Regressor of the sample.
    P : array_like, shape (p, p), or None
        Estimator covariance before its update; None returns ``eps`` itself.

    Raises
    ------
    ValueError
        If ``eps`` or ``phi' P phi`` is not finite, or ``phi' P phi <= -1``.

    Examples
    --------
    >>> normalised_error(2.0, [1.0, 0.0], [[3.0, 0.0], [0.0, 1.0]])
    1.0
    """
    e = float(eps)
    if not math.isfinite(e):
        raise ValueError(f"eps must be finite, got {eps!r}")
    if P is not None:
        phi_arr = np.asarray(phi, dtype=np.float64)
        xi = float(phi_arr @ np.asarray(P, dtype=np.float64) @ phi_arr)
        if not (math.isfinite(xi) and xi > -1.0):
            raise ValueError(f"phi' P phi must be finite and > -1, got {xi!r}")
        e /= math.sqrt(1.0 + xi)
    return e


def _check_count(value: int, name: str, minimum: int = 0) -> int:
    if isinstance(value, bool) or int(value) != value or int(value) < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _check_pos(value: float, name: str) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return v


class NoReset:
    """A detector that never fires (the fixed-forgetting estimator, no resetting).

    Parameters
    ----------
    dt : float, default 0.05
        Sampling time in seconds (unused; accepted for a uniform interface).

    Examples
    --------
    >>> import numpy as np
    >>> NoReset().update(0, 1e9, np.zeros(6), None)
    False
    """

    def __init__(self, dt: float = DEFAULT_DT) -> None:
        self.dt = _check_pos(dt, "dt")
        self.events: list[ResetEvent] = []

    def update(self, k: int, eps: float, phi: ArrayLike, P: ArrayLike | None) -> bool:
        """Return False (arguments as :meth:`InnovationDetector.update`, ignored)."""
        return False

    def reset(self) -> None:
        """Clear the (always empty) event log."""
        self.events = []


class _NormalisedInnovation:
    """Shared machinery: normalisation, noise-level tracking, warm-up and hold-off."""

    def __init__(
        self,
        sigma: float | None,
        sigma_floor: float,
        holdoff: int,
        warmup: int,
        *,
        sigma_smoothing: float = 0.01,
        sigma_clip: float = 3.0,
        dt: float = DEFAULT_DT,
    ) -> None:
        self.dt = _check_pos(dt, "dt")
        self.sigma_fixed = None if sigma is None else _check_pos(sigma, "sigma")
        self.sigma_floor = _check_pos(sigma_floor, "sigma_floor")
        a = float(sigma_smoothing)
        if not (math.isfinite(a) and 0.0 < a <= 1.0):
            raise ValueError(
                f"sigma_smoothing must be in (0, 1], got {sigma_smoothing!r}"
            )
        self.sigma_smoothing = a
        self.sigma_clip = _check_pos(sigma_clip, "sigma_clip")
        self.holdoff = _check_count(holdoff, "holdoff")
        self.warmup = _check_count(warmup, "warmup", 1 if sigma is None else 0)
        self._reset_state()

    def _reset_state(self) -> None:
        self.events: list[ResetEvent] = []
        #: The first sample of the change the latest alarm found (None: no alarm).
        self.onset: int | None = None
        self._n = 0
        self._last_alarm: int | None = None
        self._warm: list[float] = []
        self._pending_e = 0.0
        self._sigma2: float | None = (
            None if self.sigma_fixed is None else self.sigma_fixed**2
        )
        self._noise2 = self._sigma2  # sigma^2 without the relearned levels
        self._late: list[float] = []  # the errors of the hold-off's second half
        self._reset_statistics()

    def _reset_statistics(self) -> None:  # pragma: no cover - overridden
        pass

    @property
    def sigma(self) -> float | None:
        """Noise standard deviation in use (units of eps); None during warm-up."""
        return None if self._sigma2 is None else math.sqrt(self._sigma2)

    #: Relearn the noise level at the end of each hold-off (InnovationDetector's
    #: parameter).
    sigma_relearn = False

    def _scale(self) -> float:
        """The scale of z: sigma, floored."""
        assert self._sigma2 is not None
        return max(math.sqrt(self._sigma2), self.sigma_floor)

    def _prepare(
        self, k: int, eps: float, phi: ArrayLike, P: ArrayLike | None
    ) -> float | None:
        """Return z for sample k, or None when no alarm may be raised at k."""
        e = self._last_e = normalised_error(eps, phi, P)
        self._n += 1
        if self._sigma2 is None:
            self._warm.append(e)
            if len(self._warm) >= self.warmup:
                self._sigma2 = robust_sigma2(self._warm, self.sigma_floor)
                self._noise2 = self._sigma2
                self._warm = []
            return None
        if self._n <= self.warmup:
            return None
        if self._last_alarm is not None and k - self._last_alarm <= self.holdoff:
            # Hold-off: the estimator is re-converging; neither alarm nor learn sigma.
            if self.sigma_relearn and 2 * (k - self._last_alarm) > self.holdoff:
                self._late.append(e)
            return None
        if self._late:  # the hold-off's end: the level the re-converged model left
            level = robust_sigma2(self._late, self.sigma_floor)
            self._sigma2 = max(self._sigma2, level)
            self._late = []
        self._pending_e = e
        return e / self._scale()

    def _learn_sigma(self) -> None:
        """EWMA of the clipped squared normalised error (no alarm at this sample)."""
        if self.sigma_fixed is not None or self._sigma2 is None:
            return
        e, a, clip, floor = (self._pending_e, self.sigma_smoothing, self.sigma_clip,
                             self.sigma_floor)  # fmt: skip
        self._sigma2 = learn_sigma2(self._sigma2, e, a, clip, floor)
        if self.sigma_relearn:
            assert self._noise2 is not None
            self._noise2 = learn_sigma2(self._noise2, e, a, clip, floor)

    def _alarm(self, k: int, statistic: float, reason: str) -> bool:
        self._last_alarm = int(k)
        self._late = []
        self.events.append(ResetEvent(int(k), int(k) * self.dt, statistic, reason))
        self._reset_statistics()
        return True

    def reset(self) -> None:
        """Forget all state (noise estimate, statistics, hold-off, events)."""
        self._reset_state()


#: Gross outlier: a withdrawn alarm's outlier of at least this many sigma (a
#: supervisor takes one as the sensor's; :mod:`baselines.control.supervision`).
GROSS_OUTLIER = 20.0


@dataclass
class _Tentative:
    """A threshold alarm under test (:meth:`InnovationDetector.confirm`)."""

    saved: tuple[Any, ...]  # (window, its count, last alarm, onset) of before it
    a: list[float]  # the A coefficients of the model of before it
    h_all: list[float]  # footprints o(k-1), ...: its samples taken as outliers
    h_none: list[float]  # ... taken as the plant's
    run: int = 1  # its exceeding samples so far
    explained: bool = False  # the outliers explained the sample after them


class InnovationDetector(_NormalisedInnovation):
    r"""Threshold test on the normalised innovation, with an n-of-m rule.

    Parameters
    ----------
    threshold : float, default 4.0
        Alarm when ``|z| > threshold`` (``P(|z| > 4) = 6.3e-5`` per sample for
        Gaussian innovations).
    sigma : float, optional
        Known noise standard deviation (units of eps). Default: estimated online.
    sigma_floor : float, default 1e-6
        Lower bound on the sigma used (units of eps), for a noise-free plant; set it
        near the sensor resolution.
    holdoff : int, default 50
        After an alarm at sample k0, no alarm (and no statistics, no sigma learning)
        for samples ``k0 + 1 .. k0 + holdoff``.
    warmup : int, default 20
        No alarm during the first `warmup` calls after construction or `reset`; when
        sigma is estimated, these samples give its initial value
        (``1.4826 median |e|``). Must be >= 1 when sigma is estimated.
    window : int, default 10
        Length m of the n-of-m rule; 0 disables the rule.
    window_count : int, default 3
        n: alarm when at least n of the last m samples have ``|z| > window_level``.
    window_level : float, default 3.0
        Level of the n-of-m rule.
    outlier_lookahead : int, default 0
        L: samples of look-ahead to withdraw a threshold alarm that was a sensor
        outlier (0: off; see Notes). ``update`` then needs ``a``, and the caller
        passes the errors of the model before the alarm to :meth:`confirm`.
    sigma_relearn : bool, default False
        At the end of each hold-off, sigma becomes the larger of itself and the
        level the re-converged model left (``1.4826 median |e|`` of the hold-off's
        second half), and is learned on from there: a change that leaves larger
        residuals (a model that no longer fits) does not alarm again at every
        hold-off's end. Outlier sizes (:attr:`outlier_size`) stay in units of the
        noise level learned without these steps.
    **common
        Keyword-only ``sigma_smoothing``, ``sigma_clip``, ``dt`` (shared with
        `CusumDetector`):
    sigma_smoothing : float, default 0.01
        EWMA weight of the sigma estimate (time constant ~100 samples).
    sigma_clip : float, default 3.0
        Squared normalised errors enter the EWMA clipped at ``(sigma_clip sigma)^2``;
        alarm samples and hold-off samples are excluded.
    dt : float, default 0.05
        Sampling time, seconds (for the event times).

    Raises
    ------
    ValueError
        If `threshold` or `window_level` is not positive, `window_count` exceeds
        `window`, or a setting shared with `CusumDetector` is out of range (the
        message names the parameter and the allowed range).

    Notes
    -----
    With ``xi = phi' P phi`` (P before the update of sample k),

    .. math:: z(k) = \frac{\varepsilon(k)}{\sqrt{\sigma^2 (1 + \varphi^T P \varphi)}},

    which is N(0, 1) when the model is right and the noise is white with standard
    deviation sigma. Without a known sigma, sigma^2 is the EWMA of the clipped
    ``e^2 = eps^2 / (1 + xi)`` over non-alarm samples, never below ``sigma_floor^2``.
    After an alarm the window is cleared.

    Withdrawing an outlier's alarm (``outlier_lookahead = L > 0``): an additive
    outlier ``o`` on the measured y(j) enters the equation errors of samples
    ``j .. j + n`` as ``A(q) o`` (``a = (a_1 .. a_n)``, the model's A
    coefficients). Every error is screened of the footprints of the samples taken
    as outliers, ``c(k) = e(k) - sum_i a_i o(k - i)``. A threshold alarm at j is
    tentative (:attr:`pending`): :meth:`confirm` takes the next samples' errors
    under the model of before the alarm and tests two hypotheses on the samples
    since j, outliers (``o = c``, their footprints removed) or the plant's. When
    the outliers explain two samples in a row within the threshold, the alarm is
    withdrawn: its event is removed and the statistics of before it are back. It
    is kept when the plant's hypothesis explains a sample better, when the
    outliers fail after explaining one, or when neither explains any of the L
    samples after the last exceeding one (a run of up to L exceeding samples may
    be outliers, e.g. two spikes in a row). After a change of the plant the old
    model's errors keep exceeding; after a spike, the outliers explain the next
    samples.

    References
    ----------
    .. [1] M. Basseville and I. V. Nikiforov, *Detection of Abrupt Changes: Theory and
       Application*, Prentice Hall, 1993.
    .. [2] K. J. Astrom and B. Wittenmark, *Adaptive Control*, 2nd ed., 1995, sec. 11.2.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> det = InnovationDetector(sigma=1.0)
    >>> eps = np.concatenate([rng.standard_normal(300), 6.0 + rng.standard_normal(50)])
    >>> fired = [k for k, e in enumerate(eps) if det.update(k, e, np.zeros(1), None)]
    >>> fired[0]
    300
    """

    def __init__(
        self,
        threshold: float = 4.0,
        sigma: float | None = None,
        sigma_floor: float = 1e-6,
        holdoff: int = 50,
        warmup: int = 20,
        window: int = 10,
        window_count: int = 3,
        window_level: float = 3.0,
        outlier_lookahead: int = 0,
        sigma_relearn: bool = False,
        **common: float,
    ) -> None:
        if not isinstance(sigma_relearn, bool):
            raise ValueError(
                f"sigma_relearn must be True or False, got {sigma_relearn!r}"
            )
        self.sigma_relearn = sigma_relearn
        self.threshold = _check_pos(threshold, "threshold")
        self.outlier_lookahead = _check_count(outlier_lookahead, "outlier_lookahead")
        self.window = _check_count(window, "window")
        self.window_count = _check_count(window_count, "window_count", 1)
        if self.window and self.window_count > self.window:
            raise ValueError(
                f"window_count must be <= window={self.window}, got {window_count!r}"
            )
        self.window_level = _check_pos(window_level, "window_level")
        super().__init__(sigma, sigma_floor, holdoff, warmup, **common)

    def reason(self, n_high: int | None) -> str:
        """The alarm's cause: the threshold (None) or ``n_high`` of the window."""
        if n_high is None:
            return f"|z| > {self.threshold:g}"
        return f"{n_high} of last {self.window} |z| > {self.window_level:g}"

    def _reset_statistics(self) -> None:
        self._recent: deque[bool] = deque(maxlen=max(self.window, 1))
        self._n_high = 0

    def _reset_state(self) -> None:
        super()._reset_state()
        self._o: list[float] = []  # o(k-1), o(k-2), ...: outliers' footprints (0: none)
        self._tent: _Tentative | None = None
        #: The largest ``|o| / sigma`` of the latest withdrawn alarm's outliers.
        self.outlier_size = 0.0

    def _warm_outliers(self, errors: list[float], a: list[float]) -> list[float]:
        """The footprints after the warm-up ``errors``.

        Its exceedances are taken as outliers; their footprints are dropped at the
        first error they explain worse than none (the plant's hypothesis).
        """
        bound = self.threshold * self._scale()
        o = [0.0] * len(a)
        for e in errors:
            c = e
            for ai, oi in zip(a, o, strict=True):
                c -= ai * oi
            if abs(e) <= abs(c):  # the footprints explain nothing: the plant's
                c, o = e, [0.0] * len(a)
            o = [c if abs(c) > bound else 0.0, *o[:-1]]
        return o

    @property
    def pending(self) -> bool:
        """Whether the latest alarm is tentative: :meth:`confirm` still to decide."""
        return self._tent is not None

    def confirm(self, k: int, e_old: float) -> str:
        """The tentative alarm on sample k: ``"outliers"``, ``"kept"`` or ``"pending"``.

        ``"outliers"``: the alarm is withdrawn (see Notes).

        ``e_old``: sample k's normalised error under the model of before the alarm
        (see Notes); call it before :meth:`update` of sample k.
        """
        t = self._tent
        if t is None:
            raise ValueError(f"no tentative alarm to confirm at sample {k}")
        assert self._sigma2 is not None  # (an alarm needs sigma)
        bound = self.threshold * self._scale()
        c_all, c_none = e_old, e_old
        for ai, oa, on in zip(t.a, t.h_all, t.h_none, strict=True):
            c_all -= ai * oa
            c_none -= ai * on
        ok_all, ok_none = abs(c_all) <= bound, abs(c_none) <= bound
        plant = ok_none and (not ok_all or abs(c_none) < abs(c_all))
        if plant or (t.explained and not ok_all):  # the plant's, or no footprint
            self._tent = None
            return "kept"
        if ok_all and not t.explained:  # withdrawn if they explain the next too
            t.explained = True
            t.h_all = [0.0, *t.h_all[:-1]]
            t.h_none = [0.0, *t.h_none[:-1]]
            return "pending"
        if ok_all:  # outliers: the alarm is withdrawn
            n2 = self._noise2 if self.sigma_relearn else self._sigma2
            assert n2 is not None
            noise = max(math.sqrt(n2), self.sigma_floor)
            self.outlier_size = max(abs(v) for v in t.h_all) / noise
            self._recent, self._n_high, self._last_alarm, self.onset = t.saved
            self._late = []
            self.events.pop()
            self._o = t.h_all  # sample k's footprints
            self._tent = None
            return "outliers"
        if t.run < self.outlier_lookahead:
            t.h_all = [c_all, *t.h_all[:-1]]
            t.h_none = [0.0, *t.h_none[:-1]]
            t.run += 1
            return "pending"
        self._tent = None
        return "kept"

    def update(
        self,
        k: int,
        eps: float,
        phi: ArrayLike,
        P: ArrayLike | None,
        a: list[float] | None = None,
    ) -> bool:
        """Process sample k; True when a change is detected (reset now).

        Parameters
        ----------
        k : int
            Sample index.
        eps : float
            A-priori prediction error, units of y.
        phi : array_like, shape (p,)
            Regressor of sample k.
        P : array_like, shape (p, p), or None
            Estimator covariance used for the prediction (before its update); None
            normalises by sigma only.

        Returns
        -------
        bool
            True if the detector fires at k (a `ResetEvent` is appended to `events`).

        a : list of float, optional
            The model's A coefficients ``a_1 .. a_n`` used for the prediction
            (needed when `outlier_lookahead` > 0, ignored otherwise).

        Raises
        ------
        ValueError
            If `eps` or ``phi' P phi`` is not finite, or `a` is missing while
            `outlier_lookahead` > 0.
        """
        warming = self._warm if self._sigma2 is None else None
        z = self._prepare(k, eps, phi, P)
        if self.outlier_lookahead:
            if a is None:
                raise ValueError(
                    f"InnovationDetector(outlier_lookahead={self.outlier_lookahead})"
                    ".update needs the model's A coefficients a, got a=None"
                )
            if warming is not None:
                if self._sigma2 is not None:  # sigma is new: the warm-up's outliers
                    self._o = self._warm_outliers(warming, a)
                return False
            o = self._o or [0.0] * len(a)
            c = self._last_e
            for ai, oi in zip(a, o, strict=True):
                c -= ai * oi
            self._o = [0.0, *o[:-1]]
            if z is None:
                return False
            z = c / self._scale()
            self._pending_e = c
            if abs(z) > self.threshold:  # tentative: confirm() decides
                saved = (deque(self._recent, self._recent.maxlen), self._n_high,
                         self._last_alarm, self.onset)  # fmt: skip
                self._tent = _Tentative(saved, list(a), [c, *self._o[1:]], self._o)
        if z is None:
            return False
        az = abs(z)
        if az > self.threshold:
            self.onset = int(k)
            return self._alarm(k, az, self.reason(None))
        if self.window:
            high = az > self.window_level
            if len(self._recent) == self._recent.maxlen and self._recent[0]:
                self._n_high -= 1
            self._recent.append(high)
            self._n_high += high
            if self._n_high >= self.window_count:
                self.onset = int(k) - len(self._recent) + 1 + self._recent.index(True)
                return self._alarm(k, float(self._n_high), self.reason(self._n_high))
        self._learn_sigma()
        return False


class CusumDetector(_NormalisedInnovation):
    r"""Two-sided CUSUM test (Page) on the normalised innovation.

    Parameters
    ----------
    nu : float, default 0.5
        Drift (allowance) per sample, in units of z: about half the smallest mean shift
        (in noise standard deviations) to detect quickly.
    h : float, default 10.0
        Alarm threshold on either sum. The delay for a shift of delta noise standard
        deviations is about ``(h + 1.166) / (delta - nu)`` samples [3]_.
    sigma, sigma_floor, holdoff, warmup, sigma_smoothing, sigma_clip, dt
        As for `InnovationDetector` (same defaults: estimated sigma, floor 1e-6,
        hold-off 50, warm-up 20, 0.01, 3.0, 0.05 s).

    Raises
    ------
    ValueError
        If `nu` is negative, `h` is not positive, or a setting shared with
        `InnovationDetector` is out of range (the message names it).

    Notes
    -----
    .. math::

        g^+(k) &= \max(0,\ g^+(k-1) + z(k) - \nu) \\
        g^-(k) &= \max(0,\ g^-(k-1) - z(k) - \nu)

    with z as in `InnovationDetector`; alarm when ``max(g+, g-) > h``, then both are
    set to zero and the hold-off starts. Sums stay at zero during warm-up and hold-off.

    References
    ----------
    .. [1] E. S. Page, "Continuous inspection schemes", Biometrika 41, 1954.
    .. [2] M. Basseville and I. V. Nikiforov, *Detection of Abrupt Changes*, 1993,
       sec. 2.2.
    .. [3] D. Siegmund, *Sequential Analysis*, Springer, 1985 (run-length
       approximation ``ARL0 ~ (exp(2 nu b) - 1 - 2 nu b) / (2 nu^2)``,
       ``b = h + 1.166``).
    """

    def __init__(
        self,
        nu: float = 0.5,
        h: float = 10.0,
        sigma: float | None = None,
        sigma_floor: float = 1e-6,
        holdoff: int = 50,
        warmup: int = 20,
        **common: float,
    ) -> None:
        v = float(nu)
        if not (math.isfinite(v) and v >= 0.0):
            raise ValueError(f"nu must be finite and >= 0, got {nu!r}")
        self.nu = v
        self.h = _check_pos(h, "h")
        super().__init__(sigma, sigma_floor, holdoff, warmup, **common)

    def _reset_statistics(self) -> None:
        self.g_plus = 0.0
        self.g_minus = 0.0
        # The samples after which each sum last started from zero.
        self._zero: list[int] = [-1, -1]

    def update(self, k: int, eps: float, phi: ArrayLike, P: ArrayLike | None) -> bool:
        """Process sample k; True when either sum exceeds ``h`` (reset now).

        Arguments, return value and errors as :meth:`InnovationDetector.update`.
        :attr:`onset` is the sample after the alarming sum's last zero.
        """
        z = self._prepare(k, eps, phi, P)
        if z is None:
            return False
        zero = self._zero
        if self.g_plus == 0.0:
            zero[0] = int(k) - 1
        if self.g_minus == 0.0:
            zero[1] = int(k) - 1
        self.g_plus = max(0.0, self.g_plus + z - self.nu)
        self.g_minus = max(0.0, self.g_minus - z - self.nu)
        if self.g_plus > self.h:
            self.onset = zero[0] + 1
            return self._alarm(k, self.g_plus, f"cusum+ > {self.h:g}")
        if self.g_minus > self.h:
            self.onset = zero[1] + 1
            return self._alarm(k, self.g_minus, f"cusum- > {self.h:g}")
        self._learn_sigma()
        return False
