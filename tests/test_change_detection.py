"""Tests of baselines.estimation.change_detection: false-alarm rates against Gaussian
tail and CUSUM run-length formulas, detection delays, hold-off, warm-up, logging."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import binom, norm

from baselines.estimation.change_detection import (
    ChangeDetector,
    CusumDetector,
    InnovationDetector,
    NoReset,
    ResetEvent,
)

PHI0 = np.zeros(1)


def run(det: ChangeDetector, eps: np.ndarray) -> list[int]:
    return [k for k, e in enumerate(eps) if det.update(k, float(e), PHI0, None)]


def noise_then_shift(seed: int, n: int, k_change: int, shift: float) -> np.ndarray:
    e = np.random.default_rng(seed).standard_normal(n)
    e[k_change:] += shift
    return e


# ---------------------------------------------------------------------------------
# NoReset, events
# ---------------------------------------------------------------------------------


def test_no_reset_never_fires() -> None:
    det = NoReset()
    assert run(det, np.full(1000, 1e12)) == []
    assert det.events == []


def test_all_detectors_satisfy_the_protocol() -> None:
    for det in (NoReset(), InnovationDetector(), CusumDetector()):
        assert isinstance(det, ChangeDetector)
    event = ResetEvent(3, 0.15, 4.2, "x")
    with pytest.raises(AttributeError):
        event.k = 4  # type: ignore[misc]  # frozen


# ---------------------------------------------------------------------------------
# InnovationDetector
# ---------------------------------------------------------------------------------


def test_innovation_normalisation_uses_phi_P_phi() -> None:
    # z = eps / (sigma sqrt(1 + phi' P phi)); here phi' P phi = 1 + 1 + 2 * 0.5 = 3.
    P = np.array([[1.0, 0.5], [0.5, 1.0]])
    phi = np.array([1.0, 1.0])
    xi = phi @ P @ phi
    assert xi == 3.0
    s = 0.2 * math.sqrt(1 + xi)
    det = InnovationDetector(sigma=0.2, warmup=0, window=0)
    assert not det.update(0, 3.99 * s, phi, P)
    assert det.update(1, -4.01 * s, phi, P)
    assert det.events[0].statistic == pytest.approx(4.01)
    assert det.events[0].reason == "|z| > 4"


@pytest.mark.parametrize("sigma", [1.0, None])
def test_innovation_detects_a_mean_shift_within_a_few_samples(
    sigma: float | None,
) -> None:
    for seed in range(5):
        det = InnovationDetector(sigma=sigma)
        fired = run(det, noise_then_shift(seed, 1200, 1000, 5.0))
        # Per sample after the change, P(|z| > 4) = P(N > -1) = 0.84.
        assert fired and 1000 <= fired[0] <= 1004, fired
        assert all(k >= 1000 for k in fired)
        assert det.events[0].k == fired[0]
        assert det.events[0].time == pytest.approx(fired[0] * 0.05)


def test_innovation_n_of_m_rule_catches_a_moderate_shift() -> None:
    # A 2.5-sigma shift rarely exceeds 4 (P = 0.07) but exceeds 3 with P = 0.31:
    # 3 of the last 10 comes within ~10 samples.
    det = InnovationDetector(sigma=1.0, threshold=1e9)  # threshold test off
    fired = run(det, noise_then_shift(3, 1200, 1000, 2.5))
    assert fired and 1000 <= fired[0] <= 1025
    assert det.events[0].reason == "3 of last 10 |z| > 3"
    assert det.events[0].statistic == 3.0


@pytest.mark.parametrize("sigma", [1.0, None])
def test_innovation_false_alarms_on_stationary_noise(sigma: float | None) -> None:
    # P(|z| > 4) = 6.3e-5 and P(>= 3 of 10 above 3) ~ 2.4e-6 per sample: about 0.65
    # expected alarms in 1e4 samples; P(Poisson(0.65) >= 5) = 5e-4.
    p4 = 2 * norm.sf(4.0)
    p_window = binom.sf(2, 10, 2 * norm.sf(3.0))
    expected = 1e4 * (p4 + p_window)
    assert expected == pytest.approx(0.65, abs=0.05)
    e = np.random.default_rng(2024).standard_normal(10_000)
    assert len(run(InnovationDetector(sigma=sigma), e)) < 5


def test_innovation_threshold_rate_matches_gaussian_tail() -> None:
    # Calibration: threshold 3, no hold-off, no window, 1e5 samples.
    e = np.random.default_rng(11).standard_normal(100_000)
    det = InnovationDetector(threshold=3.0, sigma=1.0, holdoff=0, warmup=0, window=0)
    n = len(run(det, e))
    expected = 1e5 * 2 * norm.sf(3.0)  # 270
    assert abs(n - expected) < 4 * math.sqrt(expected)


def test_innovation_holdoff_and_warmup() -> None:
    det = InnovationDetector(sigma=1.0, holdoff=50, warmup=20)
    e = np.full(400, 100.0)  # a huge error from the start
    fired = run(det, e)
    # No alarm in the warm-up (calls 1..20, samples 0..19); then one every 51 samples.
    assert fired == [20, 71, 122, 173, 224, 275, 326, 377]
    assert [ev.k for ev in det.events] == fired
    det.reset()
    assert det.events == []
    assert run(det, e)[0] == 20


def test_innovation_sigma_estimate_and_floor() -> None:
    rng = np.random.default_rng(5)
    det = InnovationDetector()  # sigma estimated
    e = 0.01 * rng.standard_normal(3000)
    assert run(det, e) == []
    assert det.sigma == pytest.approx(0.01, rel=0.1)
    # A change and the re-convergence errors that follow do not inflate sigma much:
    # alarm and hold-off samples are excluded, others enter clipped at 3 sigma.
    s_before = det.sigma
    e2 = 0.01 * rng.standard_normal(500)
    e2[:30] += 0.5
    fired = [k for k, x in enumerate(e2, start=3000) if det.update(k, x, PHI0, None)]
    assert fired[0] == 3000
    assert det.sigma == pytest.approx(s_before, rel=0.2)

    # Noise-free plant: eps -> 0, sigma would go to 0; the floor keeps z finite and
    # small errors silent, while a real change (1e-3) still fires.
    det = InnovationDetector(sigma_floor=1e-6)
    quiet = np.zeros(300)
    quiet[::7] = 1e-12  # rounding-level errors
    assert run(det, quiet) == []
    assert det.sigma == pytest.approx(1e-6)
    assert det.update(300, 1e-3, PHI0, None)
    assert det.events[-1].statistic == pytest.approx(1e3)


def test_sigma_recursion_by_hand() -> None:
    # Warm-up of 3 samples: sigma0 = 1.4826 median|e|; then
    # sigma^2 <- 0.99 sigma^2 + 0.01 min(e^2, (3 sigma)^2) on non-alarm samples.
    det = InnovationDetector(warmup=3, window=0, sigma_smoothing=0.01, sigma_clip=3.0)
    for k, e in enumerate([0.1, -0.3, 0.2]):
        assert not det.update(k, e, PHI0, None)
    s0 = 1.482602218505602 * 0.2
    assert det.sigma == pytest.approx(s0, rel=1e-12)
    det.update(3, 0.5 * s0, PHI0, None)
    s2 = 0.99 * s0**2 + 0.01 * (0.5 * s0) ** 2
    assert det.sigma == pytest.approx(math.sqrt(s2), rel=1e-12)
    e = 3.5 * math.sqrt(s2)  # 3 < |z| < 4: no alarm, enters clipped at 3 sigma
    assert not det.update(4, e, PHI0, None)
    assert det.sigma == pytest.approx(math.sqrt(0.99 * s2 + 0.01 * 9 * s2), rel=1e-12)
    s3 = det.sigma
    assert s3 is not None
    assert det.update(5, 10 * s3, PHI0, None)  # alarm sample: not learnt
    assert det.sigma == s3


def test_innovation_validation() -> None:
    with pytest.raises(ValueError, match="warmup must be an integer >= 1, got 0"):
        InnovationDetector(warmup=0)  # sigma estimated: needs warm-up samples
    InnovationDetector(sigma=1.0, warmup=0)
    with pytest.raises(ValueError, match="threshold must be finite and > 0, got -1"):
        InnovationDetector(threshold=-1)
    with pytest.raises(ValueError, match="window_count must be <= window=4, got 5"):
        InnovationDetector(window=4, window_count=5)
    with pytest.raises(ValueError, match=r"sigma_smoothing must be in \(0, 1\]"):
        InnovationDetector(sigma_smoothing=0.0)
    det = InnovationDetector(sigma=1.0)
    with pytest.raises(ValueError, match="eps must be finite, got nan"):
        det.update(0, float("nan"), PHI0, None)


# ---------------------------------------------------------------------------------
# CusumDetector
# ---------------------------------------------------------------------------------


def test_cusum_recursion_by_hand() -> None:
    det = CusumDetector(nu=0.5, h=2.0, sigma=1.0, warmup=0, holdoff=3)
    z = [1.0, 1.0, -0.2, 1.5, 0.9]
    # g+ : 0.5, 1.0, 0.3, 1.3, 1.7 ; g- : 0, 0, 0, 0, 0
    for k, zk in enumerate(z):
        assert not det.update(k, zk, PHI0, None)
    assert det.g_plus == pytest.approx(1.7) and det.g_minus == 0.0
    assert det.update(5, 1.0, PHI0, None)  # g+ = 2.2 > 2
    (ev,) = det.events
    assert (ev.k, ev.time, ev.reason) == (5, 0.25, "cusum+ > 2")
    assert ev.statistic == pytest.approx(2.2)
    assert det.g_plus == 0.0 and det.g_minus == 0.0
    for k in range(6, 9):  # hold-off: samples 6, 7, 8
        assert not det.update(k, -100.0, PHI0, None)
    assert det.g_minus == 0.0
    assert det.update(9, -3.0, PHI0, None)  # g- = 2.5 > 2
    assert det.events[-1].reason == "cusum- > 2"


@pytest.mark.parametrize("sigma", [1.0, None])
def test_cusum_detects_a_mean_shift_quickly(sigma: float | None) -> None:
    for seed in range(5):
        det = CusumDetector(sigma=sigma)
        fired = run(det, noise_then_shift(seed, 1200, 1000, -2.0))
        # Expected delay (h + 1.166) / (delta - nu) = 11.17 / 1.5 = 7.4 samples.
        assert fired and 1000 <= fired[0] <= 1016, fired
        assert det.events[0].reason == "cusum- > 10"


@pytest.mark.parametrize("sigma", [1.0, None])
def test_cusum_false_alarms_on_stationary_noise(sigma: float | None) -> None:
    # Siegmund: two-sided ARL0 ~ (exp(2 nu b) - 1 - 2 nu b) / (4 nu^2), b = h + 1.166,
    # = 7.1e4 samples for h = 10: ~0.14 expected alarms in 1e4 samples.
    b = 10.0 + 1.166
    arl0 = (math.exp(b) - 1 - b) / 1.0
    assert 1e4 / arl0 == pytest.approx(0.14, abs=0.01)
    e = np.random.default_rng(2024).standard_normal(10_000)
    assert len(run(CusumDetector(sigma=sigma), e)) < 3


def test_cusum_run_length_matches_siegmund_for_h5() -> None:
    # Calibration of the recursion: h = 5, nu = 0.5, no hold-off, known sigma.
    b = 5.0 + 1.166
    arl_one_sided = (math.exp(2 * 0.5 * b) - 1 - 2 * 0.5 * b) / (2 * 0.5**2)
    arl_two_sided = arl_one_sided / 2  # ~ 469 samples
    e = np.random.default_rng(12).standard_normal(100_000)
    n = len(run(CusumDetector(h=5.0, sigma=1.0, holdoff=0, warmup=0), e))
    assert n == pytest.approx(1e5 / arl_two_sided, rel=0.2)


def test_cusum_validation_and_reset() -> None:
    with pytest.raises(ValueError, match="nu must be finite and >= 0, got -0.1"):
        CusumDetector(nu=-0.1)
    with pytest.raises(ValueError, match="h must be finite and > 0, got 0"):
        CusumDetector(h=0)
    with pytest.raises(ValueError, match="holdoff must be an integer >= 0, got 2.5"):
        CusumDetector(holdoff=2.5)  # type: ignore[arg-type]
    det = CusumDetector(sigma=1.0, warmup=0)
    det.update(0, 3.0, PHI0, None)
    assert det.g_plus == pytest.approx(2.5)
    det.reset()
    assert det.g_plus == 0.0 and det.events == [] and det.sigma == 1.0
