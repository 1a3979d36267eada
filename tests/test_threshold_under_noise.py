"""The held loops' threshold (4.5) keeps ordinary sensor noise from alarming.

A kept false alarm on ordinary noise costs the held loops of the default their exact
initial model: the loop re-identifies from noisy data, and the next sensor spike
is no longer explained by the model (the detector withdraws an outlier's alarm only
under it). On the stationary EHA-v0 episode with sensor spikes below (50 um noise,
no change), the default raises no alarm; the same episode with the threshold set
back to 4 is the second method: a held loop alarms on an error of between 4 and 4.5
noise levels, an ordinary one, and the alarm is kept.
"""

from __future__ import annotations

import gymnasium as gym
from _supervisors import default_with_held_detector

import eha_gym  # noqa: F401  (registers the ids)
from baselines import SelfTuningController, rollout
from baselines.control.presets import preset
from baselines.control.supervision import DEFAULT_SUPERVISOR
from eha_gym.faults import SensorSpikes

SEED = 2156  # a seed of the spikes measurement's choosing range (2000-2199)


def _controller(env, threshold: float | None) -> SelfTuningController:
    sup = (
        DEFAULT_SUPERVISOR
        if threshold is None
        else default_with_held_detector(threshold=threshold)
    )
    return SelfTuningController(env=env, supervisor=sup)


def _episode(threshold: float | None):
    env = SensorSpikes(
        gym.make(
            "EHA-v0",
            measurement_noise_std=5e-5,
            change_time=None,
            duration=120.0,
            max_episode_steps=2400,
        )
    )
    ctrl = _controller(env, threshold)
    return ctrl, rollout(env, ctrl, seed=SEED)


def test_the_held_loops_threshold_is_4_5():
    assert preset("triggered")["detector"].threshold == 4.5
    assert preset("triggered_reid")["detector"].threshold == 4.5


def test_ordinary_noise_raises_no_alarm():
    ctrl, traj = _episode(None)
    assert not traj.terminated
    assert traj.reset_times == ()


def test_with_a_threshold_of_4_ordinary_noise_alarms():
    ctrl, traj = _episode(4.0)
    assert traj.reset_times  # a kept alarm acted on the loop
    first = ctrl.candidates[0].reset_events[0]
    assert first.reason == "|z| > 4"
    assert 4.0 < first.statistic <= 4.5  # an error the default's threshold passes
