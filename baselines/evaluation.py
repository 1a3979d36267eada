"""Rollouts and metrics: one evaluation path for scripted and trained policies.

:func:`rollout` runs any object with SB3's ``predict(observation, state,
episode_start, deterministic)`` for one episode and returns a :class:`Trajectory`;
:func:`metrics` turns it into the numbers of DESIGN.md (names used in results files).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "Trajectory",
    "rollout",
    "rollouts",
    "metrics",
    "window_metrics",
    "model_following_reference",
    "param_error",
    "reconvergence_time",
    "summarize",
    "METRIC_NAMES",
]

#: Per-window metric names.
METRIC_NAMES = (
    "rmse",
    "iae",
    "mf_rmse",
    "max_abs_error",
    "u_rms",
    "u_tv",
    "saturation_fraction",
    "cost",
)


@dataclass
class Trajectory:
    """One episode, in SI units.

    Samples ``k = 0..n`` (``n`` steps taken): ``time``, ``reference``, ``position``
    (true), ``measured_position``, ``theta_true`` (the model that produced y(k)),
    ``theta_hat`` (the policy's estimate after acting at k, if it has one) and ``y_m``
    (designed response). Steps ``k = 0..n-1``: ``action``, ``voltage`` (applied),
    ``reward`` (what the env returned), ``step_cost`` (its ``info["cost"]``, the
    documented cost the metrics sum), ``saturated``.
    """

    time: np.ndarray
    reference: np.ndarray
    position: np.ndarray
    measured_position: np.ndarray
    voltage: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    step_cost: np.ndarray
    saturated: np.ndarray
    theta_true: np.ndarray | None
    theta_hat: np.ndarray | None
    y_m: np.ndarray | None
    change_times: tuple[float, ...]
    dt: float
    terminated: bool
    termination_reason: str | None
    seed: int | None = None
    reset_times: tuple[float, ...] = ()
    extras: dict[str, Any] = field(default_factory=dict)

    @property
    def cost(self) -> float:
        """The episode's documented cost: the sum of ``info["cost"]``."""
        return float(np.sum(self.step_cost))

    @property
    def n_steps(self) -> int:
        """Number of steps taken."""
        return int(self.action.size)


def model_following_reference(
    reference: np.ndarray, thetas: np.ndarray, T: np.ndarray, na: int = 3
) -> np.ndarray:
    """Designed closed-loop response ``y_m = (K_f B / T) r`` on the true (varying) B.

    ``K_f = T(1) / B(1)`` uses the B in force at each sample, so ``y_m`` has unit static
    gain. Implemented as the recursion ``T(q^-1) y_m(k) = K_f(k) B_k(q^-1) r(k)``.
    """
    r = np.asarray(reference, dtype=np.float64)
    n = r.size
    T = np.asarray(T, dtype=np.float64)
    ym = np.zeros(n)
    for k in range(n):
        b = thetas[k, na:]
        kf = float(T.sum() / b.sum())
        acc = 0.0
        for j in range(1, b.size + 1):
            if k - j >= 0:
                acc += kf * b[j - 1] * r[k - j]
        for i in range(1, T.size):
            if k - i >= 0:
                acc -= T[i] * ym[k - i]
        ym[k] = acc
    return ym


class _Recorder:
    """The preallocated arrays of one episode of at most ``max_steps`` steps."""

    def __init__(self, max_steps: int, info: dict[str, Any], has_hat: bool) -> None:
        n = max_steps + 1
        self.time = np.zeros(n)
        self.ref = np.zeros(n)
        self.pos = np.zeros(n)
        self.meas = np.zeros(n)
        self.th_true = np.zeros((n, info["theta"].size)) if "theta" in info else None
        self.th_hat = np.full((n, 6), np.nan) if has_hat else None
        self.volt = np.zeros(max_steps)
        self.act = np.zeros(max_steps)
        self.rew = np.zeros(max_steps)
        self.cost = np.zeros(max_steps)
        self.sat = np.zeros(max_steps, dtype=bool)

    def sample(self, k: int, info: dict[str, Any]) -> None:
        """Sample ``k`` from the info of the reset (k = 0) or of step k - 1."""
        self.time[k] = info["time"]
        self.ref[k] = info["reference"]
        self.pos[k] = info["position"]
        self.meas[k] = info["measured_position"]
        if self.th_true is not None:
            self.th_true[k] = info["theta"]

    def estimate(self, k: int, policy: Any) -> None:
        """The policy's parameter estimate after acting at ``k`` (if it has one)."""
        if self.th_hat is not None:
            self.th_hat[k] = policy.theta

    def step(self, k: int, action: Any, reward: float, info: dict[str, Any]) -> None:
        """Step ``k``: the action, the applied voltage, the reward, saturation."""
        self.act[k] = float(np.asarray(action).reshape(-1)[0])
        self.volt[k] = info["valve_voltage"]
        self.rew[k] = float(reward)
        self.cost[k] = info["cost"]
        self.sat[k] = info["saturated"]

    def trajectory(
        self, k: int, env: Any, policy: Any, T: np.ndarray | None, **kw: Any
    ) -> Trajectory:
        """The first ``k`` steps as a :class:`Trajectory` (``kw``: its flags)."""
        sl = slice(0, k + 1)
        # y_m is the designed response of a pole-placement policy (its own T); other
        # policies (MPC, RL) follow no reference model unless T is given.
        T_design = T if T is not None else getattr(policy, "T", None)
        y_m = None
        if self.th_true is not None and T_design is not None:
            Tpoly = np.asarray(T_design, dtype=np.float64)
            y_m = model_following_reference(self.ref[sl], self.th_true[sl], Tpoly, na=3)
        resets = tuple(float(e.time) for e in getattr(policy, "reset_events", ()))
        return Trajectory(
            time=self.time[sl],
            reference=self.ref[sl],
            position=self.pos[sl],
            measured_position=self.meas[sl],
            voltage=self.volt[:k],
            action=self.act[:k],
            reward=self.rew[:k],
            step_cost=self.cost[:k],
            saturated=self.sat[:k],
            theta_true=None if self.th_true is None else self.th_true[sl],
            theta_hat=None if self.th_hat is None else self.th_hat[sl],
            y_m=y_m,
            change_times=tuple(env.unwrapped.change_times),
            dt=float(env.unwrapped.dt),
            reset_times=resets,
            **kw,
        )


def rollout(
    env: Any,
    policy: Any,
    *,
    seed: int | None = None,
    options: dict[str, Any] | None = None,
    deterministic: bool = True,
    T: np.ndarray | None = None,
) -> Trajectory:
    """Run ``policy`` for one episode of ``env`` and record everything.

    Parameters
    ----------
    env : gymnasium.Env
        An eha_gym env (wrapped or not).
    policy : object
        Anything with SB3's ``predict``; ``reset()`` is called first if it exists.
        A ``theta`` attribute (the policy's estimate) is recorded after every step.
    seed : int, optional
        Seed of ``env.reset``.
    options : dict, optional
        ``env.reset`` options.
    deterministic : bool
        Passed to ``predict``.
    T : array_like, optional
        Desired polynomial for ``y_m`` (default the policy's ``T``; without either,
        ``y_m`` is None and the model-following metrics are NaN).
    """
    obs, info = env.reset(seed=seed, options=options)
    if hasattr(policy, "reset"):
        policy.reset()
    max_steps = int(env.unwrapped.max_steps)
    rec = _Recorder(max_steps, info, hasattr(policy, "theta"))
    rec.sample(0, info)
    state = None
    episode_start = np.ones((1,), dtype=bool)
    k = 0
    terminated = truncated = False
    reason = None
    while not (terminated or truncated) and k < max_steps:
        action, state = policy.predict(
            obs, state=state, episode_start=episode_start, deterministic=deterministic
        )
        episode_start = np.zeros((1,), dtype=bool)
        action = np.asarray(action).reshape(env.action_space.shape)
        rec.estimate(k, policy)
        obs, reward, terminated, truncated, info = env.step(action)
        rec.step(k, action, reward, info)
        k += 1
        rec.sample(k, info)
        reason = info.get("termination_reason")
    rec.estimate(k, policy)  # the estimate after the last step (k <= max_steps)
    return rec.trajectory(
        k,
        env,
        policy,
        T,
        terminated=bool(terminated),
        termination_reason=reason,
        seed=seed,
    )


def rollouts(
    envs: list[Any],
    policy: Any,
    seeds: list[int],
    *,
    deterministic: bool = True,
) -> list[Trajectory]:
    """Episodes of several envs in lockstep, one batched ``predict`` a step.

    Episode ``i`` is :func:`rollout` of ``envs[i]`` with ``seed=seeds[i]``; the
    policy (an RL agent: batched ``predict``, no ``theta``) acts on the stacked
    observations of every episode at once, ``state`` (a recurrent policy's LSTM
    state) held per episode. An episode that ended is masked: it keeps its first
    observation in the batch, its actions are dropped and its env not stepped.
    Policy forward passes are the cost of an agent's episode (~90 %): five episodes
    together take about the time of two.

    Raises
    ------
    ValueError
        If the lengths differ, or the policy keeps a parameter estimate (``theta``:
        one per policy, not per episode).
    """
    if len(envs) != len(seeds) or not envs:
        raise ValueError(
            f"give one seed per env, got {len(envs)} envs and {len(seeds)} seeds"
        )
    if hasattr(policy, "theta"):
        raise ValueError("rollouts needs a policy without a parameter estimate")
    if hasattr(policy, "reset"):
        policy.reset()
    n = len(envs)
    obs, recs, first = [], [], []
    for env, seed in zip(envs, seeds, strict=True):
        o, info = env.reset(seed=seed)
        rec = _Recorder(int(env.unwrapped.max_steps), info, False)
        rec.sample(0, info)
        obs.append(o)
        first.append(o)
        recs.append(rec)
    k = [0] * n
    live = [int(env.unwrapped.max_steps) > 0 for env in envs]
    terminated = [False] * n
    reason: list[str | None] = [None] * n
    state = None
    episode_start = np.ones((n,), dtype=bool)
    while any(live):
        actions, state = policy.predict(
            np.stack(obs), state=state, episode_start=episode_start,
            deterministic=deterministic,
        )  # fmt: skip
        episode_start = np.zeros((n,), dtype=bool)
        for i in np.flatnonzero(live):
            env = envs[i]
            action = np.asarray(actions[i]).reshape(env.action_space.shape)
            obs[i], reward, terminated[i], truncated, info = env.step(action)
            recs[i].step(k[i], action, reward, info)
            k[i] += 1
            recs[i].sample(k[i], info)
            reason[i] = info.get("termination_reason")
            if terminated[i] or truncated or k[i] >= env.unwrapped.max_steps:
                live[i] = False
                obs[i] = first[i]  # finite, and ignored from now on
    return [
        rec.trajectory(
            k[i],
            envs[i],
            policy,
            None,
            terminated=bool(terminated[i]),
            termination_reason=reason[i],
            seed=seeds[i],
        )  # fmt: skip
        for i, rec in enumerate(recs)
    ]


def param_error(traj: Trajectory) -> np.ndarray | None:
    """``||theta_hat - theta|| / ||theta||`` per sample (None without an estimate)."""
    if traj.theta_hat is None or traj.theta_true is None:
        return None
    d = np.linalg.norm(traj.theta_hat - traj.theta_true, axis=1)
    return d / np.linalg.norm(traj.theta_true, axis=1)


def reconvergence_time(traj: Trajectory, threshold: float = 0.05) -> list[float | None]:
    """For each change: time after it from which param_error stays below ``threshold``.

    Measured until the next change (or the end). None when it never settles.
    """
    pe = param_error(traj)
    if pe is None:
        return [None for _ in traj.change_times]
    out: list[float | None] = []
    bounds = list(traj.change_times) + [math.inf]
    for i, tc in enumerate(traj.change_times):
        mask = (traj.time >= tc - 1e-9) & (traj.time < bounds[i + 1] - 1e-9)
        idx = np.flatnonzero(mask)
        if idx.size == 0:
            out.append(None)
            continue
        bad = np.flatnonzero(~(pe[idx] < threshold))
        if bad.size == 0:
            out.append(0.0)
        elif bad[-1] == idx.size - 1:
            out.append(None)
        else:
            out.append(float(traj.time[idx[bad[-1] + 1]] - tc))
    return out


def window_metrics(
    traj: Trajectory, t0: float = 0.0, t1: float = math.inf
) -> dict[str, float]:
    """Metrics over samples with ``t0 <= time < t1`` and the steps that led to them."""
    t = traj.time
    mask = (t >= t0 - 1e-9) & (t < t1 - 1e-9)
    mask[0] = False  # y(0) is the initial condition, not a result of any action
    e = (traj.reference - traj.position)[mask]
    steps = mask[1:]  # step k produced sample k+1
    u = traj.voltage[steps[: traj.voltage.size]]
    out: dict[str, float] = {}
    if e.size == 0:
        return {name: math.nan for name in METRIC_NAMES}
    out["rmse"] = float(np.sqrt(np.mean(e**2)))
    out["iae"] = float(np.sum(np.abs(e)) * traj.dt)
    if traj.y_m is not None:
        out["mf_rmse"] = float(np.sqrt(np.mean((traj.y_m - traj.position)[mask] ** 2)))
    else:
        out["mf_rmse"] = math.nan
    out["max_abs_error"] = float(np.max(np.abs(e)))
    out["u_rms"] = float(np.sqrt(np.mean(u**2))) if u.size else 0.0
    out["u_tv"] = float(np.sum(np.abs(np.diff(u)))) if u.size > 1 else 0.0
    sat = traj.saturated[steps[: traj.saturated.size]]
    out["saturation_fraction"] = float(np.mean(sat)) if sat.size else 0.0
    out["cost"] = float(np.sum(traj.step_cost[steps[: traj.step_cost.size]]))
    return out


def detection_delay(traj: Trajectory) -> float | None:
    """Seconds from the first plant change to the controller's first detection after it.

    A detection is a covariance reset the controller reports (``reset_times``). None
    without a change, or when no detection follows it (a controller without a
    detector, or one that missed the change).
    """
    if not traj.change_times:
        return None
    tc = traj.change_times[0]
    after = [t for t in traj.reset_times if t >= tc - 1e-9]
    return float(after[0] - tc) if after else None


def metrics(traj: Trajectory, optimum_cost: float | None = None) -> dict[str, Any]:
    """All metrics of a trajectory.

    Returns a flat dict: ``<name>`` over the whole episode, ``<name>_before`` and
    ``<name>_after`` over the windows before the first change and after the last one
    (when there is a change), ``reconvergence_time`` (first change, seconds; None
    when it never settles or there is no estimate), ``final_param_error``,
    ``detection_delay`` (:func:`detection_delay`),
    ``cost`` and, when ``optimum_cost`` is given, ``cost_ratio``. ``terminated`` and
    ``n_steps`` say whether the episode ended early.
    """
    out: dict[str, Any] = dict(window_metrics(traj))
    if traj.change_times:
        for k, v in window_metrics(traj, 0.0, traj.change_times[0]).items():
            out[f"{k}_before"] = v
        for k, v in window_metrics(traj, traj.change_times[-1]).items():
            out[f"{k}_after"] = v
    out["cost"] = traj.cost
    pe = param_error(traj)
    rec = reconvergence_time(traj)
    out["reconvergence_time"] = rec[0] if rec else None
    out["final_param_error"] = None if pe is None else float(pe[-1])
    out["n_resets"] = len(traj.reset_times)
    out["detection_delay"] = detection_delay(traj)
    out["terminated"] = traj.terminated
    out["n_steps"] = traj.n_steps
    if optimum_cost is not None:
        out["optimum_cost"] = float(optimum_cost)
        out["cost_ratio"] = traj.cost / optimum_cost if optimum_cost > 0 else math.nan
    return out


def summarize(
    rows: list[dict[str, Any]], keys: tuple[str, ...]
) -> dict[str, tuple[float, float, int]]:
    """Mean, std and count over rows for each key, ignoring None and NaN."""
    out: dict[str, tuple[float, float, int]] = {}
    for key in keys:
        vals = [r.get(key) for r in rows]
        arr = np.array(
            [
                v
                for v in vals
                if v is not None and not (isinstance(v, float) and math.isnan(v))
            ],
            dtype=float,
        )
        if arr.size == 0:
            out[key] = (math.nan, math.nan, 0)
        else:
            out[key] = (float(arr.mean()), float(arr.std(ddof=0)), int(arr.size))
    return out
