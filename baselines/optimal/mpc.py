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
from baselines.optimal.qp import Solver, TrackingQPSolution, solve_tracking_qp
from eha_gym.core.config import as_reward_weights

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
    schedule_polynomials : tuple of ndarray, optional
        ``(A, B)`` of shapes ``(N+1, na+1)``, ``(N+1, nb+1)``: row ``k`` is the model
        producing ``y(k)`` (as ``env.plant_polynomials()``). If omitted, ``env`` is
        required and the polynomials are read from it at the first ``predict`` of
        each episode (after the env's reset), so per-episode random schedules are
        followed.
    env : gymnasium.Env, optional
        The eha_gym env being controlled (wrapped or not); supplies, unless given
        explicitly, the polynomials, ``u_max``, the reward weights, the observation
        layout and the episode length.
    horizon : int, optional
        Prediction horizon (steps); default ``max(preview_length, 10)``. Near the end
        of an episode of known length the horizon is cut at the last step.
    u_max : float, optional
        Command at ``|a| = 1`` (V); default ``env.u_max``, else 10.
    reward_weights : RewardWeights or mapping, optional
        Cost weights (``error_scale``, ``error_weight``, ``action_weight``,
        ``action_rate_weight``); default ``env.reward_weights``, else the env's
        defaults.
    observation_layout : ObservationLayout, optional
        Where reference, positions, actions and preview sit in the observation;
        default ``env.observation_layout``. Required without ``env``.
    max_steps : int, optional
        Episode length; default ``env.max_steps``, else unknown (horizon never cut).
    solver : {"auto", "clarabel", "dense"}, default "auto"
        Passed to :func:`solve_tracking_qp` (``"auto"`` is the condensed active-set
        solver for horizons up to ``DENSE_MAX_HORIZON``).

    Raises
    ------
    ValueError
        If neither ``schedule_polynomials`` nor ``env`` is given, or without an
        observation layout, or for a non-positive horizon.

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

    def __init__(
        self,
        schedule_polynomials: tuple[ArrayLike, ArrayLike] | None = None,
        *,
        env: Any = None,
        horizon: int | None = None,
        u_max: float | None = None,
        reward_weights: Any = None,
        observation_layout: Any = None,
        max_steps: int | None = None,
        solver: Solver = "auto",
    ) -> None:
        self.env = None if env is None else getattr(env, "unwrapped", env)
        if schedule_polynomials is None and self.env is None:
            raise ValueError("give schedule_polynomials=(A, B) or env")
        self._fixed: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        if schedule_polynomials is not None:
            A, B = (np.asarray(P, dtype=np.float64) for P in schedule_polynomials)
            if A.ndim != 2 or B.ndim != 2 or A.shape[0] != B.shape[0]:
                raise ValueError(
                    "schedule_polynomials must be (A, B) of shapes (N+1, na+1) and "
                    f"(N+1, nb+1), got {A.shape} and {B.shape}"
                )
            self._fixed = (A, B)
        layout = observation_layout
        if layout is None and self.env is not None:
            layout = self.env.observation_layout
        if layout is None:
            raise ValueError("give observation_layout (or env)")
        self.layout = layout
        self._position_scale = float(layout.position_scale)
        self.preview_length = layout.preview.stop - layout.preview.start
        self.history_length = layout.position.stop - layout.position.start
        if horizon is None:
            horizon = max(self.preview_length, 10)
        if int(horizon) != horizon or horizon < 1:
            raise ValueError(f"horizon must be a positive integer, got {horizon!r}")
        self.horizon = int(horizon)
        if u_max is None:
            u_max = self.env.u_max if self.env is not None else 10.0
        self.u_max = float(u_max)
        if reward_weights is None and self.env is not None:
            reward_weights = self.env.reward_weights
        #: The cost weights (the env's, or its defaults).
        self.weights = as_reward_weights(reward_weights)
        if max_steps is None and self.env is not None:
            max_steps = self.env.max_steps
        self.max_steps = None if max_steps is None else int(max_steps)
        self.solver: Solver = solver
        self.reset()

    def reset(self) -> None:
        """Forget the episode: the next ``predict`` is step 0 of a new one."""
        self._k = 0
        self._models: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        self._plan: NDArray[np.float64] | None = None
        #: model rows -> their condensed QP (None: not for the dense solver)
        self._condensed: dict[tuple[Any, ...], CondensedQP | None] = {}
        self._y_rec: list[float] = []
        self._a_rec: list[float] = []
        self.last_solution: TrackingQPSolution | None = None

    def _start_episode(self) -> None:
        self.reset()
        if self._fixed is not None:
            self._models = self._fixed
        else:
            self._models = env_polynomials(self.env)
        A, B = self._models
        y0, u0 = (
            self.env.initial_history()
            if self.env is not None
            else (np.zeros(A.shape[1] - 1), np.zeros(max(B.shape[1] - 2, 0)))
        )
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
        if episode_start is not None and bool(np.any(episode_start)):
            self._start_episode()
        elif self._models is None:
            self._start_episode()
        assert self._models is not None
        A_full, B_full = self._models
        k = self._k
        y_past, u_past, a_prev = self._past(
            obs, A_full.shape[1] - 1, B_full.shape[1] - 1
        )
        H = self.horizon
        if self.max_steps is not None and k < self.max_steps:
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
        self.last_solution = sol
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
        A: NDArray[np.float64],
        B: NDArray[np.float64],
        reference: NDArray[np.float64],
        y_past: NDArray[np.float64],
        u_past: NDArray[np.float64],
        a_prev: float,
        initial_guess: NDArray[np.float64] | None,
    ) -> TrackingQPSolution:
        """One step's QP (:class:`CondensedQP` per model window, else the QP call).

        ``"auto"`` and ``"dense"`` condense each distinct window of rows once; other
        solvers, or rows the dense solver does not take, call
        :func:`solve_tracking_qp`.
        """
        qp: CondensedQP | None = None
        if self.solver in ("auto", "dense"):
            key = (A.tobytes(), B.tobytes(), A.shape, B.shape)
            if key not in self._condensed:
                self._condensed[key] = CondensedQP.build(A, B, self.u_max, self.weights)
            qp = self._condensed[key]
        if qp is not None:
            return qp.solve(reference, y_past, u_past, a_prev, initial_guess)
        return solve_tracking_qp(
            A, B, reference, u_max=self.u_max, **asdict(self.weights), y_past=y_past,
            u_past=u_past, a_prev=a_prev, solver=self.solver,
            initial_guess=initial_guess,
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
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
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

    def _horizon_reference(self, obs: NDArray[Any], H: int) -> NDArray[np.float64]:
        """``r(k+1) .. r(k+H)``: the preview, then held at its last value."""
        ps = self._position_scale
        preview = obs[self.layout.preview] * ps
        last = preview[-1] if preview.size else obs[self.layout.reference] * ps
        ref = np.full(H, last)
        m = min(H, preview.size)
        ref[:m] = preview[:m]
        return ref

    def _warm_start(self, H: int) -> NDArray[np.float64] | None:
        """The previous plan shifted by one step (its last action held), or None."""
        if self._plan is None or self._plan.size <= 1:
            return None
        prev = self._plan[1:]
        return np.r_[prev, np.full(max(H - prev.size, 0), prev[-1])][:H]
