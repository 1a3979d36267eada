"""Measurement validation for the self-tuning controller: single-sample outliers.

A sensor spike (:class:`eha_gym.faults.SensorSpikes`) enters a least-squares
estimator as the target of its sample's update and, for the next three samples,
inside the regressor; an error clip bounds only the first (docs/RELIABILITY.md,
"Spikes"). :class:`OutlierGate` removes the sample before the estimator sees it.

At every sample the one-step prediction of the current estimate,
``y_hat(k) = phi(k)' theta`` (``phi`` built from the *validated* past outputs),
gives the a-priori error ``e(k) = y(k) - y_hat(k)`` (scaled units, ``y /
y_scale``). The sample is an outlier when

``|e(k)| > max(threshold * 1.4826 * median(|e| of the last window accepted), floor)``

(the median absolute error as a robust scale: a spike does not inflate it). An
outlier is replaced by ``y_hat(k)`` in the estimator's data and in the regressors
that follow, skips the estimator's update and the detector, and the control law
sees ``y_hat(k)`` too. At most `max_run` samples in a row are replaced: a real
change of the plant keeps the error large, and the next sample passes (the
detector then sees it); the gate is then off for `window` samples, while the
scale learns the new errors. Until `min_samples` errors are in its window the bound
is the floor alone, so a spike in an episode's first samples, where the estimator's
covariance is largest, is replaced too.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from baselines.estimation.change_detection import MAD_TO_SIGMA, _check_count

__all__ = ["BatchedOutlierFilter", "OutlierFilter", "OutlierGate"]


@dataclass(frozen=True)
class OutlierGate:
    """Settings of the single-sample outlier gate (see the module docstring).

    Parameters
    ----------
    threshold : float
        Robust standard deviations (> 0) beyond which an error marks an outlier.
    floor : float
        Smallest threshold, scaled units (``y / y_scale``: the default 0.2 is 2 mm
        at the default ``y_scale`` of 0.01 m), >= 0.
    window : int
        Accepted errors the robust scale is the median of (>= 3).
    max_run : int
        Samples in a row that may be replaced (>= 1); the next one passes.
    min_samples : int
        Errors in the window before the robust scale enters the bound (1 ..
        `window`); before them the bound is `floor`.

    Notes
    -----
    The defaults were chosen with ``scripts/reliability.py --parts spikes``
    (docs/RELIABILITY.md).
    """

    threshold: float = 8.0
    floor: float = 0.2
    window: int = 15
    max_run: int = 1
    min_samples: int = 10

    def __post_init__(self) -> None:
        if not (math.isfinite(self.threshold) and self.threshold > 0.0):
            raise ValueError(
                f"threshold must be a finite number > 0, got {self.threshold!r}"
            )
        if not (math.isfinite(self.floor) and self.floor >= 0.0):
            raise ValueError(f"floor must be a finite number >= 0, got {self.floor!r}")
        for name, low in (("window", 3), ("max_run", 1), ("min_samples", 1)):
            _check_count(getattr(self, name), name, low)
        if self.min_samples > self.window:
            raise ValueError(
                f"min_samples must be <= window ({self.window}), "
                f"got {self.min_samples!r}"
            )


class OutlierFilter:
    """The gate's state over an episode: validated past outputs, recent errors.

    Parameters
    ----------
    gate : OutlierGate
    """

    def __init__(self, gate: OutlierGate) -> None:
        self.gate = gate
        self.reset()

    def reset(self) -> None:
        """Start an episode: no past outputs, no errors, nothing replaced."""
        self._past: list[float] | None = None
        self._errors: deque[float] = deque(maxlen=self.gate.window)
        self._run = 0
        self._hold = 0  # samples left with the gate off (after a persistent error)
        #: Sample indices ``k`` of the replaced samples this episode.
        self.replaced: list[int] = []
        #: Samples replaced, then found to be the plant's and put back.
        self.restored: list[int] = []

    def threshold(self) -> float:
        """The error bound now (scaled units); the floor before `min_samples` errors."""
        g = self.gate
        if len(self._errors) < g.min_samples:
            return g.floor
        ordered = sorted(self._errors)
        n = len(ordered)
        half = n // 2
        mid = ordered[half] if n % 2 else 0.5 * (ordered[half - 1] + ordered[half])
        return max(g.threshold * MAD_TO_SIGMA * mid, g.floor)

    def validate(
        self,
        k: int,
        y: list[float],
        u: list[float],
        theta: list[float],
        y_scale: float,
        u_scale: float,
    ) -> tuple[list[float], bool]:
        """The outputs ``[y(k), y(k-1), ...]`` (m) to use, and if ``y(k)`` was replaced.

        ``y`` and ``u`` are the observation's histories (m, V; ``u[0] = u(k-1)``),
        ``theta`` the estimate ``[a1, a2, a3, b1, b2, b3]`` in scaled units.
        """
        past = self._past
        if k == 0 or past is None:
            self._past = list(y)
            return self._past, False
        out = [y[0], *past[: len(y) - 1]]

        def predicted(hist: list[float]) -> float:
            """The one-step prediction of y(k) / y_scale from the outputs ``hist``."""
            return (
                -theta[0] * hist[1]
                - theta[1] * hist[2]
                - theta[2] * hist[3]
                + theta[3] * u[0] / u_scale
                + theta[4] * u[1] / u_scale
                + theta[5] * u[2] / u_scale
            )

        now = y[0] / y_scale
        scaled = [v / y_scale for v in out]
        pred = predicted(scaled)
        err = abs(now - pred)
        if self._run:
            # y(k-1) was replaced. Had it been a spike, its prediction explains
            # y(k) better than the reading does; otherwise the reading was the
            # plant's (a transient): it goes back into the history.
            err_raw = abs(now - predicted([scaled[0], y[1] / y_scale, *scaled[2:]]))
            if err_raw < err:
                out[1] = y[1]
                self.replaced.pop()
                self.restored.append(k - 1)
                self._hold = self.gate.window  # (so y(k) is not replaced below)
                self._run = 0
                err = err_raw
        large = not (err <= self.threshold())  # (NaN: large)
        replaced = False
        if large and self._run < self.gate.max_run and not self._hold:
            out[0] = pred * y_scale
            self._run += 1
            self.replaced.append(k)
            replaced = True
        else:
            if large and self._run:  # the error persists: no outlier, a change
                self._hold = self.gate.window
            elif self._hold:
                self._hold -= 1
            self._run = 0
            if math.isfinite(err):
                self._errors.append(err)
        self._past = out
        return out, replaced


class BatchedOutlierFilter:
    """N copies of :class:`OutlierFilter`, one per row: the same operations per row.

    Parameters
    ----------
    gate : OutlierGate
    n : int
        Rows.
    """

    def __init__(self, gate: OutlierGate, n: int) -> None:
        self.gate = gate
        self.n = n
        self._past: np.ndarray | None = None  # validated outputs (n_hist, n)
        self._errors = np.full((gate.window, n), np.nan)  # accepted errors (a ring)
        self._next = np.zeros(n, dtype=np.int64)  # the ring's next slot
        self._count = np.zeros(n, dtype=np.int64)
        self._run = np.zeros(n, dtype=np.int64)
        self._hold = np.zeros(n, dtype=np.int64)
        self._started = np.zeros(n, dtype=bool)
        #: Per row, the sample indices ``k`` of the replaced samples this episode.
        self.replaced: list[list[int]] = [[] for _ in range(n)]

    def reset(self, rows: Any) -> None:
        """Start the episode of ``rows`` (a boolean mask)."""
        self._errors[:, rows] = np.nan
        for name in ("_next", "_count", "_run", "_hold"):
            getattr(self, name)[rows] = 0
        self._started[rows] = False
        for i in np.flatnonzero(rows).tolist():
            self.replaced[i] = []

    def threshold(self) -> np.ndarray:
        """Each row's error bound now (scaled units; the floor before `min_samples`)."""
        g = self.gate
        ordered = np.sort(self._errors, axis=0)  # (the empty slots, NaN, last)
        n = np.maximum(self._count, 1)
        cols = np.arange(self.n)
        upper = ordered[n // 2, cols]
        lower = ordered[np.maximum(n // 2 - 1, 0), cols]
        mid = np.where(n % 2 == 1, upper, 0.5 * (lower + upper))
        out = np.maximum(g.threshold * MAD_TO_SIGMA * mid, g.floor)
        return np.where(self._count < g.min_samples, g.floor, out)

    def validate(
        self, k: Any, y: Any, u: Any, theta: Any, y_scale: float, u_scale: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """The outputs (n_hist, n) to use, and the rows whose ``y(k)`` was replaced.

        As :meth:`OutlierFilter.validate` per row: ``k`` (n,) the rows' samples,
        ``y`` and ``u`` the observation's columns, ``theta`` (6, n) the scaled
        estimates.
        """
        g = self.gate
        y = np.asarray(y, dtype=float)
        if self._past is None:
            self._past = y.copy()
        fresh = (np.asarray(k) == 0) | ~self._started
        out = np.vstack([y[:1], self._past[:-1]])
        out[:, fresh] = y[:, fresh]
        self._started |= True
        th = theta
        uu = (th[3] * u[0] / u_scale, th[4] * u[1] / u_scale, th[5] * u[2] / u_scale)

        def predicted(h1: Any, h2: Any, h3: Any) -> Any:
            return -th[0] * h1 - th[1] * h2 - th[2] * h3 + uu[0] + uu[1] + uu[2]

        now = y[0] / y_scale
        scaled = out / y_scale
        pred = predicted(scaled[1], scaled[2], scaled[3])
        err = np.abs(now - pred)
        live = ~fresh
        run = live & (self._run > 0)
        if run.any():  # y(k-1) replaced: put it back where the reading explains y(k)
            y1 = y[1] / y_scale
            err_raw = np.abs(now - predicted(y1, scaled[2], scaled[3]))
            back = run & (err_raw < err)
            if back.any():
                out[1, back] = y[1, back]
                for i in np.flatnonzero(back).tolist():
                    self.replaced[i].pop()
                self._hold[back] = g.window
                self._run[back] = 0
                err = np.where(back, err_raw, err)
        large = ~(err <= self.threshold())  # (NaN: large)
        replace = live & large & (self._run < g.max_run) & (self._hold == 0)
        if replace.any():
            out[0, replace] = pred[replace] * y_scale
            self._run[replace] += 1
            ks = np.broadcast_to(np.asarray(k), (self.n,))
            for i in np.flatnonzero(replace).tolist():
                self.replaced[i].append(int(ks[i]))
        keep = live & ~replace
        persist = keep & large & (self._run > 0)
        self._hold[persist] = g.window
        count_down = keep & ~persist & (self._hold > 0)
        self._hold[count_down] -= 1
        self._run[keep] = 0
        add = keep & np.isfinite(err)
        if add.any():
            idx = np.flatnonzero(add)
            self._errors[self._next[idx], idx] = err[idx]
            self._next[idx] = (self._next[idx] + 1) % g.window
            self._count[idx] = np.minimum(self._count[idx] + 1, g.window)
        self._past = out
        return out, replace
