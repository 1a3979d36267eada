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
scale learns the new errors. The gate starts once `min_samples` errors are in its
window.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from baselines.estimation.change_detection import MAD_TO_SIGMA, _check_count

__all__ = ["OutlierGate", "OutlierFilter"]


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
        Errors in the window before the gate acts (1 .. `window`).

    Notes
    -----
    The defaults were chosen with ``scripts/reliability.py --parts spikes``
    (docs/RELIABILITY.md).
    """

    threshold: float = 8.0
    floor: float = 0.2
    window: int = 25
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
        """The error bound now (scaled units); ``inf`` before `min_samples` errors."""
        g = self.gate
        if len(self._errors) < g.min_samples:
            return math.inf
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
