"""Re-identification from a buffer (baselines.estimation.reidentify, ``reidentify``).

The reference values are weighted, regularised least squares solved by
``numpy.linalg.lstsq`` on the stacked system, not by the recursion under test.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from baselines.benchmark.stress import draw_episode, make_env
from baselines.control.parts import RLS, Cusum, Innovation, RobustCusum
from baselines.control.presets import PRESETS
from baselines.control.self_tuning import (
    BatchedSelfTuningController,
    SelfTuningController,
)
from baselines.estimation.change_detection import CusumDetector, InnovationDetector
from baselines.estimation.reidentify import SampleBuffer, replay6
from baselines.estimation.rls6 import UPPER6
from baselines.estimation.robust_detection import RobustCusumDetector
from baselines.evaluation import rollout


def _lstsq(theta0, c, lam, phis, ys):
    """argmin sum lam^(n-1-j) (y_j - phi_j' th)^2 + lam^n |th - theta0|^2 / c."""
    n = len(ys)
    w = np.sqrt(lam ** (n - 1 - np.arange(n)))
    prior = np.sqrt(lam**n / c)
    A = np.vstack([np.asarray(phis) * w[:, None], prior * np.eye(6)])
    b = np.r_[np.asarray(ys) * w, prior * np.asarray(theta0)]
    theta = np.linalg.lstsq(A, b, rcond=None)[0]
    info = lam**n / c * np.eye(6) + (np.asarray(phis) * w[:, None] ** 2).T @ phis
    return theta, np.linalg.inv(info)


@pytest.mark.parametrize("n", [1, 3, 6, 25])
def test_replay_is_regularised_least_squares(n):
    rng = np.random.default_rng(n)
    phis = rng.standard_normal((n, 6)) * [3.0, 3.0, 3.0, 1.0, 1.0, 1.0]
    ys = rng.standard_normal(n)
    theta0 = rng.standard_normal(6)
    th, P = replay6(
        list(theta0), 100.0, 0.99, [(list(p), y) for p, y in zip(phis, ys, strict=True)]
    )
    ref_th, ref_P = _lstsq(theta0, 100.0, 0.99, phis, ys)
    np.testing.assert_allclose(th, ref_th, rtol=0, atol=1e-9)
    np.testing.assert_allclose(P, [ref_P[i, j] for i, j in UPPER6], rtol=0, atol=1e-9)


def test_six_excited_samples_give_the_plant():
    # Noise-free data of a plant far from the prior: with a large prior covariance
    # six well-excited samples pin the plant (the prior's pull is lam^6 / c).
    rng = np.random.default_rng(1)
    true = np.array([-1.7, 0.9, -0.1, 0.6, -0.8, 0.3])
    phis = rng.standard_normal((6, 6))
    samples = [(list(p), float(p @ true)) for p in phis]
    th, _ = replay6([0.0] * 6, 1e8, 0.99, samples)
    np.testing.assert_allclose(th, true, atol=1e-5)


def test_buffer_keeps_the_last_samples():
    buf = SampleBuffer(3)
    for k in range(5):
        buf.append(k, [float(k)] * 6, 10.0 * k, [float(-k)] * 6)
    assert len(buf) == 3
    theta, samples = buf.since(3)
    assert theta == [-3.0] * 6
    assert [y for _, y in samples] == [30.0, 40.0]
    theta, samples = buf.since(0)  # the oldest kept is 2
    assert theta == [-2.0] * 6 and len(samples) == 3
    with pytest.raises(ValueError, match="k0=5"):
        buf.since(5)
    with pytest.raises(ValueError, match="length must be an integer >= 1, got 0"):
        SampleBuffer(0)


def _feed(det, z):
    """The first alarm's sample."""
    return next(
        k for k, e in enumerate(z) if det.update(k, float(e), np.zeros(1), None)
    )


def test_onsets_of_the_detectors():
    z = np.zeros(200)
    z[100:] = 3.5  # a mean shift from sample 100: |z| < 4, so the 3-of-10 rule
    det = InnovationDetector(sigma=1.0)
    assert _feed(det, z) == 102 and det.onset == 100
    det = InnovationDetector(sigma=1.0)
    z2 = z.copy()
    z2[100] = 9.0  # the threshold: the alarm's own sample
    assert _feed(det, z2) == 100 and det.onset == 100
    # The CUSUMs: from sample 100 the sum grows by 3.5 - 0.5 = 3 a sample, so it
    # crosses h = 10 at 103; its last zero was at 99.
    det = CusumDetector(sigma=1.0)
    assert _feed(det, z) == 103 and det.onset == 100
    det = CusumDetector(sigma=1.0)
    assert _feed(det, -z) == 103 and det.onset == 100
    # The robust one clips z at 3: 2.5 a sample, above 10 at 104.
    det = RobustCusumDetector(sigma_floor=1.0)
    assert _feed(det, z) == 104 and det.onset == 100


def _run(family, seed, **kwargs):
    """An episode of the stress suite under ``mm_reid``: the controller, (phi, y)."""
    ep = draw_episode(family, seed)
    env = make_env(ep)
    ctrl = SelfTuningController.preset("mm_reid", env=env, **kwargs)
    tr = rollout(env, ctrl, seed=seed)
    y = np.r_[0.0, 0.0, 0.0, tr.measured_position] / ctrl.y_scale
    u = np.r_[0.0, 0.0, 0.0, tr.voltage] / ctrl.u_scale
    phis = {k: [-y[k + 2], -y[k + 1], -y[k], u[k + 2], u[k + 1], u[k]] for k in
            range(1, tr.voltage.size)}  # fmt: skip
    return ctrl, phis, y[3:]


@pytest.mark.parametrize("detector", [Innovation(), Cusum()])
def test_controller_restarts_on_the_buffered_samples(detector):
    ctrl, phis, ys = _run("gain_b", 3, detector=detector)
    k = ctrl.reset_events[0].k
    k0 = ctrl.detector.onset if len(ctrl.reset_events) == 1 else None
    assert k0 is not None and 500 <= k0 <= k
    bf = ctrl.b_factor
    scale = np.array([1, 1, 1, bf, bf, bf])
    before = np.array(ctrl.history.theta[k0 - 1]) * scale
    ks = range(k0, k + 1)
    ref, _ = _lstsq(
        before, ctrl.reset_covariance, 0.99, [phis[j] for j in ks], [ys[j] for j in ks]
    )
    after = np.array(ctrl.history.theta[k]) * scale
    np.testing.assert_allclose(after, ref, rtol=0, atol=1e-9)


def test_reidentify_off_leaves_the_loop_alone():
    ep = draw_episode("gain_b", 3)
    reid = PRESETS["mm_reid"]["estimator"]
    runs = [
        rollout(env, SelfTuningController.preset(name, env=env, **kw), seed=3)
        for name, kw in [
            ("mm", {"estimator": replace(reid, reidentify=None)}),
            ("mm_reid", {"estimator": replace(reid, reidentify=None)}),
            ("mm_reid", {}),
        ]
        for env in [make_env(ep)]
    ]
    assert np.array_equal(runs[0].voltage, runs[1].voltage)
    assert not np.array_equal(runs[0].voltage, runs[2].voltage)


def test_reidentify_is_checked():
    with pytest.raises(ValueError, match="reidentify must be an integer >= 1 or None"):
        RLS(reidentify=0)


def test_batched_re_identifies_with_the_innovation_detector_only():
    parts = PRESETS["mm_reid"] | {"detector": RobustCusum()}
    with pytest.raises(ValueError, match=r"reidentify=30\) with the detector Innovat"):
        BatchedSelfTuningController(2, **parts, supervisor=None)
