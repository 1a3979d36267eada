"""Safe adaptation in the self-tuning controller (issue 13).

The projection, the design check, the excitation gate, the robust detector option,
the batched controller's refusals and the model a controller takes from its env.
Expected values come from independent computations (numpy roots of the closed loop,
the design of :func:`design_pole_placement` on a hand-projected model, the applied
commands read from the observation), never from the code under test.
"""

from __future__ import annotations

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest

import eha_gym  # noqa: F401
from baselines.control.estimators import make_detector
from baselines.control.fixed import FixedPolePlacementController
from baselines.control.policy import env_model
from baselines.control.self_tuning import (
    BatchedSelfTuningController,
    SelfTuningController,
)
from baselines.control.supervision import SafeAdaptation
from baselines.design.admissible import AdmissibleSet
from baselines.design.pole_placement import design_pole_placement
from baselines.estimation.robust_detection import RobustCusumDetector
from eha_gym import ARXModel, paper_models
from eha_gym.env import ObservationLayout

H, H2 = paper_models()


def _scaled(ctrl: SelfTuningController, theta: np.ndarray) -> list[float]:
    out = np.array(theta, dtype=float)
    out[3:] *= ctrl.b_factor
    return out.tolist()


def test_make_detector_offers_the_robust_cusum():
    det = make_detector("robust-cusum", dt=0.1, h=7.0)
    assert isinstance(det, RobustCusumDetector)
    assert det.dt == 0.1 and det.h == 7.0
    with pytest.raises(ValueError, match="unknown detector 'robust'"):
        make_detector("robust")


def test_projection_is_written_back_and_designed_on():
    """B(1) outside [2, 3] x B_H(1): projected onto 2 B_H(1), the law is its design."""
    b1 = float(np.sum(H.B))
    ctrl = SelfTuningController(admissible=AdmissibleSet(b1_range=(2 * b1, 3 * b1)))
    env = gym.make("EHA-v0")
    obs, _ = env.reset(seed=0)
    for _ in range(3):  # k = 0 does not update; k = 1, 2 do
        obs, *_ = env.step(ctrl.predict(obs)[0])
    th = ctrl.theta
    assert np.sum(th[3:]) == pytest.approx(2 * b1, rel=1e-12)
    assert ctrl.safety.n_projected >= 1
    # The law in use is the design of the projected estimate (an independent design).
    d = design_pole_placement(np.r_[1.0, th[:3]], np.r_[0.0, th[3:]], ctrl.T)
    F, G, Kf = ctrl.law
    np.testing.assert_allclose(F, d.F, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(G, d.G, rtol=1e-9, atol=1e-12)


def test_admissible_true_is_the_set_around_the_initial_model():
    m = ARXModel(A=H.A, B=-2.0 * np.asarray(H.B), dt=H.dt, name="m")
    ctrl = SelfTuningController(m, admissible=True)
    adm = ctrl.safety.admissible
    b1 = -2.0 * float(np.sum(H.B))
    assert adm is not None
    assert adm.b1_range == pytest.approx((10 * b1, 0.1 * b1))
    with pytest.raises(ValueError, match="admissible must be"):
        SelfTuningController(admissible="yes")


def _closed_loop_radius(A, B, F, G) -> float:
    char = np.polyadd(np.convolve(A, F), np.convolve(B, G))
    return float(np.max(np.abs(np.roots(char))))


def test_design_check_rejects_a_design_that_destabilises_the_last_model():
    """B's sign flipped: its design makes the loop on H unstable (numpy's roots)."""
    flipped = np.r_[H.theta[:3], -H.theta[3:]]
    d = design_pole_placement(np.r_[1.0, flipped[:3]], np.r_[0.0, flipped[3:]])
    assert _closed_loop_radius(H.A, H.B, d.F, d.G) > 1.0  # the premise
    ctrl = SelfTuningController(design_check=0.98)
    law0 = ctrl.law
    ctrl.rls.set_theta(_scaled(ctrl, flipped))
    ctrl._redesign()
    assert ctrl.law == law0  # the last good design kept
    assert ctrl.design_events and "design check" in ctrl.design_events[-1].reason
    assert ctrl.safety.n_rejected == 1
    # H' is accepted from H: its design keeps H's loop inside 0.98 (premise checked).
    d2 = design_pole_placement(H2.A, H2.B)
    r2 = _closed_loop_radius(H.A, H.B, d2.F, d2.G)
    safety = SafeAdaptation(None, 0.98, 1e8, H)
    assert (safety.check(list(H2.theta), d2.F, d2.G) is None) == (r2 < 0.98)


def test_safe_adaptation_rejects_bad_settings():
    with pytest.raises(ValueError, match="design_check must be in"):
        SelfTuningController(design_check=1.5)
    with pytest.raises(ValueError, match="excitation_gate must be"):
        SelfTuningController(excitation_gate=-1.0)


def test_excitation_gate_freezes_the_estimate_exactly_when_u_is_still():
    gate = 0.05
    ctrl = SelfTuningController(excitation_gate=gate)
    env = gym.make("EHA-v0", measurement_noise_std=5e-5)
    obs, _ = env.reset(seed=1)
    act = ctrl.layout.action
    frozen = moved = 0
    for k in range(400):
        before = ctrl.theta
        u = obs[act] * ctrl.u_max  # u(k-1) .. u(k-4), read from the observation
        excited = np.max(np.abs(np.diff(u[:4]))) >= gate
        obs, *_ = env.step(ctrl.predict(obs)[0])
        if k > 0 and not excited:
            np.testing.assert_array_equal(ctrl.theta, before)
            frozen += 1
        elif k > 0 and not np.array_equal(ctrl.theta, before):
            moved += 1
    assert frozen > 50 and moved > 50  # both regimes were exercised


def test_robust_detector_in_the_loop_ignores_spikes_and_finds_the_change():
    from eha_gym.faults import SensorSpikes

    env = SensorSpikes(gym.make("EHA-v0", measurement_noise_std=5e-5))
    ctrl = SelfTuningController(
        detector="robust-cusum", rls_kwargs={"error_clip": 0.015}
    )
    obs, _ = env.reset(seed=3)
    for _ in range(540):  # the change at 25 s is sample 500
        obs, _, term, trunc, _ = env.step(ctrl.predict(obs)[0])
        if term or trunc:
            break
    times = [e.time for e in ctrl.reset_events]
    assert times and all(t >= 25.0 for t in times)  # no false alarm before 25 s
    assert times[0] < 26.0  # found within a second


def test_batched_refuses_the_single_only_options_by_name():
    for name, value in (
        ("admissible", True),
        ("design_check", 0.98),
        ("excitation_gate", 0.05),
    ):
        with pytest.raises(ValueError, match=f"does not support {name}="):
            BatchedSelfTuningController(4, **{name: value})
    # robust-cusum runs batched (tests/test_batched.py); plain cusum does not.
    with pytest.raises(ValueError, match="got 'cusum'"):
        BatchedSelfTuningController(4, detector="cusum")
    # The SB3 batch path of a single controller with such an option says so too.
    single = SelfTuningController(design_check=0.98)
    obs = np.zeros((2, single.layout.size))
    with pytest.raises(ValueError, match="design_check"):
        single.predict(obs)


def test_controllers_take_their_model_from_a_physical_env(monkeypatch):
    import sys

    from baselines.control import policy

    fake = ARXModel(A=[1.0, -0.9], B=[0.0, 0.01], dt=0.05, name="fake")
    calls = []

    def identify(env_id, *, seed, **kwargs):
        calls.append((env_id, seed, kwargs))
        return fake

    # A stand-in module: the real one imports scipy.signal (seconds).
    module = SimpleNamespace(identify_offline_model=identify)
    monkeypatch.setitem(sys.modules, "baselines.identification", module)
    monkeypatch.setattr(policy, "_ENV_MODELS", {})
    # A stand-in for gym.make("EHA-Physical-v1", measurement_noise_std=1e-5), whose
    # construction takes seconds: what env_model and the controllers read of it.
    env = SimpleNamespace(
        observation_layout=ObservationLayout(4, 0),
        u_max=10.0,
        plant="physical",
        spec=SimpleNamespace(
            id="EHA-Physical-v1", kwargs={"measurement_noise_std": 1e-5}
        ),
    )
    assert env_model(env) is fake
    assert FixedPolePlacementController(env=env).model is fake
    assert len(calls) == 1  # cached per (id, kwargs)
    env_id, seed, kwargs = calls[0]
    assert env_id == "EHA-Physical-v1" and seed == 0
    assert kwargs["measurement_noise_std"] == 1e-5
    # The ARX envs keep the paper's H.
    for arx_id in ("EHA-v0", "EHA-Random-v0"):
        np.testing.assert_array_equal(env_model(gym.make(arx_id)).theta, H.theta)


@pytest.mark.slow
def test_physical_env_model_is_the_benchmarks_design_model():
    """env= on EHA-Physical-v1 starts where the benchmark's physical_v1 rows start."""
    from baselines.benchmark.jobs import offline_model

    env = gym.make("EHA-Physical-v1")
    ctrl = SelfTuningController(env=env)
    theta = offline_model("physical_v1").theta
    np.testing.assert_array_equal(ctrl.model.theta, theta)
    assert not np.allclose(ctrl.model.theta, H.theta, rtol=0.1)


def test_els_estimator_is_extended_least_squares_on_the_loops_data():
    """estimator="els": the estimate of an ExtendedLeastSquares fed the same data."""
    from baselines.estimation.els import ExtendedLeastSquares

    ctrl = SelfTuningController(estimator="els", detector="none")
    env = gym.make("EHA-v0", measurement_noise_std=5e-5)
    obs, _ = env.reset(seed=2)
    ys, bf = ctrl.y_scale, ctrl.b_factor
    th0 = np.r_[H.theta[:3], H.theta[3:] * bf, 0.0, 0.0, 0.0]
    ref = ExtendedLeastSquares(3, 3, 3, th0, 10.0, 0.99, c_radius=0.9995)
    pos, act = ctrl.layout.position, ctrl.layout.action
    guarded = 0
    for k in range(300):
        y = obs[pos] * ctrl.layout.position_scale
        u = obs[act] * ctrl.u_max
        if k > 0:
            ref.update(np.r_[-y[1:4] / ys, u[:3]], y[0] / ys)
            tr = np.trace(ref.covariance)
            if tr > 90.0:  # the documented "trace" guard: 9 x the initial 10
                ref.covariance *= 90.0 / tr
                guarded += 1
        obs, *_ = env.step(ctrl.predict(obs)[0])
    expected = np.r_[ref.theta[:3], ref.theta[3:6] / bf]
    np.testing.assert_allclose(ctrl.theta, expected, rtol=0, atol=1e-12)
    assert not np.allclose(ctrl.theta, H.theta, atol=1e-6)  # it did move
    assert guarded > 0  # and the guard acted
    with pytest.raises(ValueError, match="estimator must be"):
        SelfTuningController(estimator="iv")
    with pytest.raises(ValueError, match="does not support estimator="):
        BatchedSelfTuningController(2, estimator="els")
