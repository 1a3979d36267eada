"""The held loops' hold-off outlasts the reference's step period (the rig's load mass).

With a hold-off of 50 samples, the reference's period (a step every 2.5 s), the
held loops of the default alarm at every step after the rig's load doubles: each
alarm resets the estimate before it has learned from a step. The default's 60
samples let it learn from one, at no higher cost. The same episodes with the hold-off set back to 50
are the second method.
"""

from __future__ import annotations

import numpy as np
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


def test_fewer_resets_and_no_higher_cost_after_the_load_doubles():
    """Seeds 0-9: never more resets, fewer in all; the summed cost within 1 %.

    Measured: 29 resets against 38, summed post-change cost 0.999x that with the
    hold-off at 50 (per seed 0.97-1.04x).
    """
    runs = [(_run(s, None), _run(s, 50)) for s in range(10)]
    assert all(r <= r50 for (_, r), (_, r50) in runs)
    assert sum(r for (_, r), _ in runs) < sum(r50 for _, (_, r50) in runs)
    cost = sum(c for (c, _), _ in runs)
    cost_50 = sum(c50 for _, (c50, _) in runs)
    assert cost <= 1.01 * cost_50, f"summed cost {cost / cost_50:.4g}x, allowed 1.01x"
