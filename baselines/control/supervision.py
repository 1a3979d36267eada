"""The supervisory guards of the self-tuning controller.

- :class:`MonitoringSignal` and the two-model supervisor of
  :class:`~baselines.control.parts.MultipleModels`, which keeps the design in use
  after a detected change until the restarted estimate predicts better;
- :class:`Supervisor`: switching among complete loops by their unfalsified cost;
  :data:`DEFAULT_SUPERVISOR`, the one of ``SelfTuningController()``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from baselines.control.parts import MultipleModels, _loop_parts
from baselines.control.policy import _nonnegative
from baselines.control.presets import preset

__all__ = ["DEFAULT_SUPERVISOR", "MonitoringSignal", "Supervisor"]


class MonitoringSignal:
    """``J(k) = a e(k)^2 + b S(k)``, ``S(k) = l S(k-1) + e(k)^2``, ``S = 0`` at start.

    Parameters
    ----------
    a, b, forgetting : float
        As :class:`~baselines.control.parts.MultipleModels`.
    """

    def __init__(self, a: float, b: float, forgetting: float) -> None:
        self.a, self.b, self.forgetting = float(a), float(b), float(forgetting)
        self.reset()

    def reset(self) -> None:
        """Forget the past: ``S = 0``."""
        self.sum = 0.0

    def update(self, e: float) -> float:
        """Add the error ``e`` of one sample; return ``J(k)``."""
        e2 = e * e
        self.sum = self.forgetting * self.sum + e2
        return self.a * e2 + self.b * self.sum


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

    Every candidate (a complete :class:`SelfTuningController` loop) runs on the
    recorded data; the *active* one is in the loop. Each candidate ``i`` is scored
    through its *fictitious reference* [1]_, the reference for which its law
    ``F_i u = K_fi r_i - G_i y`` reproduces the recorded ``u`` and ``y``,

    ``r_i(k) = r(k) + (u(k) - v_i(k)) / K_fi``,  ``v_i(k) = K_fi r(k) - G_i y(k) -
    sum_{j>=1} f_ij u(k-j)``,

    and the error of the recorded output against the desired closed loop driven by
    it, ``e_i(k) = y(k) - M r_i(k)``, with ``M = K_f0 B_0 / (A_0 F_0 + B_0 G_0)`` the
    initial design's closed loop. The monitoring signal is ``J_i(k) = l J_i(k-1) +
    e_i(k)^2`` [m^2]. The supervisor switches to the best candidate when

    ``(1 + h) J_best(k) + floor < J_active(k)``

    (scale-independent hysteresis [2]_, with a floor for noise-free data). For
    `hold` samples after the active candidate's detector fires, ``h`` is
    `hold_hysteresis`; when the hold ends, every ``J_i`` restarts at 0, so the
    candidates are compared on the data after the transient, with the laws they
    re-designed during it.

    A candidate whose detector withdraws an alarm (a sensor outlier's, see
    :class:`~baselines.estimation.change_detection.InnovationDetector`'s
    ``outlier_lookahead``) takes that reset back: it ends the hold and does not
    count as a reset of the loop. When a candidate withdraws a gross outlier's
    (:data:`~baselines.estimation.change_detection.GROSS_OUTLIER`), the sensor throws
    outliers: the first candidate with an outlier gate takes the loop for the rest of
    the episode.

    Parameters
    ----------
    candidates : tuple of (str or dict)
        Names of :data:`~baselines.control.presets.PRESETS` or dicts of a loop's
        parts (``estimator``, ``detector``, ``guards``:
        :mod:`baselines.control.parts`; those left out are the defaults), a loop
        each. The first starts in the loop.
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
        For an empty or ill-typed candidate list, an unknown preset name, a part
        of the wrong type or a setting out of range, naming it and the allowed.

    References
    ----------
    .. [1] M. G. Safonov and T.-C. Tsao, "The unfalsified control concept and
       learning", IEEE TAC 42(6), 1997.
    .. [2] J. P. Hespanha, D. Liberzon and A. S. Morse, "Hysteresis-based switching
       algorithms for supervisory control of uncertain systems", Automatica 39,
       2003.
    """

    candidates: tuple[Any, ...]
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
                f"dicts of a loop's parts), got {c!r}"
            )
        for one in c:
            if not isinstance(one, (str, dict)):
                raise ValueError(
                    "a candidate must be a preset name or a dict of a loop's parts "
                    f"(estimator, detector, guards); got {one!r}"
                )
        self.loops()
        if not (0.0 < self.forgetting < 1.0):
            raise ValueError(f"forgetting must be in (0, 1), got {self.forgetting!r}")
        for name in ("hysteresis", "floor", "hold_hysteresis"):
            _nonnegative(name, getattr(self, name))
        if int(self.hold) != self.hold or self.hold < 0:
            raise ValueError(f"hold must be an integer >= 0, got {self.hold!r}")

    def loops(self) -> list[dict[str, Any]]:
        """The parts of each candidate loop, checked (those left out: defaults)."""
        return [
            _loop_parts(preset(c) if isinstance(c, str) else c) for c in self.candidates
        ]


#: The supervisor of ``SelfTuningController()``: over ``triggered_reid`` and
#: ``triggered`` (adaptation on a detected change, with and without re-identification
#: from a buffer; their detectors withdraw sensor outliers' alarms) and ``spikes``
#: (the outlier gate and the robust CUSUM, for a sensor that throws spikes: it takes
#: the loop at the first gross outlier).
DEFAULT_SUPERVISOR = Supervisor(candidates=("triggered_reid", "triggered", "spikes"))


def closed_loop_spec(design: Any) -> tuple[Any, Any]:
    """``(K_f0 B_0, A_0 F_0 + B_0 G_0)`` of a design, the latter monic: M's num, den."""
    cl = np.polyadd(np.convolve(design.A, design.F), np.convolve(design.B, design.G))
    return design.Kf * np.asarray(design.B), cl / cl[0]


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
        self.locked = False  # a candidate handed the loop for good (hand_over)
        self.switches: list[tuple[int, int]] = []

    def release(self) -> None:
        """End the hold: the reset that armed it was withdrawn."""
        self._held = 0

    def hand_over(self, k: int, i: int) -> None:
        """Put candidate ``i`` in the loop from sample ``k`` to the episode's end."""
        self._held = 0
        self.locked = True
        if i != self.active:
            self.active = i
            self.switches.append((k, i))

    def choose(self, k: int, y: float, fired: bool) -> int:
        """Score the output ``y(k)``; return the candidate for ``u(k)``.

        ``fired``: the active candidate's detector fired at this sample; for `hold`
        samples from then on a switch needs the margin of `hold_hysteresis`.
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
            if not self._held:  # the hold ends: compare on the data after it
                self.J = [0.0] * self.n
        J, a = self.J, self.active
        if self.locked:
            return a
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


class _BatchedSupervisor:
    """:class:`_Supervisor` for N rows (columns): one held model per row.

    Each row decides as the single supervisor on its samples, with its operations
    in the same order (bitwise the same numbers). ``theta``: (6, N) columns.
    """

    def __init__(self, settings: MultipleModels, n: int) -> None:
        self.settings = settings
        self.threshold = 1.0 + settings.hysteresis
        self._a, self._b = float(settings.a), float(settings.b)
        self._l = float(settings.forgetting)
        self.active = np.zeros(n, dtype=bool)
        self.theta = np.zeros((6, n))
        self.n = np.zeros(n, dtype=np.int64)
        # S of the held and of the fresh model's monitoring signal, per row.
        self._sums = np.zeros((2, n))
        self.switches: list[list[int]] = [[] for _ in range(n)]

    @property
    def sums(self) -> Any:
        """S of the held and of the fresh model's monitoring signal, (2, N)."""
        return self._sums

    def reset(self, rows: Any) -> None:
        """Start the episode of ``rows`` (a boolean mask): no change pending."""
        self.active[rows] = False
        self.n[rows] = 0
        for i in np.flatnonzero(rows).tolist():
            self.switches[i] = []

    def start(self, rows: Any, theta_held: Any) -> None:
        """A detected change in ``rows``: hold their columns of ``theta_held``."""
        self.active[rows] = True
        self.theta[:, rows] = theta_held[:, rows]
        self.n[rows] = 0
        self._sums[:, rows] = 0.0

    def trusts(self, rows: Any, theta: Any) -> Any:
        """Where a row of ``rows`` has its candidate's B(1) within ``b1_ratio``."""
        out = np.zeros(len(self.active), dtype=bool)
        rng = self.settings.b1_ratio
        if rng is None:
            return out
        idx = np.flatnonzero(rows)
        th, ts = self.theta[:, idx], theta[:, idx]
        held = th[3] + th[4] + th[5]
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = (ts[3] + ts[4] + ts[5]) / held
        out[idx] = (held != 0.0) & (rng[0] <= ratio) & (ratio <= rng[1])
        return out

    def update(self, k: Any, rows: Any, phi: Any, y: Any, eps_fresh: Any) -> Any:
        """Score one sample of ``rows`` (scaled units); True where the fresh takes over.

        ``k``, ``y``, ``eps_fresh``: shape (N,); ``phi``: (6, N) columns.
        """
        idx = np.flatnonzero(rows)
        th, p = self.theta[:, idx], phi[:, idx]
        pred = p[0] * th[0]
        for j in range(1, 6):
            pred = pred + p[j] * th[j]
        e = np.stack([y[idx] - pred, eps_fresh[idx]])
        e2 = e * e
        s = self._l * self._sums[:, idx] + e2
        j = self._a * e2 + self._b * s
        self._sums[:, idx] = s
        self.n[idx] += 1
        took = (self.n[idx] >= self.settings.min_samples) & (
            self.threshold * j[1] < j[0]
        )
        out = np.zeros(len(self.active), dtype=bool)
        out[idx[took]] = True
        self.active[out] = False
        for i in idx[took].tolist():
            self.switches[i].append(int(k[i]))
        return out


class _BatchedSwitching:
    """:class:`_Switching` for N rows, with its candidates: batched loops.

    Each row decides as the single switching logic on its samples, with its
    operations in the same order (bitwise the same numbers): each row's costs,
    hysteresis, active candidate and switches, and the covariance resets that acted
    on its loop (:attr:`events`, ``(row, k, time, statistic, reason)``).
    """

    def __init__(self, settings: Supervisor, candidates: list[Any], num: Any, den: Any):
        self.settings = settings
        self.candidates = candidates
        self.n = n = len(candidates)
        rows = candidates[0].n_envs
        self.num = [float(v) for v in num]
        self.den = [float(v) for v in den]
        self.active = np.zeros(rows, dtype=int)
        self.J = np.zeros((n, rows))
        self._r = np.zeros((n, len(self.num) - 1, rows))  # r_i(k-1), r_i(k-2), ...
        self._m = np.zeros((n, len(self.den) - 1, rows))  # ym_i(k-1), ...
        self._fresh = np.ones(rows, dtype=bool)  # histories still to fill (at rest)
        self._held = np.zeros(rows, dtype=np.int64)
        self._locked = np.zeros(rows, dtype=bool)
        # The candidate that gates outliers (the first, if several), or None.
        self._gated = next(
            (i for i, c in enumerate(candidates) if c.outlier_gate is not None), None
        )
        self._cols = np.arange(rows)
        self.switches: list[list[tuple[int, int]]] = [[] for _ in range(rows)]
        self.events: list[tuple[int, int, float, Any, str]] = []

    def reset(self, rows: Any) -> None:
        """Start the episode of ``rows`` (a boolean mask): candidate 0, no cost."""
        for c in self.candidates:
            c.reset(rows)
        self.active[rows] = 0
        self.J[:, rows] = 0.0
        self._fresh[rows] = True
        self._held[rows] = 0
        self._locked[rows] = False
        for i in np.flatnonzero(rows).tolist():
            self.switches[i] = []
        self.events = [e for e in self.events if not rows[e[0]]]

    def step(self, obs: Any, k: Any, r: Any, y: Any, u: Any) -> tuple[Any, Any]:
        """One sample: every candidate's, then the choice; ``(u(k), reset acted)``.

        ``obs``: the observations (N, n_obs); ``k``: each row's sample; ``r``,
        ``y``, ``u``: their columns (the controller's parse).
        """
        cols = self._cols
        steps = [c.step(obs) for c in self.candidates]
        proposals = np.stack([s[0] for s in steps])
        fired = np.stack([s[1] for s in steps])
        g = self._gated
        for c in self.candidates:  # resets taken back (as the single)
            for i, event in c.withdrawn.items():
                if event in self.events:
                    self.events.remove(event)
                    self._held[i] = 0
                if c.saw_outlier[i] and g is not None:
                    self._held[i] = 0  # the sensor throws outliers: hand over
                    self._locked[i] = True
                    if g != self.active[i]:
                        self.active[i] = g
                        self.switches[i].append((int(k[i]), g))
        a = self.choose(k, y[0], fired[self.active, cols])
        acted = fired[a, cols]
        for i in np.flatnonzero(acted).tolist():  # a reset that acts on the loop
            events = self.candidates[a[i]].detector.events
            self.events.append(next(e for e in reversed(events) if e[0] == i))
        u_k = proposals[a, cols]
        laws = [c.law for c in self.candidates]
        self.record(r, y, np.vstack([u_k[None, :], u]), laws)
        return u_k, acted

    def theta(self) -> Any:
        """Each row's active candidate's estimate, (N, 6)."""
        every = np.stack([c.theta for c in self.candidates])
        return every[self.active, self._cols]

    def design_events(self) -> list[Any]:
        """The failed re-designs ``(row, event)`` of each row's active candidate."""
        act = self.active
        return [
            (i, e)
            for c, cand in enumerate(self.candidates)
            for i, e in cand.design_events
            if act[i] == c
        ]

    def choose(self, k: Any, y: Any, fired: Any) -> Any:
        """Score the outputs ``y(k)`` (N,); return the candidate of each row for u(k).

        ``fired``: where the active candidate's detector fired at this sample.
        """
        if self._fresh.any():  # at rest: M(1) = 1
            f = self._fresh
            self._r[:, :, f] = y[f]
            self._m[:, :, f] = y[f]
            f[:] = False
        nn, dd = self.num, self.den
        lam = self.settings.forgetting
        for i in range(self.n):
            ri, mi = self._r[i], self._m[i]
            a: Any = 0
            for j in range(len(ri)):
                a = a + nn[j + 1] * ri[j]
            b: Any = 0
            for j in range(len(mi)):
                b = b + dd[j + 1] * mi[j]
            ym = a - b
            mi[1:] = mi[:-1]
            mi[0] = ym
            e = y - ym
            self.J[i] = lam * self.J[i] + e * e
        s = self.settings
        self._held[fired] = s.hold
        holding = self._held > 0
        self._held[holding] -= 1
        self.J[:, holding & (self._held == 0)] = 0.0  # the hold ends
        h = np.where(holding, s.hold_hysteresis, s.hysteresis)
        J, act = self.J, self.active
        best = np.zeros(len(act), dtype=int)
        for i in range(1, self.n):
            best[J[i] < J[best, np.arange(len(act))]] = i
        cols = np.arange(len(act))
        go = (best != act) & ((1.0 + h) * J[best, cols] + s.floor < J[act, cols])
        go &= ~self._locked
        for i in np.flatnonzero(go).tolist():
            self.switches[i].append((int(k[i]), int(best[i])))
        act[go] = best[go]
        return act

    def record(self, r: Any, y: Any, u: Any, laws: list[Any]) -> None:
        """Each candidate's fictitious reference from ``u[0] = u(k)`` (columns).

        ``y``, ``u``: column stacks ``[y(k), y(k-1), ...]``, ``[u(k), u(k-1), ...]``;
        ``laws``: ``(F, G, K_f)`` of each candidate, coefficient columns.
        """
        for i, (F, G, Kf) in enumerate(laws):
            v = Kf * r
            for j in range(len(G)):
                v = v - G[j] * y[j]
            for j in range(1, len(F)):
                v = v - F[j] * u[j]
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                ri = r + (u[0] - v) / Kf
            ri[~np.isfinite(ri)] = 1e3  # falsified (K_f = 0 included)
            hist = self._r[i]
            hist[1:] = hist[:-1]
            hist[0] = ri
