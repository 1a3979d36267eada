"""The innovation detector on N independent rows, vectorised (the batched loops).

:class:`BatchedInnovationDetector` decides as N
:class:`~baselines.estimation.change_detection.InnovationDetector` objects, bit for bit,
its outlier screen and withdrawn alarms included.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from baselines.estimation.change_detection import (
    _NEVER,
    InnovationDetector,
    _check_count,
    learn_sigma2,
    robust_sigma2,
)

__all__ = ["BatchedInnovationDetector"]


class BatchedInnovationDetector:
    """:class:`InnovationDetector`'s rule for N independent rows, vectorised.

    Parameters
    ----------
    n_envs : int
        Number of independent detectors N.
    **settings
        ``threshold``, ``sigma_floor``, ``holdoff``, ``warmup``, ``window``,
        ``window_count``, ``window_level``, ``sigma_smoothing``, ``sigma_clip``,
        ``dt``: as :class:`InnovationDetector` (same defaults, validated by it: the
        settings live in :attr:`config`, one single detector).

    Notes
    -----
    Takes the *normalised* innovation ``e = eps / sqrt(1 + phi' P phi)`` (the single
    detector's ``eps`` with ``P=None``) and decides with the same rule, its pieces
    shared with the single detector (:func:`robust_sigma2`, :func:`learn_sigma2`,
    :meth:`InnovationDetector.reason`). A known ``sigma`` is not supported, and the
    alarms are logged as tuples ``(row, k, time, statistic, reason)`` in
    :attr:`events`.

    Raises
    ------
    ValueError
        If a parameter is out of range.
    """

    def __init__(self, n_envs: int, **settings: Any) -> None:
        if settings.get("sigma") is not None:
            raise ValueError(
                "BatchedInnovationDetector always estimates sigma; got "
                f"sigma={settings['sigma']!r}"
            )
        self.config = InnovationDetector(**settings)
        self.n_envs = N = _check_count(n_envs, "n_envs", 1)
        self._warm = np.zeros((N, self.config.warmup))
        self._recent = np.zeros((N, max(self.config.window, 1)), dtype=bool)
        self._n = np.zeros(N, dtype=np.int64)
        self._n_warm = np.zeros(N, dtype=np.int64)
        self._pos = np.zeros(N, dtype=np.int64)
        self._len = np.zeros(N, dtype=np.int64)
        self._n_high = np.zeros(N, dtype=np.int64)
        self._last_alarm = np.full(N, -_NEVER, dtype=np.int64)
        self._sigma2 = np.full(N, np.nan)
        # sigma_relearn: sigma^2 without the relearned levels, and the errors of the
        # hold-off's second half so far.
        self._noise2 = np.full(N, np.nan)
        self._late = np.zeros((N, self.config.holdoff - self.config.holdoff // 2))
        self._n_late = np.zeros(N, dtype=np.int64)
        #: (row, k, time, statistic, reason) of every alarm since the row's reset.
        self.events: list[tuple[int, int, float, float, str]] = []
        #: Each row's estimated change time at its last alarm (as the single's).
        self.onset = np.zeros(N, dtype=np.int64)
        # The outlier screen (as the single's): footprints o(k-1), o(k-2), o(k-3);
        # the tentative alarms: their hypotheses, A coefficients and the window,
        # last alarm and onset of before them.
        self._o = np.zeros((N, 3))
        self._tent = np.zeros(N, dtype=bool)
        self._t_run = np.zeros(N, dtype=np.int64)
        self._t_expl = np.zeros(N, dtype=bool)
        self._t_all = np.zeros((N, 3))
        self._t_none = np.zeros((N, 3))
        self._t_a = np.zeros((3, N))
        #: Each row's largest ``|o| / sigma`` of its latest withdrawn alarm.
        self.outlier_size = np.zeros(N)
        self._t_saved = tuple(v.copy() for v in self._stats())
        self.reset()

    def _stats(self) -> tuple[Any, ...]:
        """The window, its count, last alarm and onset (a tentative alarm's saved)."""
        return (self._recent, self._pos, self._len, self._n_high, self._last_alarm,
                self.onset)  # fmt: skip

    @property
    def pending(self) -> NDArray[np.bool_]:
        """The rows whose latest alarm is tentative (as the single's)."""
        return self._tent

    def reset(self, mask: ArrayLike | None = None) -> None:
        """Forget the state of the rows in ``mask`` (default all) and their events."""
        rows = np.ones(self.n_envs, bool) if mask is None else np.asarray(mask, bool)
        self._n[rows] = 0
        self._n_warm[rows] = 0
        self._last_alarm[rows] = -_NEVER
        self._sigma2[rows] = np.nan
        self._noise2[rows] = np.nan
        self._n_late[rows] = 0
        self._clear_window(rows)
        self._o[rows] = 0.0
        self._tent[rows] = False
        if mask is None:
            self.events = []
        else:
            self.events = [e for e in self.events if not rows[e[0]]]

    def _clear_window(self, rows: Any) -> None:
        self._recent[rows] = False
        self._pos[rows] = 0
        self._len[rows] = 0
        self._n_high[rows] = 0

    def update(
        self,
        k: NDArray[np.int64],
        e: NDArray[np.float64],
        rows: NDArray[np.bool_],
        a: NDArray[np.float64] | None = None,
    ) -> NDArray[np.bool_]:
        """Process one sample of the rows in ``rows``; True where a change is detected.

        Parameters
        ----------
        k : ndarray of int, shape (N,)
            Sample index of each row.
        e : ndarray, shape (N,)
            Normalised innovation ``eps / sqrt(1 + phi' P phi)`` (units of eps).
        rows : ndarray of bool, shape (N,)
            Rows that take a sample now (the others are left untouched).
        a : ndarray, shape (3, N), optional
            Each row's A coefficients (needed when ``outlier_lookahead`` > 0).

        Returns
        -------
        ndarray of bool, shape (N,)
            Rows that fire (reset the covariance now).

        Raises
        ------
        ValueError
            If ``e`` is not finite in a selected row.
        """
        if not np.isfinite(e[rows]).all():
            raise ValueError(f"eps must be finite, got {e[rows & ~np.isfinite(e)]}")
        cfg = self.config
        L = cfg.outlier_lookahead
        if L and a is None:
            raise ValueError(
                f"BatchedInnovationDetector(outlier_lookahead={L}).update needs the "
                "A coefficients a, shape (3, N); got a=None"
            )
        self._n[rows] += 1
        e_in = e
        warming = rows & np.isnan(self._sigma2)
        if warming.any():
            self._warm_up(np.flatnonzero(warming), e, a)
        if a is not None and L:  # screened of the outliers' footprints
            known = rows & ~warming
            o = self._o
            c = e - a[0] * o[:, 0]
            c -= a[1] * o[:, 1]
            c -= a[2] * o[:, 2]
            o[known, 1:] = o[known, :-1]
            o[known, 0] = 0.0
            e = np.where(known, c, e)
        live = rows & ~warming & (self._n > cfg.warmup)
        since = k - self._last_alarm
        if cfg.sigma_relearn:
            self._relearn_sigma(live, since, e_in)
        live &= since > cfg.holdoff
        if not live.any():
            return np.zeros(self.n_envs, dtype=bool)
        s = self._scale()
        az = np.abs(e / s)
        thr = live & (az > cfg.threshold)
        rest = live & ~thr
        win = self._window(np.flatnonzero(rest), az)
        fire = thr | win
        learn = rest & ~win
        if learn.any():
            rates = (cfg.sigma_smoothing, cfg.sigma_clip, cfg.sigma_floor)
            self._sigma2[learn] = learn_sigma2(self._sigma2[learn], e[learn], *rates)
            if cfg.sigma_relearn:
                n2 = self._noise2[learn]
                self._noise2[learn] = learn_sigma2(n2, e[learn], *rates)
        if a is not None and L and thr.any():  # tentative: confirm() decides
            t = np.flatnonzero(thr)
            for saved, now in zip(self._t_saved, self._stats(), strict=True):
                saved[t] = now[t]
            self._tent[t] = True
            self._t_run[t] = 1
            self._t_expl[t] = False
            self._t_none[t] = self._o[t]
            self._t_all[t] = self._o[t]
            self._t_all[t, 0] = e[t]
            self._t_a[:, t] = a[:, t]
        if fire.any():  # hold-off from now, window cleared, events
            f = np.flatnonzero(fire)
            self.onset[f] = k[f]
            for i in np.flatnonzero(win).tolist():  # the window's first high sample
                n = int(self._len[i])
                order = (self._pos[i] - n + np.arange(n)) % cfg.window
                first = int(np.argmax(self._recent[i, order]))
                self.onset[i] = int(k[i]) - n + 1 + first
            n_high = self._n_high[f].tolist()
            self._last_alarm[f] = k[f]
            self._n_late[f] = 0
            self._clear_window(f)
            for i, nh in zip(f.tolist(), n_high, strict=True):
                ki = int(k[i])
                st, why = (
                    (float(az[i]), cfg.reason(None))
                    if thr[i]
                    else (float(nh), cfg.reason(nh))
                )
                self.events.append((i, ki, ki * cfg.dt, st, why))
        return fire

    def _scale(self) -> NDArray[np.float64]:
        """Each row's scale of z: sigma, floored."""
        return np.maximum(np.sqrt(self._sigma2), self.config.sigma_floor)

    def _relearn_sigma(self, live: Any, since: Any, e: NDArray[np.float64]) -> None:
        """Collect the hold-off's second half; at its end, the relearned level."""
        hold = self.config.holdoff
        late = np.flatnonzero(live & (since <= hold) & (2 * since > hold))
        self._late[late, self._n_late[late]] = e[late]
        self._n_late[late] += 1
        for i in np.flatnonzero(live & (since > hold) & (self._n_late > 0)).tolist():
            late_e = self._late[i, : self._n_late[i]]
            level = robust_sigma2(late_e, self.config.sigma_floor)
            self._sigma2[i] = max(float(self._sigma2[i]), level)
            self._n_late[i] = 0

    def _warm_up(self, w: NDArray[np.intp], e: NDArray[np.float64], a: Any) -> None:
        """Collect e of the warming rows ``w``; at `warmup` samples, sigma.

        With the outlier screen, also the footprints of the warm-up's outliers (as
        :meth:`InnovationDetector._warm_outliers`).
        """
        self._warm[w, self._n_warm[w]] = e[w]
        self._n_warm[w] += 1
        done = w[self._n_warm[w] >= self.config.warmup]
        if done.size:
            floor = self.config.sigma_floor
            self._sigma2[done] = robust_sigma2(self._warm[done], floor)
            self._noise2[done] = self._sigma2[done]
            self._n_warm[done] = 0
            if self.config.outlier_lookahead:
                bound = self.config.threshold * np.maximum(
                    np.sqrt(self._sigma2[done]), floor
                )
                o = np.zeros((done.size, 3))
                ad = a[:, done]
                for j in range(self.config.warmup):
                    e = self._warm[done, j]
                    c = e - ad[0] * o[:, 0]
                    c -= ad[1] * o[:, 1]
                    c -= ad[2] * o[:, 2]
                    plant = np.abs(e) <= np.abs(c)  # the footprints explain nothing
                    c = np.where(plant, e, c)
                    o[plant] = 0.0
                    o[:, 1:] = o[:, :-1]
                    o[:, 0] = np.where(np.abs(c) > bound, c, 0.0)
                self._o[done] = o

    def confirm(
        self, k: NDArray[np.int64], e_old: NDArray[np.float64], rows: Any
    ) -> NDArray[np.int64]:
        """:meth:`InnovationDetector.confirm` of the tentative rows in ``rows``.

        Returns each row's verdict: 0 pending (and rows not in ``rows``), 1 kept,
        2 outliers (withdrawn).
        """
        rows = rows & self._tent
        verdict = np.zeros(self.n_envs, dtype=np.int64)
        if not rows.any():
            return verdict
        cfg = self.config
        bound = cfg.threshold * self._scale()
        a, ha, hn = self._t_a, self._t_all, self._t_none
        c_all = e_old - a[0] * ha[:, 0]
        c_none = e_old - a[0] * hn[:, 0]
        for j in (1, 2):
            c_all -= a[j] * ha[:, j]
            c_none -= a[j] * hn[:, j]
        ok_all, ok_none = np.abs(c_all) <= bound, np.abs(c_none) <= bound
        expl = self._t_expl
        plant = ok_none & (~ok_all | (np.abs(c_none) < np.abs(c_all)))
        kept = rows & (plant | (expl & ~ok_all))
        explains = rows & ~kept & ok_all & ~expl
        out = rows & ~kept & ok_all & expl
        more = rows & ~kept & ~ok_all & (self._t_run < cfg.outlier_lookahead)
        kept |= rows & ~kept & ~ok_all & ~more
        shift = explains | more
        ha[shift, 1:] = ha[shift, :-1]
        hn[shift, 1:] = hn[shift, :-1]
        ha[shift, 0] = np.where(more[shift], c_all[shift], 0.0)
        hn[shift, 0] = 0.0
        expl[explains] = True
        self._t_run[more] += 1
        if out.any():  # withdrawn: the state of before the alarm, the event gone
            w = np.flatnonzero(out)
            n2 = self._noise2[w] if cfg.sigma_relearn else self._sigma2[w]
            noise = np.maximum(np.sqrt(n2), cfg.sigma_floor)
            self.outlier_size[w] = np.abs(ha[w]).max(axis=1) / noise
            for saved, now in zip(self._t_saved, self._stats(), strict=True):
                now[w] = saved[w]
            self._n_late[w] = 0
            self._o[w] = ha[w]
            for i in w.tolist():
                j = next(j for j in range(len(self.events) - 1, -1, -1)
                         if self.events[j][0] == i)  # fmt: skip
                del self.events[j]
            verdict[out] = 2
        verdict[kept] = 1
        self._tent[kept | out] = False
        return verdict

    def _window(self, r: NDArray[np.intp], az: NDArray[np.float64]) -> Any:
        """The n-of-m rule on the rows ``r``; True where it fires (shape (N,))."""
        win = np.zeros(self.n_envs, dtype=bool)
        W = self.config.window
        if not W:
            return win
        high = az[r] > self.config.window_level
        pos = self._pos[r]
        drop = (self._len[r] == W) & self._recent[r, pos]
        self._n_high[r] += high.astype(np.int64) - drop
        self._recent[r, pos] = high
        self._pos[r] = (pos + 1) % W
        self._len[r] = np.minimum(self._len[r] + 1, W)
        win[r] = self._n_high[r] >= self.config.window_count
        return win
