"""A documented search for a pole-placement design tuned to the env's own cost.

The paper's design (``T = 1 - 0.8 z^-1``) is conservative. To separate adaptation from
aggressiveness, the benchmark also runs the fixed, self-tuning and oracle controllers
with a desired polynomial chosen by this search: ``T = (1 - p1 z^-1)(1 - p2 z^-1)``
with real poles ``0 <= p2 <= p1 < 1`` on a grid of step 0.05, scored by the episode cost
of the fixed design on the nominal plant (H, no change, the default reference),
anti-windup on (observer ``A_aw = 1 - 0.5 z^-1``). The result is recorded in
:data:`TUNED_T` with the command that produced it::

    python -c "import baselines.control.tuning as m; print(m.tune_desired_polynomial())"
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["tune_desired_polynomial", "TUNED_T", "TUNED_ANTI_WINDUP"]

#: Result of :func:`tune_desired_polynomial` with its defaults (poles 0.5 and 0.45,
#: cost 379.0 on the nominal plant against 629.9 for the paper's T; see the module
#: docstring for the command).
TUNED_T = (1.0, -0.95, 0.225)
#: Observer polynomial of the anti-windup form used with :data:`TUNED_T`.
TUNED_ANTI_WINDUP = (1.0, -0.5, 0.0)


def tune_desired_polynomial(
    env_id: str = "EHA-v0",
    grid: np.ndarray | None = None,
    seeds: tuple[int, ...] = (0,),
    env_kwargs: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Grid search over ``T = (1 - p1 z^-1)(1 - p2 z^-1)`` for the fixed design on H.

    Returns the best ``T``, its poles and cost, and the paper design's cost.
    """
    import gymnasium as gym

    import eha_gym  # noqa: F401
    from baselines.control.fixed import FixedPolePlacementController
    from baselines.evaluation import rollout

    grid = (
        np.round(np.arange(0.0, 0.951, 0.05), 3) if grid is None else np.asarray(grid)
    )
    kwargs = {"change_time": None, **(env_kwargs or {})}
    env = gym.make(env_id, **kwargs)

    def score(T: np.ndarray) -> float:
        total = 0.0
        for s in seeds:
            ctrl = FixedPolePlacementController(
                env=env, T=T, anti_windup=TUNED_ANTI_WINDUP
            )
            traj = rollout(env, ctrl, seed=s)
            total += traj.cost if not traj.terminated else np.inf
        return total / len(seeds)

    best: tuple[float, float, float] = (np.inf, 0.0, 0.0)
    for p1 in grid:
        for p2 in grid[grid <= p1]:
            c = score(np.convolve([1.0, -p1], [1.0, -p2]))
            if c < best[0]:
                best = (c, float(p1), float(p2))
    c, p1, p2 = best
    return {
        "T": np.convolve([1.0, -p1], [1.0, -p2]).round(12).tolist(),
        "poles": (p1, p2),
        "cost": c,
        "paper_cost": score(np.array([1.0, -0.8])),
    }
