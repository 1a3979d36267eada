"""Controllers, estimators and evaluation tools for the eha-gym environments.

Nothing here imports torch: :mod:`baselines.rl` (stable-baselines3 agents) is imported
on its own.
"""

from baselines.control.fixed import FixedPolePlacementController, OracleController
from baselines.control.self_tuning import SelfTuningController
from baselines.design.pole_placement import (
    NotCoprimeError,
    PolePlacementDesign,
    design_pole_placement,
    feedforward_gain,
    solve_diophantine,
)
from baselines.estimation.batched_rls import BatchedRecursiveLeastSquares
from baselines.estimation.change_detection import (
    CusumDetector,
    InnovationDetector,
    NoReset,
)
from baselines.estimation.rls import RecursiveLeastSquares
from baselines.evaluation import Trajectory, metrics, rollout

__all__ = [
    "CusumDetector",
    "InnovationDetector",
    "NoReset",
    "FixedPolePlacementController",
    "OracleController",
    "SelfTuningController",
    "Trajectory",
    "metrics",
    "rollout",
    "NotCoprimeError",
    "PolePlacementDesign",
    "design_pole_placement",
    "feedforward_gain",
    "solve_diophantine",
    "BatchedRecursiveLeastSquares",
    "RecursiveLeastSquares",
]
