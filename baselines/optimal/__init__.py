"""Clairvoyant optimum and oracle MPC for the EHA tracking cost.

- :mod:`baselines.optimal.qp`: :func:`solve_tracking_qp`, the box-constrained tracking
  QP over a horizon, solved and replayed through the env's own plant function;
- :mod:`baselines.optimal.bound`: :func:`clairvoyant_optimum`, that QP over a whole
  episode of an env (the lowest possible cost);
- :mod:`baselines.optimal.mpc`: :class:`OracleMPCController`, the QP over a receding
  horizon with the reference known only as far as the observation's preview.

The cost is the env's (:func:`eha_gym.core.task.stage_cost`), weights included.
"""

from baselines.optimal.bound import clairvoyant_optimum
from baselines.optimal.condensed import DENSE_MAX_HORIZON
from baselines.optimal.mpc import OracleMPCController
from baselines.optimal.qp import TrackingQPSolution, solve_tracking_qp

__all__ = [
    "DENSE_MAX_HORIZON",
    "OracleMPCController",
    "TrackingQPSolution",
    "clairvoyant_optimum",
    "solve_tracking_qp",
]
