"""Hand-derived tests of baselines.estimation.robust_detection.RobustCusumDetector."""

import numpy as np
import pytest

from baselines.estimation.robust_detection import MAD_TO_SIGMA, RobustCusumDetector


def feed(det, eps):
    return [k for k, e in enumerate(eps) if det.update(k, e, np.zeros(1), None)]


def calm(n=100):
    # |e| = 1 everywhere: median |e| = 1, scale = 1.4826 exactly.
    return np.tile([1.0, -1.0], n // 2)


def test_scale_is_mad_of_window():
    det = RobustCusumDetector(warmup=10)
    feed(det, calm(40))
    assert det.scale == pytest.approx(MAD_TO_SIGMA)


def test_persistent_step_alarms_after_ceil_h_over_clip_minus_nu_samples():
    # A huge step is clipped at 3, each sample adds 3 - 0.5 = 2.5: the sum passes
    # h = 10 at the 5th sample (12.5 > 10), i.e. 4 samples after the step.
    eps = np.concatenate((calm(), np.full(10, 1e3)))
    assert feed(RobustCusumDetector(), eps) == [104]


def test_four_outliers_in_a_row_do_not_alarm():
    # calm() ends on -1, so g+ = 0 there; 4 x 2.5 = 10 is not > 10: a burst as long
    # as the ARX memory (na + 1 samples) is ignored.
    # -calm() starts on -1, so g+ falls from 10 to 10 - 0.674 - 0.5 and decays.
    eps = np.concatenate((calm(), np.full(4, 1e6), -calm()))
    assert feed(RobustCusumDetector(), eps) == []


def test_isolated_outliers_do_not_move_the_scale():
    eps = calm(200)
    eps[50::10] = 1e4  # 15 outliers in the window of 100
    det = RobustCusumDetector()
    assert feed(det, eps) == []
    assert det.scale == pytest.approx(MAD_TO_SIGMA)


def test_holdoff_then_realarm():
    eps = np.concatenate((calm(), np.full(100, 1e3)))
    # Alarm at 104; hold-off 105..154; then five more clipped samples: 159.
    assert feed(RobustCusumDetector(holdoff=50), eps)[:2] == [104, 159]


def test_normalisation_by_phi_p_phi():
    # e = eps / sqrt(1 + phi' P phi) = 1e3 / sqrt(1 + 3): still clipped, same alarm.
    det = RobustCusumDetector()
    phi, P = np.ones(3), np.eye(3)
    fired = [
        k
        for k, e in enumerate(np.concatenate((calm(), np.full(10, 1e3))))
        if det.update(k, e * (2.0 if k >= 100 else 1.0), phi, P if k >= 100 else None)
    ]
    assert fired == [104]
    assert det.events[0].reason == "cusum+"


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"window": 2}, "window must be"),
        ({"clip": 0.0}, "clip must be"),
        ({"nu": 3.0}, "nu must be"),
        ({"h": -1.0}, "h must be"),
        ({"holdoff": -1}, "holdoff must be"),
        ({"warmup": 0}, "warmup must be"),
    ],
)
def test_bad_parameters_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RobustCusumDetector(**kwargs)


def test_bad_sample_named():
    det = RobustCusumDetector()
    with pytest.raises(ValueError, match="eps must be finite"):
        det.update(0, float("inf"), np.zeros(1), None)
    with pytest.raises(ValueError, match="phi' P phi"):
        det.update(0, 0.0, np.ones(1), -np.eye(1) * 2)


def test_size_test_sees_a_sign_alternating_change_the_mean_sums_miss():
    """Innovations 3x larger with alternating sign: only Page's size test fires."""
    rng = np.random.default_rng(3)
    z = rng.standard_normal(600)
    z[300:] = 3.0 * np.abs(z[300:]) * np.where(np.arange(300) % 2, 1.0, -1.0)
    plain = RobustCusumDetector()
    sized = RobustCusumDetector(size_h=8.0)
    fired_plain = [k for k, e in enumerate(z) if plain.update(k, e, np.zeros(1), None)]
    fired_sized = [k for k, e in enumerate(z) if sized.update(k, e, np.zeros(1), None)]
    assert not [k for k in fired_plain if k >= 300]
    assert fired_sized and 300 <= fired_sized[0] <= 315
    assert sized.events[0].reason == "cusum|z|"


def test_size_test_ignores_isolated_spikes_and_white_noise():
    """By hand: a spike adds at most clip - size_nu = 1.5 per sample, 4 samples < 8."""
    rng = np.random.default_rng(4)
    z = rng.standard_normal(20_000)
    z[1000::500] = 40.0
    z[1001::500] = -40.0
    z[1002::500] = 40.0
    z[1003::500] = -40.0
    fired = {}
    for size_h in (None, 8.0):
        det = RobustCusumDetector(size_h=size_h)
        fired[size_h] = [
            k for k, e in enumerate(z) if det.update(k, e, np.zeros(1), None)
        ]
    # The size test adds no alarm to the mean sums' own (white noise, ARL ~7e4).
    assert fired[8.0] == fired[None] and len(fired[None]) <= 4


def test_size_test_settings_are_checked():
    with pytest.raises(ValueError, match="size_h must be finite and > 0"):
        RobustCusumDetector(size_h=0.0)
    with pytest.raises(ValueError, match=r"size_nu must be in \[0, clip=3.0\)"):
        RobustCusumDetector(size_h=8.0, size_nu=3.0)
