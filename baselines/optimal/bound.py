"""The clairvoyant bound: the lowest possible cost of one episode of an eha_gym env.

The env's plant schedule, reference, reward weights and initial state define the QP
of :func:`baselines.optimal.qp.solve_tracking_qp` over the whole episode.
"""

from __future__ import annotations

import copy
from dataclasses import asdict
from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines.optimal.qp import TrackingQPSolution, solve_tracking_qp
from eha_gym.core.config import as_reward_weights

__all__ = ["clairvoyant_optimum", "env_polynomials"]


def env_polynomials(env: Any) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``env.plant_polynomials()`` as float64 arrays (ValueError: no ARX plant)."""
    try:
        A, B = env.plant_polynomials()
    except NotImplementedError as e:
        raise ValueError(
            f"the clairvoyant optimum needs an ARX plant, but {type(env).__name__}'s "
            f"plant_polynomials() raised NotImplementedError: {e}"
        ) from e
    except AttributeError as e:
        raise ValueError(
            f"{type(env).__name__} has no plant_polynomials(): the clairvoyant "
            "optimum needs an eha_gym env with an ARX plant"
        ) from e
    return np.asarray(A, dtype=np.float64), np.asarray(B, dtype=np.float64)


def clairvoyant_optimum(
    env: Any,
    *,
    seed: int | None = None,
    options: dict[str, Any] | None = None,
) -> TrackingQPSolution:
    """Lowest possible cost of one episode of an eha_gym env (the clairvoyant bound).

    The env is not touched: a deep copy of ``env.unwrapped`` is reset with ``seed``
    and ``options``, and its plant schedule, reference, weights and initial state
    define the QP of :func:`solve_tracking_qp` over the whole episode.

    Parameters
    ----------
    env : gymnasium.Env
        An eha_gym env (wrapped or not) with an ARX plant.
    seed : int, optional
        Seed of the episode (as in ``env.reset(seed=seed)``).
    options : dict, optional
        Reset options of the episode.

    Returns
    -------
    TrackingQPSolution
        Over the ``N = env.max_steps`` steps of the episode. ``cost`` is the episode
        cost (minus the return) of replaying ``actions`` through the env.

    Raises
    ------
    ValueError
        If the env's plant is not ARX or its attributes are malformed.
    RuntimeError
        If the solver fails, or the optimal trajectory leaves ``position_limit``
        (the episode would terminate, and the bound would not apply).

    Notes
    -----
    With ``A``, ``B`` from ``plant_polynomials()`` (row ``k`` produces ``y(k)``) and
    ``r = reference_array``, step ``k`` of the episode is row ``k`` of the QP with
    ``A_seq = A[1:N+1]``, ``B_seq = B[1:N+1]``, ``reference = r[1:N+1]`` and the
    initial history of ``initial_history()``. Measurement noise does not enter the
    cost, so the bound holds for any noise level. The returned actions are float32
    values whose replay through the env
    (``env.step(np.array([a], np.float32))``) reproduces ``cost`` to rounding, even
    through the open-loop unstable H' (see :func:`solve_tracking_qp`).

    Examples
    --------
    >>> import gymnasium as gym
    >>> import eha_gym  # noqa: F401
    >>> opt = clairvoyant_optimum(gym.make("EHA-v0"), seed=0)
    >>> opt.actions.shape, opt.cost > 0
    ((1000,), True)
    """
    e = copy.deepcopy(getattr(env, "unwrapped", env))
    e.reset(seed=seed, options=options)
    A, B = env_polynomials(e)
    N = int(e.max_steps)
    ref = np.asarray(e.reference_array, dtype=np.float64)
    if A.shape[0] < N + 1 or B.shape[0] < N + 1 or ref.shape[0] < N + 1:
        raise ValueError(
            f"env must provide N + 1 = {N + 1} model rows and reference samples, got "
            f"A {A.shape}, B {B.shape}, reference_array {ref.shape}"
        )
    y_past, u_past = e.initial_history()
    w = as_reward_weights(e.reward_weights)
    sol = solve_tracking_qp(A[1 : N + 1], B[1 : N + 1], ref[1 : N + 1],
                            u_max=float(e.u_max), **asdict(w), y_past=y_past,
                            u_past=u_past, a_prev=0.0)  # fmt: skip
    limit = getattr(e, "position_limit", None)
    peak = float(np.max(np.abs(sol.positions)))
    if limit is not None and peak > float(limit):
        raise RuntimeError(
            f"the optimal trajectory reaches |y| = {peak:.4g} m beyond the env's "
            f"position_limit {limit} m: the episode would terminate and the bound "
            "does not apply"
        )
    return sol
