"""IQM, stratified bootstrap and P(X < Y) against independent computations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from baselines.common.intervals import (
    iqm,
    iqm_interval,
    performance_profile,
    probability_of_improvement,
    stratified_bootstrap,
)


def test_iqm_is_the_mean_of_the_middle_half_by_hand():
    rng = np.random.default_rng(1)
    x = rng.lognormal(size=(6, 10))  # 60 values: cut 15 at each end
    middle = np.sort(x.ravel())[15:45]
    assert iqm(x) == pytest.approx(middle.mean(), rel=1e-14)
    assert iqm(x) != pytest.approx(x.mean(), rel=1e-3)  # outliers matter to the mean


def test_bootstrap_equals_an_explicit_per_column_resampling_loop():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(4, 3))
    got = stratified_bootstrap(x, reps=50, seed=7)
    rows = np.random.default_rng(7).integers(0, 4, (50, 4, 3))
    want = np.empty((50, 4, 3))
    for r in range(50):
        for j in range(3):  # each task resampled on its own: stratified
            for i in range(4):
                want[r, i, j] = x[rows[r, i, j], j]
    np.testing.assert_array_equal(got, want)
    # Every resampled value of a column comes from that column.
    for j in range(3):
        assert set(got[:, :, j].ravel()) <= set(x[:, j])


def test_interval_covers_the_truth_at_about_its_level():
    # 200 experiments of 5 runs x 8 tasks from N(0, 1): the 95 % interval of the
    # IQM (whose expectation is 0 by symmetry) should cover 0 in most of them.
    covered = 0
    for k in range(200):
        x = np.random.default_rng(100 + k).normal(size=(5, 8))
        ci = iqm_interval(x, reps=300, seed=k)
        covered += ci.low <= 0.0 <= ci.high
    assert 0.85 <= covered / 200 <= 1.0


def test_constant_scores_give_a_degenerate_interval():
    ci = iqm_interval(np.full((3, 4), 7.0), reps=20)
    assert (ci.value, ci.low, ci.high) == (7.0, 7.0, 7.0)


def test_probability_of_improvement_is_mann_whitney_u_over_pairs():
    rng = np.random.default_rng(3)
    x, y = rng.normal(0.0, 1.0, (7, 1)), rng.normal(0.5, 1.0, (9, 1))
    # scipy's U for "x greater" counts pairs x > y; P(X < Y) = 1 - U / (n m).
    u = stats.mannwhitneyu(x[:, 0], y[:, 0]).statistic
    assert probability_of_improvement(x, y) == pytest.approx(1.0 - u / 63, rel=1e-12)
    assert probability_of_improvement(x, x) == 0.5
    # Averaged over tasks.
    two = probability_of_improvement([[0.0, 5.0]], [[1.0, 4.0]])
    assert two == 0.5


def test_bad_scores_are_named():
    with pytest.raises(ValueError, match="finite"):
        iqm([1.0, np.nan])
    with pytest.raises(ValueError, match="reps must be a positive integer, got 0"):
        stratified_bootstrap([1.0, 2.0], reps=0)
    with pytest.raises(ValueError, match="same tasks, got 2 and 3"):
        probability_of_improvement(np.ones((2, 2)), np.ones((2, 3)))


def test_agrees_with_rliable():
    # Reference values from rliable 1.2.0 (arch 7.2.0, pandas 2.3.3) on this input:
    # metrics.aggregate_iqm(x), metrics.probability_of_improvement(-x, -1.2 x)
    # (rliable scores are higher-is-better: costs enter negated) and
    # library.get_interval_estimates({"a": x}, IQM, reps=4000) (arch's bootstrap,
    # its own random stream: the interval agrees to the bootstrap's noise).
    x = np.random.default_rng(4).lognormal(size=(5, 6))
    assert iqm(x) == pytest.approx(0.9467365619682859, rel=1e-14)
    assert probability_of_improvement(x, 1.2 * x) == pytest.approx(
        0.6266666666666667, rel=1e-14
    )
    ours = iqm_interval(x, reps=4000)
    assert ours.low == pytest.approx(0.6361147176162567, rel=0.05)
    assert ours.high == pytest.approx(1.497152030902649, rel=0.05)


def test_performance_profile_by_hand_and_against_rliable():
    x = np.random.default_rng(5).lognormal(size=(5, 6))
    taus = np.array([0.5, 1.0, 2.0])
    p = performance_profile(x, taus, reps=4000)
    # By hand: the share of the 30 costs at or below each tau.
    np.testing.assert_array_equal(p.fraction, [(x <= t).mean() for t in taus])
    # rliable 1.2.0: create_performance_profile({"a": -x}, -taus, reps=4000) (scores
    # higher-is-better, so costs and taus enter negated; no ties in this input).
    np.testing.assert_allclose(p.fraction, [0.33333333, 0.63333333, 0.83333333])
    np.testing.assert_allclose(p.low, [1 / 6, 0.46666667, 0.7], atol=0.07)
    np.testing.assert_allclose(p.high, [0.5, 0.8, 0.93333333], atol=0.07)
    assert np.all(p.low <= p.fraction) and np.all(p.fraction <= p.high)
    with pytest.raises(ValueError, match="taus must be a non-empty finite array"):
        performance_profile(x, [np.inf])
