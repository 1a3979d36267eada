"""Aggregate scores the way rliable does: IQM, stratified-bootstrap intervals, P(X < Y).

RL results are reported as the interquartile mean (IQM) over runs x episodes with
95 % stratified-bootstrap confidence intervals, not as the mean of one run (Agarwal et
al., 2021, "Deep RL at the edge of the statistical precipice"; the ``rliable``
package), here with numpy and scipy (``rliable`` 1.2.0 needs old ``arch`` and
``pandas`` pins); ``tests/test_intervals.py`` checks them against independent
computations and against values recorded from ``rliable`` 1.2.0.

Scores are costs here: lower is better. A score matrix has shape ``(runs, tasks)``
(e.g. training seeds x evaluation episodes, or seeds x 1 with the episodes
flattened); the stratified bootstrap resamples the runs of each task (column)
independently, as ``rliable.library.get_interval_estimates`` does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats

__all__ = [
    "ROUNDOFF",
    "Interval",
    "distinct_tasks",
    "Profile",
    "iqm",
    "iqm_interval",
    "performance_profile",
    "probability_of_improvement",
    "stratified_bootstrap",
]

FloatArray = NDArray[np.float64]
#: Percent of the bootstrap distribution left out on each side of a 95 % interval
#: (as computed, 2.5 plus round-off: the published intervals' percentiles).
_TAIL = 50.0 * (1.0 - 0.95)


def _scores(scores: ArrayLike, name: str = "scores") -> FloatArray:
    x = np.asarray(scores, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.size == 0:
        raise ValueError(
            f"{name} must be a non-empty (runs, tasks) matrix, got shape {x.shape}"
        )
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name} must be finite, got {x[~np.isfinite(x)][:3]} ...")
    return x


#: Relative difference below which two costs are one (the benchmark's tolerance,
#: ``baselines.benchmark.aggregate.ROUNDOFF``: the same episode gives the same bits).
ROUNDOFF = 1e-12


def distinct_tasks(scores: ArrayLike) -> FloatArray:
    """``scores`` with each repeated task (column) kept once: the (runs, tasks) form.

    A column equal to an earlier one for every run (to :data:`ROUNDOFF`) is the same
    episode measured again (a deterministic env gives one episode for every seed),
    not another task: counting it would narrow the interval for nothing. The
    first of each set of equal columns is kept, in order.

    Examples
    --------
    >>> distinct_tasks([[1.0, 1.0, 2.0], [3.0, 3.0, 4.0]]).tolist()  # 2 tasks
    [[1.0, 2.0], [3.0, 4.0]]
    >>> distinct_tasks([[1.0, 1.0], [3.0, 5.0]]).shape  # equal for one run only
    (2, 2)
    """
    x = _scores(scores)
    kept: list[int] = []
    for j in range(x.shape[1]):
        same = (np.allclose(x[:, j], x[:, k], rtol=ROUNDOFF, atol=0.0) for k in kept)
        if not any(same):
            kept.append(j)
    return x[:, kept]


def iqm(scores: ArrayLike) -> float:
    """Interquartile mean: the mean of the middle 50 % of all scores.

    ``scipy.stats.trim_mean(scores, 0.25, axis=None)``, as ``rliable.metrics.
    aggregate_iqm``: a quarter of the values cut at each end (rounded down).

    Examples
    --------
    >>> iqm([1.0, 2.0, 3.0, 4.0, 100.0, 6.0, 7.0, 8.0])  # mean of 3, 4, 6, 7
    5.0
    """
    return float(stats.trim_mean(_scores(scores).ravel(), 0.25, axis=None))


def stratified_bootstrap(
    scores: ArrayLike, *, reps: int = 2000, seed: int = 0
) -> FloatArray:
    """``reps`` stratified bootstrap resamples of ``scores``.

    Each resample draws, for every task (column) independently, as many runs as
    there are, with replacement.

    Parameters
    ----------
    scores : array_like, shape (runs, tasks) or (runs,)
    reps : int
        Number of resamples (>= 1).
    seed : int
        Seed of the resampling generator.

    Returns
    -------
    ndarray, shape (reps, runs, tasks)
    """
    x = _scores(scores)
    if isinstance(reps, bool) or not isinstance(reps, int) or reps < 1:
        raise ValueError(f"reps must be a positive integer, got {reps!r}")
    runs, tasks = x.shape
    rows = np.random.default_rng(seed).integers(0, runs, (reps, runs, tasks))
    return np.asarray(x[rows, np.arange(tasks)], dtype=np.float64)


@dataclass(frozen=True)
class Interval:
    """A point estimate and its percentile interval."""

    value: float
    low: float
    high: float

    def __str__(self) -> str:
        return f"{self.value:.4g} [{self.low:.4g}, {self.high:.4g}]"


def iqm_interval(scores: ArrayLike, *, reps: int = 2000, seed: int = 0) -> Interval:
    """IQM with its 95 % stratified-bootstrap percentile interval.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> ci = iqm_interval(rng.normal(10.0, 1.0, (5, 20)), reps=500)
    >>> ci.low < ci.value < ci.high and abs(ci.value - 10.0) < 0.3
    True
    """
    x = _scores(scores)
    resamples = stratified_bootstrap(x, reps=reps, seed=seed).reshape(reps, -1)
    boot = stats.trim_mean(resamples, 0.25, axis=1)
    low, high = np.percentile(boot, [_TAIL, 100.0 - _TAIL])
    return Interval(iqm(x), float(low), float(high))


def probability_of_improvement(x_costs: ArrayLike, y_costs: ArrayLike) -> float:
    """P(X < Y): the chance that a run of X costs less than a run of Y on a task.

    Per task (column), the Mann-Whitney statistic ``mean over pairs of 1[x < y] +
    1/2 1[x == y]``, averaged over the tasks (``rliable.metrics.
    probability_of_improvement`` with lower-is-better scores).

    Examples
    --------
    >>> probability_of_improvement([[1.0], [2.0]], [[1.5], [3.0]])  # 3 of 4 pairs
    0.75
    """
    x, y = _scores(x_costs, "x_costs"), _scores(y_costs, "y_costs")
    if x.shape[1] != y.shape[1]:
        raise ValueError(
            f"x_costs and y_costs must have the same tasks, got {x.shape[1]} and "
            f"{y.shape[1]} columns"
        )
    less = (x[:, None, :] < y[None, :, :]).mean(axis=(0, 1))
    ties = (x[:, None, :] == y[None, :, :]).mean(axis=(0, 1))
    return float(np.mean(less + 0.5 * ties))


@dataclass(frozen=True)
class Profile:
    """A performance profile and its pointwise bootstrap band."""

    taus: FloatArray
    fraction: FloatArray
    low: FloatArray
    high: FloatArray


def performance_profile(
    costs: ArrayLike,
    taus: ArrayLike,
    *,
    reps: int = 2000,
) -> Profile:
    """Fraction of runs x tasks whose cost is at most ``tau``, for each ``tau``.

    The cost form of rliable's ``create_performance_profile`` (there: the fraction
    of scores above tau), with the band of its stratified bootstrap: 95 % percentile
    intervals of the fraction over resamples of the runs within each task.

    Examples
    --------
    >>> p = performance_profile([[1.0, 2.0], [3.0, 4.0]], [0.5, 2.0, 4.0], reps=10)
    >>> p.fraction.tolist()
    [0.0, 0.5, 1.0]
    """
    x = _scores(costs, "costs")
    t = np.asarray(taus, dtype=np.float64).reshape(-1)
    if t.size == 0 or not np.all(np.isfinite(t)):
        raise ValueError(f"taus must be a non-empty finite array, got {t[:3]} ...")
    fraction = (x.reshape(-1)[:, None] <= t[None, :]).mean(axis=0)
    boot = stratified_bootstrap(x, reps=reps, seed=0).reshape(reps, -1)
    per_rep = (boot[:, :, None] <= t[None, None, :]).mean(axis=1)
    low, high = np.percentile(per_rep, [_TAIL, 100.0 - _TAIL], axis=0)
    return Profile(t, fraction, low, high)
