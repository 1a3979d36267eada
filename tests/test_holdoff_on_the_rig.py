"""The held loops' hold-off outlasts the reference's step period (the rig's load mass).

With a hold-off of 50 samples, the reference's period (a step every 2.5 s), the
held loops of the default alarm at every step after the rig's load doubles: each
alarm resets the estimate before it has learned from a step. The default's 60
samples let it learn from one. The same episodes with the hold-off set back to 50
are the second method.
"""

from __future__ import annotations

import numpy as np
import pytest
from _supervisors import default_with_held_detector

from baselines import SelfTuningController, rollout
from baselines.benchmark.stress import design_model, draw_episode, make_env
from baselines.control.presets import preset
from baselines.control.supervision import DEFAULT_SUPERVISOR


def _run(seed: int, holdoff: int | None) -> tuple[float, int]:
    """Post-change cost and the held loop's resets after the change."""
    ep = draw_episode("rig_load_mass", seed)
    sup = (
        DEFAULT_SUPERVISOR
        if holdoff is None
        else default_with_held_detector(holdoff=holdoff)
    )
    ctrl = SelfTuningController(design_model(ep), supervisor=sup)
    traj = rollout(make_env(ep), ctrl, seed=seed)
    tc = traj.change_times[0]
    cost = np.asarray(traj.step_cost)
    after = np.asarray(traj.time)[: len(cost)] >= tc - 1e-9
    resets = [e for e in ctrl.candidates[0].reset_events if e.time >= tc]
    return float(cost[after].sum()), len(resets)


def test_the_default_holdoff_outlasts_the_reference_period():
    assert preset("triggered")["detector"].holdoff == 60  # 3 s > the 2.5 s steps


@pytest.mark.parametrize("seed", [0, 3])
def test_fewer_resets_and_a_lower_cost_after_the_load_doubles(seed):
    cost, resets = _run(seed, None)
    cost_50, resets_50 = _run(seed, 50)
    assert resets < resets_50
    assert cost < cost_50
