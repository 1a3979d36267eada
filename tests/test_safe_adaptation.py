"""Options of the self-tuning loop (issue 13).

The robust detector option, the batched controller's refusals and the model a
controller takes from its env.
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
from baselines.control.fixed import FixedPolePlacementController
from baselines.control.parts import RLS, Cusum, RobustCusum
from baselines.control.policy import env_model
from baselines.control.self_tuning import (
    BatchedSelfTuningController,
    SelfTuningController,
)
from baselines.estimation.robust_detection import RobustCusumDetector
from eha_gym import ARXModel, paper_models
from eha_gym.env import ObservationLayout

H, H2 = paper_models()


def _scaled(ctrl: SelfTuningController, theta: np.ndarray) -> list[float]:
    out = np.array(theta, dtype=float)
    out[3:] *= ctrl.b_factor
    return out.tolist()


def test_the_robust_cusum_part_builds_its_detector():
    det = RobustCusum(h=7.0).build(0.1)
    assert isinstance(det, RobustCusumDetector)
    assert det.dt == 0.1 and det.h == 7.0 and det.sigma_floor == 2e-3
    assert RobustCusum().build(0.1) is not RobustCusum().build(0.1)
    with pytest.raises(ValueError, match="h must be"):
        RobustCusum(h=-1.0)


def _closed_loop_radius(A, B, F, G) -> float:
    char = np.polyadd(np.convolve(A, F), np.convolve(B, G))
    return float(np.max(np.abs(np.roots(char))))


def test_robust_detector_in_the_loop_ignores_spikes_and_finds_the_change():
    from eha_gym.faults import SensorSpikes

    env = SensorSpikes(gym.make("EHA-v0", measurement_noise_std=5e-5))
    ctrl = SelfTuningController(estimator=RLS(error_clip=0.015), detector=RobustCusum())
    obs, _ = env.reset(seed=3)
    for _ in range(540):  # the change at 25 s is sample 500
        obs, _, term, trunc, _ = env.step(ctrl.predict(obs)[0])
        if term or trunc:
            break
    times = [e.time for e in ctrl.reset_events]
    assert times and all(t >= 25.0 for t in times)  # no false alarm before 25 s
    assert times[0] < 26.0  # found within a second


def test_batched_refuses_plain_cusum_by_name():
    # multiple_models and the outlier gate run batched
    # (tests/test_batched_supervisor.py, tests/test_outliers.py); robust-cusum too
    # (tests/test_batched.py); plain cusum does not.
    with pytest.raises(ValueError, match=r"got detector=Cusum\("):
        BatchedSelfTuningController(4, detector=Cusum())
    # The SB3 batch path of a single controller with such an option says so too.
    single = SelfTuningController(detector=Cusum())
    obs = np.zeros((2, single.layout.size))
    with pytest.raises(ValueError, match="detector=Cusum"):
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
