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
