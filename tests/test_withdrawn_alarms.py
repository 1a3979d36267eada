"""The innovation detector's withdrawal of a sensor outlier's alarm, by hand.

An additive outlier ``o`` on y(j) enters the equation errors of samples ``j .. j + 3``
of a third-order ARX model as ``o * (1, a_1, a_2, a_3)`` (from the model's
definition, ``e(k) = y(k) + a_1 y(k-1) + ... - B u``). The sequences below are
built from that, so the detector's verdicts follow from arithmetic done here.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import norm

from baselines import SelfTuningController, rollout
from baselines.control.parts import Innovation
from baselines.control.presets import preset
from baselines.control.supervision import Supervisor
from baselines.estimation.batched_detection import BatchedInnovationDetector
from baselines.estimation.change_detection import InnovationDetector

A = [-1.5, 0.7, -0.1]  # a_1, a_2, a_3 of the model
SIGMA = 0.01


def _noise(n: int, seed: int = 0) -> np.ndarray:
    return SIGMA * np.random.default_rng(seed).standard_normal(n)


def _run(e: np.ndarray) -> tuple[list, list, InnovationDetector]:
    """Feed e (the old model's errors: e itself); fired samples, verdicts, detector."""
    det = InnovationDetector(outlier_lookahead=2)
    fired, verdicts = [], []
    for k, ek in enumerate(e):
        if det.pending:
            verdicts.append((k, det.confirm(k, float(ek))))
            if verdicts[-1][1] == "outliers":
                det.sigma_then = det.sigma  # type: ignore[attr-defined]
        if det.update(k, float(ek), np.zeros(1), None, A):
            fired.append(k)
    return fired, verdicts, det


def test_a_spike_alarm_is_withdrawn_and_the_holdoff_with_it() -> None:
    e = _noise(200)
    j, o = 100, 80 * SIGMA
    e[j : j + 4] += o * np.array([1.0, *A])  # the spike's footprint
    e[150:] += 10 * SIGMA  # a real change, 50 samples later (inside a hold-off)
    fired, verdicts, det = _run(e)
    # j fires (tentative), j+1 is explained by the outlier, j+2 too: withdrawn.
    assert verdicts[:2] == [(j + 1, "pending"), (j + 2, "outliers")]
    size = abs(o + _noise(200)[j]) / det.sigma_then  # the sample's outlier / sigma
    assert det.outlier_size == pytest.approx(size, rel=1e-9)
    # The hold-off of the withdrawn alarm is gone: the change fires at once.
    assert fired == [j, 150]
    assert [ev.k for ev in det.events] == [150]


def test_a_change_alarm_is_kept_after_the_lookahead() -> None:
    e = _noise(200)
    e[100:] += 10 * SIGMA  # both hypotheses exceed on the samples after it
    fired, verdicts, det = _run(e)
    assert fired[0] == 100 and verdicts[:2] == [(101, "pending"), (102, "kept")]
    assert det.events[0].k == 100


def test_an_isolated_excursion_is_kept() -> None:
    e = _noise(200)
    e[100] += 6 * SIGMA  # no footprint: the next sample fits the plant, not an outlier
    fired, verdicts, det = _run(e)
    assert fired == [100] and verdicts == [(101, "kept")]
    assert [ev.k for ev in det.events] == [100]


def test_the_outliers_during_the_warm_up_leave_their_footprints() -> None:
    # A spike at sample 18 (in the warm-up): its footprint at 19-21 is removed, so
    # sample 21 (the first that may alarm) does not.
    e = _noise(60)
    e[18:22] += 80 * SIGMA * np.array([1.0, *A])
    fired, _, _ = _run(e)
    assert fired == []
    det = InnovationDetector()  # without the screen: the footprint alarms
    assert [k for k, ek in enumerate(e) if det.update(k, ek, np.zeros(1), None)]


def test_a_large_noise_sample_in_the_warm_up_leaves_no_footprint() -> None:
    # Warm-up errors of +-0.6745 SIGMA (sigma = SIGMA), one of 5 sigma at 15 that
    # is no outlier (nothing follows it), then zeros. Taken as an outlier, its
    # footprint -a_1 * 5 sigma = 7.5 sigma at 16 exceeds 4 sigma, and so on: the
    # footprints never die out, and sample 21 alarms. The plant's hypothesis
    # (|e| = 0 at 16) explains 16 better, so the footprints are dropped there.
    e = np.zeros(60)
    e[:20] = SIGMA * norm.ppf(0.75) * np.array([1.0, -1.0] * 10)
    e[15] = 5 * SIGMA
    _, _, det = _run(e[:20])
    assert det.sigma == pytest.approx(SIGMA, rel=1e-12)
    fired, _, _ = _run(e)
    assert fired == []


def test_lookahead_needs_the_a_coefficients() -> None:
    det = InnovationDetector(outlier_lookahead=2)
    with pytest.raises(ValueError, match="needs the model's A coefficients"):
        det.update(0, 0.0, np.zeros(1), None)
    with pytest.raises(ValueError, match="no tentative alarm"):
        det.confirm(0, 0.0)
    with pytest.raises(ValueError, match="outlier_lookahead must be an integer >= 0"):
        InnovationDetector(outlier_lookahead=-1)


@pytest.mark.parametrize("relearn", [False, True])
def test_batched_detector_decides_as_the_single(relearn: bool) -> None:
    rng = np.random.default_rng(3)
    n, N = 400, 6
    e = SIGMA * rng.standard_normal((n, N))
    for i in range(N):  # spikes (single and adjacent), an excursion, a change
        for j in rng.choice(np.arange(25, n - 5), size=6, replace=False):
            e[j : j + 4, i] += rng.choice([-1, 1]) * 60 * SIGMA * np.array([1.0, *A])
        e[int(rng.integers(30, n)), i] += 6 * SIGMA
        e[int(rng.integers(200, n)) :, i] += 8 * SIGMA
    e[300:, :3] *= 4.0  # residuals that grow after a change (sigma relearned)
    e[18, 1] = 6 * SIGMA  # a large warm-up sample that is no outlier
    e[8:12, 2] += 60 * SIGMA * np.array([1.0, *A])  # a warm-up spike
    a = np.repeat(np.array(A)[:, None], N, axis=1)
    kw = {"outlier_lookahead": 2, "sigma_relearn": relearn}
    singles = [InnovationDetector(**kw) for _ in range(N)]
    batch = BatchedInnovationDetector(N, **kw)
    rows = np.ones(N, dtype=bool)
    codes = {"pending": 0, "kept": 1, "outliers": 2, "plant": 3}
    for k in range(n):
        kk = np.full(N, k)
        want_v = np.zeros(N, dtype=np.int64)
        for i, d in enumerate(singles):
            if d.pending:
                want_v[i] = codes[d.confirm(k, float(e[k, i]))]
        got_v = batch.confirm(kk, e[k], rows)
        np.testing.assert_array_equal(got_v, want_v)
        want = [d.update(k, float(e[k, i]), np.zeros(1), None, A) for i, d in
                enumerate(singles)]  # fmt: skip
        np.testing.assert_array_equal(batch.update(kk, e[k], rows, a), want)
        np.testing.assert_array_equal(batch.pending, [d.pending for d in singles])
    want_ev = sorted((i, ev.k) for i, d in enumerate(singles) for ev in d.events)
    assert sorted((ev[0], ev[1]) for ev in batch.events) == want_ev
    assert len(want_ev) >= N  # every row kept its change
    np.testing.assert_array_equal(batch.outlier_size, [d.outlier_size for d in singles])


def test_sigma_is_relearned_at_the_end_of_the_holdoff() -> None:
    # A change at 200 after which the residuals are 5x larger: sigma then becomes
    # 1.4826 median |e| of the hold-off's second half (samples k0 + 26 .. k0 + 50),
    # then one EWMA step on sample k0 + 51: (1 - a) s2 + a min(e^2, 9 s2), a = 0.01.
    e = _noise(400, seed=5)
    e[200:] = 5.0 * e[200:] + 10 * SIGMA
    det = InnovationDetector(sigma_relearn=True)
    plain = InnovationDetector()
    k0 = None
    for k, ek in enumerate(e):
        before = det.sigma
        fired = det.update(k, float(ek), np.zeros(1), None)
        plain.update(k, float(ek), np.zeros(1), None)
        if fired and k0 is None:
            k0 = k
        if k0 is not None and k == k0 + 51:
            assert before is not None
            late = np.abs(e[k0 + 26 : k0 + 51])
            mad = float(np.median(late)) / norm.ppf(0.75)  # (1.4826 median)
            s2 = max(before**2, mad**2)
            if not fired:
                want = 0.99 * s2 + 0.01 * min(float(ek) ** 2, 9.0 * s2)
                assert det.sigma == pytest.approx(np.sqrt(want), rel=1e-12)
    assert k0 == 200
    # Without relearning, the larger residuals alarm again at the hold-offs' ends.
    assert len(det.events) < len(plain.events)
    with pytest.raises(ValueError, match="sigma_relearn"):
        InnovationDetector(sigma_relearn=1)  # type: ignore[arg-type]


def _spike_episode(times: tuple[float, ...] = (8.0, 12.0)) -> object:
    """20 s of EHA-v0 without a change, 50 um noise, +10 mm spikes at ``times``."""
    import gymnasium as gym

    from eha_gym.faults import SensorSpikes

    base = gym.make("EHA-v0", measurement_noise_std=5e-5, change_time=None,
                    duration=20.0, max_episode_steps=400)  # fmt: skip
    return SensorSpikes(base, probability=0.0, times=list(times))


def test_the_default_takes_a_spike_reset_back_and_hands_over() -> None:
    env = _spike_episode()
    ctrl = SelfTuningController(env=env)
    traj = rollout(env, ctrl, seed=0)
    assert traj.reset_times == ()  # both spikes' alarms were withdrawn
    # A gross outlier withdrawn in a held loop hands the loop to the gated
    # candidate (spikes) for good; without spikes it is not handed over.
    assert ctrl._switching.locked and ctrl.active is ctrl.candidates[2]
    assert all(to == 2 for k, to in ctrl.switches if k >= 160)
    calm = _spike_episode(times=())
    quiet = SelfTuningController(env=calm)
    rollout(calm, quiet, seed=0)
    assert not quiet._switching.locked
    # The same loops without the look-ahead reset on the first spike.
    loops = [dict(preset(n)) for n in ("triggered_reid", "triggered")]
    for p in loops:
        p["detector"] = Innovation()
    plain = SelfTuningController(
        env=env, supervisor=Supervisor(candidates=tuple(loops))
    )
    assert 8.0 <= rollout(env, plain, seed=0).reset_times[0] <= 8.2
