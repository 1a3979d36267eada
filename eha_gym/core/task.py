"""The task, defined once: the per-step cost, the termination cost, the agent's reward.

No gymnasium here. The single env, the vector env, the clairvoyant bound, the MPC and
the RL wrappers all call these functions, so the reward has one definition. Every
function runs on Python floats and on numpy arrays (a leading batch axis), with the same
operations in the same order, so a float and a batch of one give the same bits.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

__all__ = [
    "B_SCALE",
    "COST_CAP",
    "REWARDS",
    "REWARD_SCALE",
    "TERMINATION_HORIZON",
    "NOTIFICATION_LEVELS",
    "RewardWeights",
    "cost_position",
    "cost_position_bound",
    "entry_at",
    "notification_size",
    "notification_table",
    "sample_index",
    "scaled_reward",
    "stage_cost",
    "termination_cost",
    "termination_step_cost",
]


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the per-step cost; the reward is its negative.

    ``c_k = error_weight ((r(k+1) - y(k+1)) / error_scale)^2 + action_weight a_k^2
    + action_rate_weight (a_k - a_{k-1})^2``, with ``a`` the applied action in [-1, 1]
    (``u = a u_max``) and ``y`` the true, noise-free position.

    Parameters
    ----------
    error_scale : float
        Tracking error that costs ``error_weight`` per step [m] (default 10 mm).
    error_weight : float
        Weight of the scaled squared tracking error (>= 0).
    action_weight : float
        Weight of the squared action (>= 0).
    action_rate_weight : float
        Weight of the squared action increment (>= 0).
    """

    error_scale: float = 0.01
    error_weight: float = 1.0
    action_weight: float = 0.01
    action_rate_weight: float = 0.01

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if (
                not isinstance(value, (int, float))
                or not math.isfinite(value)
                or value < 0
            ):
                raise ValueError(
                    f"reward weight {name} must be a finite number >= 0, got {value!r}"
                )
        if self.error_scale <= 0:
            raise ValueError(f"error_scale must be positive, got {self.error_scale!r}")


def stage_cost(error: Any, action: Any, prev_action: Any, w: RewardWeights) -> Any:
    """The per-step cost ``c_k`` of :class:`RewardWeights` (the reward is ``-c_k``).

    Parameters
    ----------
    error : float or ndarray
        Tracking error ``r(k+1) - y(k+1)`` [m].
    action, prev_action : float or ndarray
        Applied actions ``a_k`` and ``a_{k-1}`` in [-1, 1].
    w : RewardWeights
        The weights.

    Returns
    -------
    float or ndarray
        ``error_weight (e / error_scale)^2 + action_weight a^2
        + action_rate_weight (a - a_prev)^2``.

    Examples
    --------
    >>> stage_cost(0.01, 0.0, 0.0, RewardWeights())  # 10 mm costs 1
    1.0
    """
    # Each product left to right, then the sum left to right; the augmented
    # assignments rebind floats and update arrays in place (3 temporaries fewer per
    # batch), the same operations in the same order either way.
    e = error * (1.0 / w.error_scale)
    if w.error_weight == 1.0:  # 1.0 * e is e, bit for bit: one pass fewer
        e *= e
        cost = e
    else:
        cost = w.error_weight * e
        cost *= e
    t = w.action_weight * action
    t *= action
    cost += t
    da = action - prev_action
    t = w.action_rate_weight * da
    t *= da
    cost += t
    return cost


def termination_step_cost(w: RewardWeights, position_limit: float) -> float:
    """Cost of one step with the error at the bound: ``error_weight (limit/scale)^2``.

    Examples
    --------
    >>> termination_step_cost(RewardWeights(), 0.3)  # 0.3 m / 10 mm = 30, squared
    900.0
    """
    bound = position_limit / w.error_scale
    return w.error_weight * bound * bound


def termination_cost(w: RewardWeights, position_limit: float, steps_left: Any) -> Any:
    """Cost charged on termination: every step left in the episode at the bound.

    Examples
    --------
    >>> termination_cost(RewardWeights(), 0.3, 10)
    9000.0
    """
    return steps_left * termination_step_cost(w, position_limit)


# --------------------------------------------------------------------- the reward
#: The env's ``reward`` keyword: ``"scaled"`` (the default) or ``"cost"`` (minus the
#: documented cost, ``-info["cost"]``, as the first release returned).
REWARDS = ("scaled", "cost")
#: The scaled reward is the capped cost divided by this: a 10 mm error held costs
#: 0.1 a step, the fixed controller's paper episode about -71 in all.
REWARD_SCALE = 10.0
#: Per-step cost cap of the scaled reward: the cost of a 100 mm error (the reference
#: steps by 40 mm, so a loop that tracks never reaches it and its optimum is that of
#: the documented cost).
COST_CAP = 100.0
#: A termination pays ``COST_CAP`` for each step left, at most this many: the horizon
#: ``1 / (1 - gamma)`` of SB3's default ``gamma = 0.99``. Under that discount ending
#: the episode never pays (it costs what staying at the cap forever would), and the
#: penalty, <= 1000 after scaling, stays on the scale of a poor episode's return
#: (zero actions: -1260) instead of the documented cost's 9e5.
TERMINATION_HORIZON = 100


def scaled_reward(stage: Any, steps_left: Any = 0) -> Any:
    """The agent's reward of a step of stage cost ``stage`` (``reward="scaled"``).

    ``-(min(stage, COST_CAP) + COST_CAP min(steps_left, TERMINATION_HORIZON)) /
    REWARD_SCALE``, with ``steps_left = 0`` on a step that does not terminate. The
    benchmark's metric stays the documented cost (``info["cost"]``: the stage cost
    plus :func:`termination_cost`); this is what the agent is trained on.

    Parameters
    ----------
    stage : float or ndarray
        :func:`stage_cost` of the step (>= 0).
    steps_left : int or ndarray
        Steps left in the episode on termination, else 0.

    Examples
    --------
    >>> scaled_reward(1.0), scaled_reward(400.0), scaled_reward(400.0, 950)
    (-0.1, -10.0, -1010.0)
    >>> scaled_reward(np.array([1.0, 400.0]), np.array([0, 30])).tolist()
    [-0.1, -310.0]
    """
    if isinstance(stage, float):
        capped = stage if stage < COST_CAP else COST_CAP
        left = steps_left if steps_left < TERMINATION_HORIZON else TERMINATION_HORIZON
    else:
        capped = np.minimum(stage, COST_CAP)
        left = np.minimum(steps_left, TERMINATION_HORIZON)
    # Divided by -REWARD_SCALE rather than negated, then divided: the same bits (an
    # IEEE quotient's sign is the XOR of the operands'), one pass fewer on a batch.
    return (capped + COST_CAP * left) / -REWARD_SCALE


def sample_index(t: Any, dt: float) -> Any:
    """The first sample at or after time ``t`` [s]: ``ceil(t / dt - 1e-9)``.

    The ``1e-9`` keeps a time that is a multiple of ``dt`` up to rounding (25.0 / 0.05
    is 499.99999999999994) on its own sample.

    Examples
    --------
    >>> sample_index(25.0, 0.05)
    500
    """
    if isinstance(t, np.ndarray):
        return np.ceil(t / dt - 1e-9).astype(np.int64)
    return int(math.ceil(t / dt - 1e-9))


def cost_position(y: Any, position_limit: float) -> Any:
    """The position the cost charges at a terminating step (finite whatever ``y`` did).

    A NaN reads as ``+10 position_limit``, an infinity as ``10 position_limit`` of its
    sign, and any position is clipped into ``[-10, 10] position_limit`` (so ``e * e``
    cannot overflow). Within the bound it is ``y`` itself.

    Parameters
    ----------
    y : float or ndarray
        True positions [m].
    position_limit : float
        The safety bound [m].

    Examples
    --------
    >>> cost_position(float("nan"), 0.3), cost_position(-1e300, 0.3)
    (3.0, -3.0)
    >>> cost_position(np.array([0.1, np.inf]), 0.3).tolist()
    [0.1, 3.0]
    """
    big = cost_position_bound(position_limit)
    if isinstance(y, np.ndarray):
        y = np.where(np.isnan(y), big, y)
        return np.clip(y, -big, big)
    if math.isnan(y):
        return big
    return math.copysign(min(abs(y), big), y)


def cost_position_bound(position_limit: float) -> float:
    """The bound of :func:`cost_position`: ``10 position_limit``.

    ``cost_position(y)`` is ``y`` itself for every ``|y|`` up to it (so a batch whose
    positions all lie within it needs no :func:`cost_position`).

    Examples
    --------
    >>> cost_position_bound(0.3), cost_position(2.9, 0.3)
    (3.0, 2.9)
    """
    return position_limit * 10.0


def entry_at(change_samples: Any, k: Any) -> Any:
    """Index of the schedule entry in force at sample ``k``: changes at or before it.

    The one rule of schedule stepping (the single env's plant, the vector env and
    :meth:`~eha_gym.core.models.ModelSchedule.index_at_samples`): entry ``e + 1``
    starts at ``change_samples[e]``, and several changes may fall on one sample.

    Parameters
    ----------
    change_samples : sequence of int, or ndarray of shape (N, m)
        Sorted change samples (of one schedule, or one row per env padded with a
        sample never reached).
    k : int or ndarray of shape (N,)
        Sample index (per env for a batch).

    Examples
    --------
    >>> entry_at((500,), 499), entry_at((500,), 500), entry_at((3, 3), 3)
    (0, 1, 2)
    >>> entry_at(np.array([[2, 9], [5, 5]]), np.array([4, 5])).tolist()
    [1, 2]
    """
    if isinstance(change_samples, np.ndarray):
        return np.count_nonzero(change_samples <= np.asarray(k)[:, None], axis=1)
    return bisect.bisect_right(change_samples, k)


# ---------------------------------------------------------------- change notification
#: What an agent is told of a change (NS-Gym's levels), least to most informed:
#: nothing; a flag on the first sample of a new model; the true parameters.
NOTIFICATION_LEVELS = ("none", "flag", "parameters")
#: ``b_j`` enter the ``"parameters"`` observation divided by this (the paper's ``b``
#: are ~1e-2 m per volt and sample), so that every entry is of order one.
B_SCALE = 0.01


def notification_size(level: str, na: int, nb: int) -> int:
    """Entries the notification ``level`` appends to the observation.

    >>> [notification_size(level, 3, 3) for level in NOTIFICATION_LEVELS]
    [0, 1, 6]
    """
    if level not in NOTIFICATION_LEVELS:
        raise ValueError(
            f"notification must be one of {NOTIFICATION_LEVELS}, got {level!r}"
        )
    return {"none": 0, "flag": 1, "parameters": na + nb}[level]


def notification_table(level: str, thetas: Any, na: int) -> np.ndarray:
    """Per sample, the entries the notification ``level`` appends.

    Parameters
    ----------
    level : {"none", "flag", "parameters"}
    thetas : sequence of ndarray, shape (n, na + nb)
        ``[a_1..a_na, b_1..b_nb]`` of the model in force at each sample.
    na : int
        Degree of ``A``.

    Returns
    -------
    ndarray, shape (n, notification_size(level, na, nb))
        ``"flag"``: 1.0 where the model differs from the previous sample's (never
        at sample 0); ``"parameters"``: ``a`` as they are and ``b / B_SCALE``,
        clipped into [-10, 10] like every observation entry.

    Examples
    --------
    >>> th = np.array([[-0.5, 0.01]] * 2 + [[-0.6, 0.02]] * 2)
    >>> notification_table("flag", th, 1).ravel().tolist()
    [0.0, 0.0, 1.0, 0.0]
    >>> notification_table("parameters", th, 1)[2].tolist()
    [-0.6, 2.0]
    """
    th = np.asarray(thetas, dtype=np.float64)
    notification_size(level, na, th.shape[1] - na)
    if level == "none":
        return np.zeros((th.shape[0], 0))
    if level == "flag":
        flag = np.zeros((th.shape[0], 1))
        flag[1:, 0] = np.any(th[1:] != th[:-1], axis=1)
        return flag
    scale = np.r_[np.ones(na), np.full(th.shape[1] - na, 1.0 / B_SCALE)]
    return np.clip(th * scale, -10.0, 10.0)
