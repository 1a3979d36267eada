"""Oracle MPC: a receding-horizon controller that knows the plant, not the future.

It solves :func:`baselines.optimal.qp.solve_tracking_qp` over the next steps with the
env's own cost weights (:class:`eha_gym.core.task.RewardWeights`).
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from baselines.optimal.bound import env_polynomials
from baselines.optimal.condensed import CondensedQP
from baselines.optimal.qp import FloatArray, TrackingQPSolution, solve_tracking_qp

__all__ = ["OracleMPCController"]


class OracleMPCController:
    """Receding-horizon controller that knows the plant, but not the future reference.

    At each step it solves :func:`solve_tracking_qp` over the next ``horizon`` steps
    with the true plant schedule (including where the plant changes), the state read
    from the observation, and the reference known only as far as the observation's
    preview shows; it applies the first action. It follows SB3's policy protocol, so
    it can be evaluated with ``stable_baselines3.common.evaluation.evaluate_policy``.

    Parameters
    ----------
    env : gymnasium.Env
        The eha_gym env being controlled (wrapped or not): its polynomials (read at
        the first ``predict`` of each episode, after the env's reset, so random
        schedules are followed), ``u_max``, reward weights, observation layout and
        episode length.
    horizon : int, optional
        Prediction horizon (steps); default ``max(preview_length, 10)``. Near the end
        of the episode the horizon is cut at the last step.

    Raises
    ------
    ValueError
        For a non-positive horizon.

    Notes
    -----
    At step ``k`` (its own counter, reset by :meth:`reset` or ``episode_start``) the
    QP covers ``y(k+1) .. y(k+H)`` with models ``A[k+1 .. k+H]`` (the last row is
    held past the end of the schedule), past positions ``y(k), y(k-1), ...`` and past
    actions ``a(k-1), ...`` from the observation (the measured positions: with
    measurement noise the controller acts on noisy states; it keeps its own record
    where the observation's history is shorter than the model order), and reference
    ``r(k+1) .. r(k+p)`` from the preview, held at its last value (``r(k)`` when
    ``p = 0``) beyond it. The previous plan, shifted, warm-starts the solver. The QP
    of each distinct window of model rows is condensed once an episode
    (:class:`~baselines.optimal.condensed.CondensedQP`); where the unconstrained
    optimum lies in the box it is the solution, no QP iteration.

    Examples
    --------
    >>> import gymnasium as gym
    >>> import eha_gym  # noqa: F401
    >>> env = gym.make("EHA-v0", preview_length=10)
    >>> mpc = OracleMPCController(env=env)
    >>> obs, _ = env.reset(seed=0)
    >>> action, _ = mpc.predict(obs, episode_start=True)
    >>> action.shape, action.dtype
    ((1,), dtype('float32'))
    """

    def __init__(self, env: Any, *, horizon: int | None = None) -> None:
        self.env = getattr(env, "unwrapped", env)
        self.layout = layout = self.env.observation_layout
        self._position_scale = float(layout.position_scale)
        self.preview_length = layout.preview.stop - layout.preview.start
        self.history_length = layout.position.stop - layout.position.start
        if horizon is None:
            horizon = max(self.preview_length, 10)
        if int(horizon) != horizon or horizon < 1:
            raise ValueError(f"horizon must be a positive integer, got {horizon!r}")
        self.horizon = int(horizon)
        self.u_max = float(self.env.u_max)
        #: The env's cost weights.
        self.weights = self.env.reward_weights
        self.max_steps = int(self.env.max_steps)
        self.reset()

    def reset(self) -> None:
        """Forget the episode: the next ``predict`` is step 0 of a new one."""
        self._k = 0
        self._models: tuple[FloatArray, FloatArray] | None = None
        self._plan: FloatArray | None = None
        #: model rows -> their condensed QP (None: not for the dense solver)
        self._condensed: dict[tuple[Any, ...], CondensedQP | None] = {}
        self._y_rec: list[float] = []
        self._a_rec: list[float] = []

    def _start_episode(self) -> None:
        self.reset()
        self._models = env_polynomials(self.env)
        y0, u0 = self.env.initial_history()
        # records, most recent first: y(-1), y(-2), ... and a(-1), a(-2), ...
        self._y_rec = [float(v) for v in np.asarray(y0)[1:]]
        self._a_rec = [float(v) / self.u_max for v in np.asarray(u0)]

    def predict(
        self,
        observation: ArrayLike,
        state: Any = None,
        episode_start: ArrayLike | bool | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        """Return the action for an observation (SB3's ``predict`` protocol).

        Parameters
        ----------
        observation : array_like, shape (obs_dim,) or (1, obs_dim)
            The env's observation.
        state : any
            Passed through (the controller keeps its own state).
        episode_start : bool or array_like of bool, optional
            True at the first step of an episode: restarts the step counter and
            re-reads the plant schedule.
        deterministic : bool
            Ignored (the controller is deterministic).

        Returns
        -------
        action : ndarray of float32, shape (1,) or (1, 1)
            The first action of the plan, in [-1, 1] (batched like the observation).
        state : any
            ``state``, unchanged.
        """
        obs, batched = self._check_observation(observation)
        if self._models is None or (
            episode_start is not None and bool(np.any(episode_start))
        ):
            self._start_episode()
        assert self._models is not None
        A_full, B_full = self._models
        k = self._k
        y_past, u_past, a_prev = self._past(
            obs, A_full.shape[1] - 1, B_full.shape[1] - 1
        )
        H = self.horizon
        if k < self.max_steps:
            H = min(H, self.max_steps - k)
        rows = np.minimum(np.arange(k + 1, k + 1 + H), A_full.shape[0] - 1)
        sol = self._solve(
            A_full[rows],
            B_full[rows],
            self._horizon_reference(obs, H),
            y_past,
            u_past,
            a_prev,
            self._warm_start(H),
        )
        self._plan = np.asarray(sol.actions)
        a = float(sol.actions[0])
        self._a_rec.insert(0, a)
        del self._y_rec[max(A_full.shape[1] - 1, self.history_length) + 1 :]
        del self._a_rec[max(B_full.shape[1] - 1, self.history_length) + 1 :]
        self._k = k + 1
        action = np.array([a], dtype=np.float32)
        return (action[None, :] if batched else action), state

    def _solve(
        self,
        A: FloatArray,
        B: FloatArray,
        reference: FloatArray,
        y_past: FloatArray,
        u_past: FloatArray,
        a_prev: float,
        initial_guess: FloatArray | None,
    ) -> TrackingQPSolution:
        """One step's QP: :class:`CondensedQP` per window of rows, else the QP call."""
        key = (A.tobytes(), B.tobytes(), A.shape, B.shape)
        if key not in self._condensed:
            self._condensed[key] = CondensedQP.build(A, B, self.u_max, self.weights)
        qp = self._condensed[key]
        if qp is not None:
            return qp.solve(reference, y_past, u_past, a_prev, initial_guess)
        return solve_tracking_qp(
            A, B, reference, u_max=self.u_max, **asdict(self.weights), y_past=y_past,
            u_past=u_past, a_prev=a_prev,
        )  # fmt: skip

    def _check_observation(self, observation: ArrayLike) -> tuple[NDArray[Any], bool]:
        """The observation as a float64 vector, and whether it came batched."""
        obs = np.asarray(observation, dtype=np.float64)
        batched = obs.ndim == 2
        if batched:
            if obs.shape[0] != 1:
                raise ValueError(
                    f"OracleMPCController controls one env; got a batch of "
                    f"{obs.shape[0]} observations"
                )
            obs = obs[0]
        if obs.ndim != 1 or obs.shape[0] < self.layout.preview.stop:
            raise ValueError(
                f"observation must have {self.layout.preview.stop} entries, got shape "
                f"{np.shape(observation)}"
            )
        return obs, batched

    def _past(
        self, obs: NDArray[Any], na: int, nb: int
    ) -> tuple[FloatArray, FloatArray, float]:
        """``y(k), y(k-1), ..`` [m], ``u(k-1), ..`` [V] and ``a(k-1)`` of the state.

        From the observation, completed by the controller's own records where its
        history is shorter than the model order.
        """
        y_obs = (obs[self.layout.position] * self._position_scale).tolist()
        a_obs = obs[self.layout.action].tolist()
        self._y_rec.insert(0, y_obs[0])
        y_past = y_obs + self._y_rec[len(y_obs) :]
        a_past = a_obs + self._a_rec[len(a_obs) :]
        y_past = (y_past + [0.0] * na)[:na]
        a_past = (a_past + [0.0] * nb)[: max(nb - 1, 1)]
        u_past = [self.u_max * v for v in a_past[: max(nb - 1, 0)]]
        a_prev = float(a_past[0]) if a_past else 0.0
        return np.array(y_past), np.array(u_past), a_prev

    def _horizon_reference(self, obs: NDArray[Any], H: int) -> FloatArray:
        """``r(k+1) .. r(k+H)``: the preview, then held at its last value."""
        ps = self._position_scale
        preview = obs[self.layout.preview] * ps
        last = preview[-1] if preview.size else obs[self.layout.reference] * ps
        ref = np.full(H, last)
        m = min(H, preview.size)
        ref[:m] = preview[:m]
        return ref

    def _warm_start(self, H: int) -> FloatArray | None:
        """The previous plan shifted by one step (its last action held), or None."""
        if self._plan is None or self._plan.size <= 1:
            return None
        prev = self._plan[1:]
        return np.r_[prev, np.full(max(H - prev.size, 0), prev[-1])][:H]
