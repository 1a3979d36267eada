r"""A change detector robust to outliers: MAD-scaled innovations, clipped CUSUM.

`RobustCusumDetector` has the same ``update(k, eps, phi, P) -> bool`` interface as
the detectors of :mod:`baselines.estimation.change_detection`, so a self-tuning
controller can use either.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from baselines.estimation.change_detection import (
    MAD_TO_SIGMA,
    ResetEvent,
    _check_count,
    _check_pos,
    normalised_error,
)

__all__ = ["MAD_TO_SIGMA", "BatchedRobustCusumDetector", "RobustCusumDetector"]


class RobustCusumDetector:
    r"""Two-sided CUSUM on Huber-clipped, MAD-normalised innovations.

    Parameters
    ----------
    window : int, default 100
        Number of past accepted samples whose median absolute value gives the
        noise scale.
    clip : float, default 3.0
        Each normalised innovation enters the sums clipped to ``[-clip, clip]``, so
        at least ``ceil(h / (clip - nu))`` consecutive large samples are needed
        before an alarm.
    nu : float, default 0.5
        CUSUM drift per sample, units of z.
    h : float, default 10.0
        Alarm threshold on either sum.
    holdoff : int, default 50
        After an alarm at k0, samples ``k0 + 1 .. k0 + holdoff`` raise no alarm and do
        not enter the scale window.
    warmup : int, default 20
        Samples collected into the window before any alarm.
    sigma_floor : float, default 1e-9
        Lower bound on the scale (units of eps), for noise-free data.
    dt : float, default 0.05
        Sampling time [s], for the event times.

    Raises
    ------
    ValueError
        If a parameter is out of range (the message names it).

    Notes
    -----
    With ``xi = phi' P phi`` (P before the estimator's update),
    ``e(k) = eps(k) / sqrt(1 + xi)``, the scale
    ``s(k) = max(MAD_TO_SIGMA median |e(j)|, sigma_floor)`` over the window, and

    .. math::

        z_c(k) &= \min(c, \max(-c, e(k) / s(k))) \\
        g^+(k) &= \max(0, g^+(k-1) + z_c(k) - \nu), \quad
        g^-(k) = \max(0, g^-(k-1) - z_c(k) - \nu)

    alarm when ``max(g+, g-) > h``. After an alarm the sums are zeroed and the
    hold-off starts. Samples enter the window only when no alarm fires.

    References
    ----------
    .. [1] E. S. Page, "Continuous inspection schemes", Biometrika 41, 1954.
    .. [2] M. Basseville and I. V. Nikiforov, *Detection of Abrupt Changes*, Prentice
       Hall, 1993, sec. 2.2.
    .. [3] P. J. Huber, *Robust Statistics*, Wiley, 1981 (clipping, MAD scale).
    .. [4] K. J. Astrom and B. Wittenmark, *Adaptive Control*, 2nd ed., 1995,
       sec. 11.2 (covariance resetting on detected changes).

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> det = RobustCusumDetector()
    >>> eps = rng.standard_normal(400)
    >>> eps[[100, 200]] = 50.0  # two outliers: no alarm
    >>> eps[300:] += 3.0  # a persistent change: alarm after a few samples
    >>> fired = [k for k, e in enumerate(eps) if det.update(k, e, np.zeros(1), None)]
    >>> fired[0]  # nothing at the outliers; the change at 300 is found at 305
    305
    """

    def __init__(
        self,
        *,
        window: int = 100,
        clip: float = 3.0,
        nu: float = 0.5,
        h: float = 10.0,
        holdoff: int = 50,
        warmup: int = 20,
        sigma_floor: float = 1e-9,
        dt: float = 0.05,
    ) -> None:
        self.window = _check_count(window, "window", 3)
        self.clip = _check_pos(clip, "clip")
        self.nu = float(nu)
        if not (math.isfinite(self.nu) and 0.0 <= self.nu < self.clip):
            raise ValueError(f"nu must be in [0, clip={self.clip}), got {nu!r}")
        self.h = _check_pos(h, "h")
        self.holdoff = _check_count(holdoff, "holdoff")
        self.warmup = _check_count(warmup, "warmup", 1)
        self.sigma_floor = _check_pos(sigma_floor, "sigma_floor")
        self.dt = _check_pos(dt, "dt")
        self.reset()

    def reset(self) -> None:
        """Forget the scale window, the sums, the hold-off and the events."""
        self.events: list[ResetEvent] = []
        self.recent: deque[float] = deque(maxlen=self.window)
        self.g_plus = 0.0
        self.g_minus = 0.0
        self.last_alarm: int | None = None
        #: The first sample of the change the latest alarm found: the sample after
        #: the alarming sum's last zero (None: no alarm).
        self.onset: int | None = None
        # The samples after which each sum last started from zero.
        self._zero = [-1, -1]

    @property
    def scale(self) -> float | None:
        """Robust noise scale in use (units of eps); None before the first sample."""
        if not self.recent:
            return None
        med = float(np.median(np.abs(np.fromiter(self.recent, dtype=np.float64))))
        return max(MAD_TO_SIGMA * med, self.sigma_floor)

    def update(self, k: int, eps: float, phi: ArrayLike, P: ArrayLike | None) -> bool:
        """Process sample k; True when an alarm fires (a `ResetEvent` is appended).

        The arguments are those of the detectors' protocol
        (:class:`~baselines.estimation.change_detection.ChangeDetector`): the
        sample index, the a-priori prediction error in units of y, the regressor
        and the estimator's covariance before its update (None normalises by the
        robust scale only). Raises ValueError if ``eps`` or ``phi' P phi`` is not finite
        (or ``phi' P phi <= -1``).
        """
        e = normalised_error(eps, phi, P)
        if self.last_alarm is not None and k - self.last_alarm <= self.holdoff:
            return False
        if len(self.recent) < self.warmup:
            self.recent.append(e)
            return False
        scale = self.scale
        assert scale is not None  # the window holds >= warmup >= 1 samples
        zc = min(self.clip, max(-self.clip, e / scale))
        zero = self._zero
        if self.g_plus == 0.0:
            zero[0] = int(k) - 1
        if self.g_minus == 0.0:
            zero[1] = int(k) - 1
        self.g_plus = max(0.0, self.g_plus + zc - self.nu)
        self.g_minus = max(0.0, self.g_minus - zc - self.nu)
        stat = max(self.g_plus, self.g_minus)
        if stat > self.h:
            reason = "cusum+" if self.g_plus > self.h else "cusum-"
            self.onset = zero[0 if reason == "cusum+" else 1] + 1
            self.events.append(ResetEvent(int(k), k * self.dt, stat, reason))
            self.last_alarm = int(k)
            self.g_plus = self.g_minus = 0.0
            return True
        self.recent.append(e)
        return False


class BatchedRobustCusumDetector:
    """:class:`RobustCusumDetector` for N independent rows, vectorised.

    Each row decides as the single detector on its samples, with its operations
    in the same order (bitwise the same numbers): the window of each row is a ring
    of its last accepted ``|e|`` (a median does not depend on the order), the
    sums, the hold-off and the warm-up are columns. The interface of
    :class:`~baselines.estimation.batched_detection.BatchedInnovationDetector`:
    ``update(k, e, rows)`` with the *normalised* innovation, ``reset(mask)``, and
    :attr:`events` as tuples ``(row, k, time, statistic, reason)``.

    Parameters
    ----------
    n_envs : int
        Number of rows N.
    **settings
        As :class:`RobustCusumDetector` (validated by it).
    """

    def __init__(self, n_envs: int, **settings: Any) -> None:
        self.n_envs = n = _check_count(n_envs, "n_envs", 1)
        self.config = RobustCusumDetector(**settings)
        self._ring = np.zeros((n, self.config.window))  # |e| of accepted samples
        self._len = np.zeros(n, dtype=np.int64)
        self._pos = np.zeros(n, dtype=np.int64)
        self._g = np.zeros((2, n))  # g+, g-
        self._alarmed = np.zeros(n, dtype=bool)
        self._last_alarm = np.zeros(n, dtype=np.int64)
        #: (row, k, time, statistic, reason) of every alarm since the row's reset.
        self.events: list[tuple[int, int, float, float, str]] = []

    def reset(self, mask: ArrayLike | None = None) -> None:
        """Forget the state of the rows in ``mask`` (default all) and their events."""
        sel = np.ones(self.n_envs, bool) if mask is None else np.asarray(mask, bool)
        self._len[sel] = 0
        self._pos[sel] = 0
        self._g[:, sel] = 0.0
        self._alarmed[sel] = False
        self.events = [e for e in self.events if not sel[e[0]]]

    def _scale(self, idx: NDArray[np.intp]) -> NDArray[np.float64]:
        """The scale of the rows ``idx`` (each window holds >= 1 sample)."""
        out = np.empty(idx.size)
        lengths = self._len[idx]
        for n in np.unique(lengths).tolist():
            sel = lengths == n
            out[sel] = np.median(self._ring[idx[sel], :n], axis=1)
        cfg = self.config
        return np.maximum(MAD_TO_SIGMA * out, cfg.sigma_floor)

    def _accept(self, idx: NDArray[np.intp], e: NDArray[np.float64]) -> None:
        """Put ``|e|`` of the rows ``idx`` into their windows."""
        pos = self._pos[idx]
        self._ring[idx, pos] = np.abs(e)
        self._pos[idx] = (pos + 1) % self.config.window
        self._len[idx] = np.minimum(self._len[idx] + 1, self.config.window)

    def update(
        self, k: NDArray[np.int64], e: NDArray[np.float64], rows: NDArray[np.bool_]
    ) -> NDArray[np.bool_]:
        """Process one sample of the rows in ``rows``; True where an alarm fires.

        ``k``: each row's sample index; ``e``: the normalised innovation
        ``eps / sqrt(1 + phi' P phi)``; ValueError if it is not finite in a selected
        row (as the single detector).
        """
        fire = np.zeros(self.n_envs, dtype=bool)
        bad = rows & ~np.isfinite(e)
        if bad.any():
            raise ValueError(f"eps must be finite, got {e[bad].tolist()}")
        cfg = self.config
        live = rows & ~(self._alarmed & (k - self._last_alarm <= cfg.holdoff))
        warming = live & (self._len < cfg.warmup)
        if warming.any():
            w = np.flatnonzero(warming)
            self._accept(w, e[w])
        idx = np.flatnonzero(live & ~warming)
        if not idx.size:
            return fire
        z = e[idx] / self._scale(idx)
        zc = np.minimum(cfg.clip, np.maximum(-cfg.clip, z))
        g = self._g[:, idx]
        gp = np.maximum(0.0, g[0] + zc - cfg.nu)
        gm = np.maximum(0.0, g[1] - zc - cfg.nu)
        stat = np.maximum(gp, gm)
        hit = stat > cfg.h
        g[0], g[1] = gp, gm
        g[:, hit] = 0.0
        self._g[:, idx] = g
        if hit.any():
            f = idx[hit]
            fire[f] = True
            self._alarmed[f] = True
            self._last_alarm[f] = k[f]
            for j in np.flatnonzero(hit).tolist():
                ki = int(k[idx[j]])
                why = "cusum+" if gp[j] > cfg.h else "cusum-"
                self.events.append((int(idx[j]), ki, ki * cfg.dt, float(stat[j]), why))
        quiet = idx[~hit]
        self._accept(quiet, e[quiet])
        return fire
