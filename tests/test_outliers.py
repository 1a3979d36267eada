"""The single-sample outlier gate of SelfTuningController (``outlier_gate``).

Reference values by hand (the robust threshold, the prediction that replaces a
spike), and a closed loop compared with the same loop without the spike.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import eha_gym  # noqa: F401
from baselines import SelfTuningController, rollout
from baselines.control.parts import Guards
from baselines.control.presets import preset
from baselines.control.self_tuning import BatchedSelfTuningController
from baselines.estimation.outliers import OutlierFilter, OutlierGate
from eha_gym.faults import SensorSpikes

#: A third-order model in scaled units (y / 0.01 m, u / 1 V): a1..a3, b1..b3.
THETA = [-1.5, 0.7, -0.1, 0.2, 0.1, 0.05]


def _outputs(n: int, rng: np.random.Generator) -> tuple[list[float], list[float]]:
    """``n`` samples of the ARX THETA (noise-free), y in m, u in V."""
    u = rng.uniform(-1.0, 1.0, n).tolist()
    ys = [0.0] * n
    for k in range(3, n):
        ys[k] = 0.01 * (
            -THETA[0] * ys[k - 1] / 0.01
            - THETA[1] * ys[k - 2] / 0.01
            - THETA[2] * ys[k - 3] / 0.01
            + THETA[3] * u[k - 1]
            + THETA[4] * u[k - 2]
            + THETA[5] * u[k - 3]
        )
    return ys, u


def _feed(filt: OutlierFilter, ys: list[float], u: list[float], readings: list[float]):
    """Call validate as the controller does: histories of the readings, newest first."""
    used = []
    for k in range(3, len(ys)):
        y_hist = [readings[k - i] for i in range(4)]
        u_hist = [u[k - 1 - i] for i in range(4)]
        out, replaced = filt.validate(k - 3, y_hist, u_hist, THETA, 0.01, 1.0)
        used.append((k, out[0], replaced))
    return used


def test_threshold_by_hand():
    """Errors 1, 2, ..., 5: median 3; threshold = 8 * 1.4826... * 3, floor 0.2."""
    filt = OutlierFilter(OutlierGate(threshold=8.0, floor=0.2, window=5, min_samples=5))
    assert filt.threshold() == 0.2  # fewer than min_samples errors: the floor
    filt._errors.extend([5.0, 1.0, 4.0, 2.0, 3.0])
    assert filt.threshold() == pytest.approx(8.0 * 1.482602218505602 * 3.0, rel=1e-15)
    filt._errors.clear()
    filt._errors.extend([1e-4] * 5)
    assert filt.threshold() == 0.2  # the floor
    filt = OutlierFilter(OutlierGate(window=4, min_samples=4))
    filt._errors.extend([1.0, 4.0, 2.0, 3.0])  # even count: mean of the middle two
    assert filt.threshold() == pytest.approx(8.0 * 1.482602218505602 * 2.5)


def test_a_spike_is_replaced_by_the_prediction_and_kept_out_of_the_regressors():
    ys, u = _outputs(60, np.random.default_rng(0))
    readings = list(ys)
    readings[40] += 0.01  # +10 mm at sample 40
    filt = OutlierFilter(OutlierGate())
    used = _feed(filt, ys, u, readings)
    for k, y_used, replaced in used:
        # Noise-free data of the model itself: the prediction is the true output,
        # so every used value is the clean one (to rounding), the spike included.
        assert y_used == pytest.approx(ys[k], abs=1e-15), k
        assert replaced == (k == 40), k
    assert filt.replaced == [40 - 3] and filt.restored == []


def test_a_spike_before_the_scale_is_learned_is_replaced():
    """+10 mm at the gate's third sample: fewer than min_samples errors, the floor
    (0.2, 2 mm) is the bound, and the noise-free prediction replaces the spike."""
    ys, u = _outputs(30, np.random.default_rng(2))
    readings = list(ys)
    readings[5] += 0.01
    filt = OutlierFilter(OutlierGate())
    used = _feed(filt, ys, u, readings)
    assert filt.replaced == [5 - 3]
    assert all(y_used == pytest.approx(ys[k], abs=1e-15) for k, y_used, _ in used)


def test_a_persistent_error_is_put_back_and_pauses_the_gate():
    """A step of +5 mm in the plant's output from sample 40 on (not a spike)."""
    ys, u = _outputs(80, np.random.default_rng(1))
    readings = [y + (0.005 if k >= 40 else 0.0) for k, y in enumerate(ys)]
    gate = OutlierGate(window=25)
    filt = OutlierFilter(gate)
    used = _feed(filt, ys, u, readings)
    # Sample 40 is replaced first; at 41 the reading explains y(41) better than
    # the prediction did: 40 goes back, and the gate is off for 25 samples.
    assert filt.restored == [40 - 3]
    assert filt.replaced == []
    assert filt._past is not None
    late = {k: y_used for k, y_used, _ in used}
    for k in range(41, 41 + gate.window):
        assert late[k] == readings[k], k


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"threshold": 0.0}, "threshold must be a finite number > 0, got 0.0"),
        ({"floor": -1.0}, "floor must be a finite number >= 0, got -1.0"),
        ({"window": 2}, "window must be an integer >= 3, got 2"),
        ({"max_run": 0}, "max_run must be an integer >= 1, got 0"),
        ({"min_samples": 30}, r"min_samples must be <= window \(15\), got 30"),
    ],
)
def test_bad_settings_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        OutlierGate(**kwargs)


def test_controller_refuses_a_wrong_type():
    with pytest.raises(
        ValueError, match="outlier_gate must be one of OutlierGate, None; got 3"
    ):
        Guards(outlier_gate=3)


def test_batched_gate_replaces_the_single_gates_samples():
    """spikes batched on spiky noisy episodes: each row's commands and replaced
    samples equal the single controller's, a row reset mid-run included."""
    from baselines.benchmark.reliability import _spiky_env

    envs = [_spiky_env(None) for _ in range(3)]
    singles = [SelfTuningController.preset("spikes", env=e) for e in envs]
    batch = BatchedSelfTuningController(3, env=envs[0], **preset("spikes"))
    obs = [e.reset(seed=s)[0] for e, s in zip(envs, (7, 8, 9), strict=True)]
    start = np.ones(3, dtype=bool)
    for k in range(700):
        if k == 400:  # a new episode in row 1 only
            obs[1], start[1] = envs[1].reset(seed=10)[0], True
        got, _ = batch.predict(np.array(obs), episode_start=start)
        for i, (e, c) in enumerate(zip(envs, singles, strict=True)):
            a, _ = c.predict(obs[i], episode_start=np.array([start[i]]))
            assert a[0] == got[i, 0], (k, i)
            obs[i] = e.step(a)[0]
        start[:] = False
    assert batch._gate.replaced == [c.replaced_samples for c in singles]
    assert all(len(c.replaced_samples) >= 2 for c in singles)


def _spike_run(gated: bool, times: tuple[float, ...]) -> tuple[np.ndarray, list[int]]:
    env = SensorSpikes(gym.make("EHA-v0"), probability=0.0, times=times)
    guards = Guards(outlier_gate=OutlierGate() if gated else None)
    ctl = SelfTuningController.preset("spikes", env=env, guards=guards)
    traj = rollout(env, ctl, seed=0)
    return np.asarray(traj.position), ctl.replaced_samples


def test_closed_loop_with_a_spike_is_the_loop_without_it():
    """Noise-free EHA-v0, one +10 mm spike at 10 s, before the change.

    The initial model is the plant, so the prediction that replaces the spike is
    the clean reading to rounding: up to the change the gated loop's positions
    equal those of the loop without the spike. After it they differ by the one
    update the gated estimator skipped (its covariance), below 1 um. Without the
    gate the spike moves them by millimetres.
    """
    clean, none = _spike_run(True, ())
    spiked, replaced = _spike_run(True, (10.0,))
    assert none == [] and replaced == [200]
    np.testing.assert_allclose(spiked[:501], clean[:501], rtol=0, atol=1e-12)
    np.testing.assert_allclose(spiked, clean, rtol=0, atol=1e-6)
    ungated, _ = _spike_run(False, (10.0,))
    assert np.max(np.abs(ungated[:501] - clean[:501])) > 1e-3


def test_off_by_default_and_on_in_spikes():
    ctl = SelfTuningController()
    assert ctl.outlier_gate is None and ctl.replaced_samples == []
    assert SelfTuningController.preset("robust").outlier_gate is None
    assert SelfTuningController.preset("rig").outlier_gate is None
    assert SelfTuningController.preset("spikes").outlier_gate == OutlierGate()
    ungated = SelfTuningController.preset("spikes", guards=Guards())
    assert ungated.outlier_gate is None


def test_spike_figures_rows_name_every_preset():
    from baselines.benchmark.reliability import SPIKE_PRESETS, spike_figures

    rows = spike_figures(seeds=1, stationary_duration=5.0)
    assert [r["controller"] for r in rows] == list(SPIKE_PRESETS)
    assert "self_tuning_spikes_ungated" in SPIKE_PRESETS
    for r in rows:
        assert r["seeds"] == "0-0" and r["exposure h"] == pytest.approx(5.0 / 3600)
