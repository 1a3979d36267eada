"""Rollouts and metrics: one evaluation path for scripted and trained policies.

:func:`rollout` runs any object with SB3's ``predict(observation, state,
episode_start, deterministic)`` for one episode and returns a :class:`Trajectory`;
:func:`metrics` turns it into the numbers of DESIGN.md (names used in results files).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from eha_gym.core.config import PhysicalSchedule
from eha_gym.core.models import ModelSchedule

__all__ = [
    "Trajectory",
    "rollout",
    "rollouts",
    "seed_draws",
    "vector_twin",
    "metrics",
    "window_metrics",
    "model_following_reference",
    "param_error",
    "reconvergence_time",
    "time_to_recover",
    "RECOVERY_MARGIN",
    "RECOVERY_RATIO",
    "RECOVERY_HOLD",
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
    seed: int | None = None
    reset_times: tuple[float, ...] = ()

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
    gain. Implemented as the recursion ``T(q^-1) y_m(k) = K_f(k) B_k(q^-1) r(k)``, on
    Python floats (numpy's float64 operations, in the same order).
    """
    r = np.asarray(reference, dtype=np.float64).tolist()
    n = len(r)
    T = np.asarray(T, dtype=np.float64)
    t_sum, t = T.sum(), T.tolist()
    gains = (t_sum / thetas[:n, na:].sum(axis=1)).tolist()  # K_f(k)
    bs = thetas[:n, na:].tolist()
    nb, nt = len(bs[0]) if bs else 0, len(t)
    ym = [0.0] * n
    for k in range(n):
        b, kf = bs[k], gains[k]
        acc = 0.0
        for j in range(min(nb, k)):
            acc += kf * b[j] * r[k - 1 - j]
        for i in range(1, min(nt - 1, k) + 1):
            acc -= t[i] * ym[k - i]
        ym[k] = acc
    return np.array(ym)


class _Recorder:
    """The preallocated arrays of ``n`` episodes of at most ``max_steps`` steps.

    Row ``i`` is episode ``i``. Single envs write their row entry by entry (``sample``,
    ``step``), a vector env every row at once (``sample`` of a slice, ``step_all``).
    """

    def __init__(self, n: int, max_steps: int, theta_size: int, has_hat: bool) -> None:
        m = max_steps + 1
        self.time = np.zeros((n, m))
        self.ref = np.zeros((n, m))
        self.pos = np.zeros((n, m))
        self.meas = np.zeros((n, m))
        self.th_true = np.zeros((n, m, theta_size)) if theta_size else None
        self.th_hat = np.full((n, m, 6), np.nan) if has_hat else None
        self.volt = np.zeros((n, max_steps))
        self.act = np.zeros((n, max_steps))
        self.rew = np.zeros((n, max_steps))
        self.cost = np.zeros((n, max_steps))
        self.sat = np.zeros((n, max_steps), dtype=bool)

    def sample(self, i: int | slice, k: int, info: dict[str, Any]) -> None:
        """Sample ``k`` of row(s) ``i``, from the reset's or step k - 1's info."""
        self.time[i, k] = info["time"]
        self.ref[i, k] = info["reference"]
        self.pos[i, k] = info["position"]
        self.meas[i, k] = info["measured_position"]
        if self.th_true is not None:
            self.th_true[i, k] = info["theta"]

    def step(
        self, i: int, k: int, action: Any, reward: float, info: dict[str, Any]
    ) -> None:
        """Step ``k`` of row ``i``: the action, applied voltage, reward, saturation."""
        self.act[i, k] = float(np.asarray(action).reshape(-1)[0])
        self.volt[i, k] = info["valve_voltage"]
        self.rew[i, k] = float(reward)
        self.cost[i, k] = info["cost"]
        self.sat[i, k] = info["saturated"]

    def step_all(
        self, k: int, actions: np.ndarray, rewards: np.ndarray, info: dict[str, Any]
    ) -> None:
        """Step ``k`` of every row from a vector env's step."""
        self.act[:, k] = actions[:, 0]
        self.volt[:, k] = info["valve_voltage"]
        self.rew[:, k] = rewards
        self.cost[:, k] = info["cost"]
        self.sat[:, k] = info["saturated"]

    def trajectory(
        self,
        i: int,
        k: int,
        change_times: tuple[float, ...],
        dt: float,
        T: Any,
        resets: tuple[float, ...],
        **kw: Any,
    ) -> Trajectory:
        """The first ``k`` steps of row ``i`` (``T``: the design's, for ``y_m``)."""
        sl = slice(0, k + 1)
        th_true = None if self.th_true is None else self.th_true[i, sl]
        y_m = None
        if th_true is not None and T is not None:
            Tpoly = np.asarray(T, dtype=np.float64)
            y_m = model_following_reference(self.ref[i, sl], th_true, Tpoly, na=3)
        return Trajectory(
            time=self.time[i, sl],
            reference=self.ref[i, sl],
            position=self.pos[i, sl],
            measured_position=self.meas[i, sl],
            voltage=self.volt[i, :k],
            action=self.act[i, :k],
            reward=self.rew[i, :k],
            step_cost=self.cost[i, :k],
            saturated=self.sat[i, :k],
            theta_true=th_true,
            theta_hat=None if self.th_hat is None else self.th_hat[i, sl],
            y_m=y_m,
            change_times=tuple(change_times),
            dt=float(dt),
            reset_times=resets,
            **kw,
        )


def _theta_size(info: dict[str, Any]) -> int:
    return int(np.shape(info["theta"])[-1]) if "theta" in info else 0


def rollout(
    env: Any,
    policy: Any,
    *,
    seed: int | None = None,
    options: dict[str, Any] | None = None,
) -> Trajectory:
    """Run ``policy`` (deterministic) for one episode of ``env``, record everything.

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

    The model-following output ``y_m`` uses the policy's desired polynomial ``T``
    (without one, ``y_m`` is None and the model-following metrics are NaN).
    """
    obs, info = env.reset(seed=seed, options=options)
    if hasattr(policy, "reset"):
        policy.reset()
    max_steps = int(env.unwrapped.max_steps)
    has_hat = hasattr(policy, "theta")
    rec = _Recorder(1, max_steps, _theta_size(info), has_hat)
    rec.sample(0, 0, info)
    hat = rec.th_hat[0] if rec.th_hat is not None else None
    state = None
    episode_start = np.ones((1,), dtype=bool)
    k = 0
    terminated = truncated = False
    while not (terminated or truncated) and k < max_steps:
        action, state = policy.predict(
            obs, state=state, episode_start=episode_start, deterministic=True
        )
        episode_start = np.zeros((1,), dtype=bool)
        action = np.asarray(action).reshape(env.action_space.shape)
        if hat is not None:
            hat[k] = policy.theta
        obs, reward, terminated, truncated, info = env.step(action)
        rec.step(0, k, action, reward, info)
        k += 1
        rec.sample(0, k, info)
    if hat is not None:  # the estimate after the last step (k <= max_steps)
        hat[k] = policy.theta
    base = env.unwrapped
    resets = tuple(float(e.time) for e in getattr(policy, "reset_events", ()))
    return rec.trajectory(
        0,
        k,
        base.change_times,
        base.dt,
        getattr(policy, "T", None),
        resets,
        terminated=bool(terminated),
        seed=seed,
    )


def rollouts(
    envs: Any,
    policy: Any,
    seeds: list[int],
    *,
    schedules: list[Any] | None = None,
) -> list[Trajectory]:
    """Episodes in lockstep, one batched ``predict`` a step.

    Episode ``i`` is :func:`rollout` of ``envs[i]`` with ``seed=seeds[i]`` (of env
    ``i`` of a vector env), under the policy's row ``i``. An episode that ended is
    masked: its row sees its first observation with ``episode_start`` set (a row
    of its own: the others are not touched), its actions are dropped and its env
    is not stepped.

    Parameters
    ----------
    envs : list of gymnasium.Env, or a native vector env
        Single envs, reset with ``seeds``; or an ``EHAVectorEnv`` (from
        :func:`vector_twin`) whose env ``i`` plays episode ``i``, with
        ``schedules`` the model schedule each plays.
    policy : object
        An RL agent (batched ``predict``, its recurrent state per row, no
        parameter estimate), or a batched scripted controller of ``n_envs`` rows
        (:mod:`baselines.control`): its ``theta`` (N, 6), where it has one, and
        its detector's covariance resets are recorded per row; a batched oracle
        is given the episodes' schedules.
    seeds : list of int
        One per episode.
    schedules : list of ModelSchedule, optional
        The episodes' schedules (a vector env only; single envs have theirs).

    Raises
    ------
    ValueError
        If the lengths differ, the policy keeps one parameter estimate (``theta``
        of a single controller), or a vector env comes without ``schedules``.
    """
    vector = not isinstance(envs, (list, tuple))
    n = int(envs.num_envs) if vector else len(envs)
    if len(seeds) != n or not n:
        raise ValueError(f"give one seed per env, got {n} envs and {len(seeds)} seeds")
    rows = getattr(policy, "n_envs", None)
    if rows is None and hasattr(policy, "theta"):
        raise ValueError("rollouts needs a policy without a parameter estimate")
    if rows is not None and rows != n:
        raise ValueError(f"the policy has {rows} rows for {n} envs")
    if vector and schedules is None:
        raise ValueError("a vector env's episodes need their schedules")
    has_hat = hasattr(policy, "theta")
    first, rec, steps, base = _start(envs, vector, seeds, has_hat)
    obs = first.copy()
    if hasattr(policy, "set_schedules"):  # a batched oracle: the rows' schedules
        policy.set_schedules(schedules if vector else [b.schedule for b in base])
    if hasattr(policy, "reset"):
        policy.reset()
    detector = getattr(policy, "detector", None)
    k = 0
    live = steps > 0
    length = np.zeros(n, dtype=np.int64)
    terminated = np.zeros(n, dtype=bool)
    resets: list[tuple[float, ...]] = [()] * n
    state = None
    episode_start = np.ones((n,), dtype=bool)
    while live.any():
        actions, state = policy.predict(
            obs, state=state, episode_start=episode_start, deterministic=True
        )
        if rec.th_hat is not None:  # (the ended rows keep their last estimate)
            rec.th_hat[live, k] = policy.theta[live]
        if vector:
            actions = np.asarray(actions, dtype=np.float64).reshape(n, 1)
            obs, reward, term, trunc, info = envs.step(actions)
            rec.step_all(k, actions, reward, info)
            rec.sample(slice(None), k + 1, info)
            ended = live & (term | trunc | (k + 1 >= steps))
            terminated |= ended & term
        else:
            ended = np.zeros(n, dtype=bool)
            for i in np.flatnonzero(live).tolist():
                env = envs[i]
                action = np.asarray(actions[i]).reshape(env.action_space.shape)
                o, reward, term_i, trunc_i, inf = env.step(action)
                obs[i] = o
                rec.step(i, k, action, reward, inf)
                rec.sample(i, k + 1, inf)
                terminated[i] = term_i
                ended[i] = term_i or trunc_i or k + 1 >= steps[i]
        k += 1
        for i in np.flatnonzero(ended).tolist():
            length[i] = k
            if rec.th_hat is not None:  # the estimate after the last step
                rec.th_hat[i, k] = rec.th_hat[i, k - 1]
            if detector is not None:  # (the row's events go with its next reset)
                resets[i] = tuple(float(e[2]) for e in detector.events if e[0] == i)
        live &= ~ended
        obs[~live] = first[~live]  # finite, and ignored from now on
        episode_start = ~live
    T = getattr(policy, "T", None)
    # What each row played: a vector env's `schedules` (given: checked above).
    played = cast(list[Any], schedules) if vector else base
    return [
        rec.trajectory(
            i,
            int(length[i]),
            played[i].change_times,
            base[i].dt,
            T,
            resets[i],
            terminated=bool(terminated[i]),
            seed=seeds[i],
        )  # fmt: skip
        for i in range(n)
    ]


def _start(
    envs: Any, vector: bool, seeds: list[int], has_hat: bool
) -> tuple[np.ndarray, _Recorder, np.ndarray, list[Any]]:
    """Reset the episodes of :func:`rollouts`: first observations, recorder, lengths."""
    n = len(seeds)
    if vector:
        first, info = envs.reset(seed=int(seeds[0]))
        steps = np.full(n, int(envs.max_steps))
        rec = _Recorder(n, int(steps[0]), _theta_size(info), has_hat)
        rec.sample(slice(None), 0, info)
        return first.copy(), rec, steps, [envs] * n
    starts = [env.reset(seed=seed) for env, seed in zip(envs, seeds, strict=True)]
    base = [env.unwrapped for env in envs]
    steps = np.array([int(b.max_steps) for b in base])
    rec = _Recorder(n, int(steps.max()), _theta_size(starts[0][1]), has_hat)
    for i, (_, info) in enumerate(starts):
        rec.sample(i, 0, info)
    return np.stack([o for o, _ in starts]), rec, steps, base


def _plain(env: Any) -> bool:
    """Whether ``env`` is an eha_gym env under Gymnasium's checkers only."""
    from gymnasium.wrappers import OrderEnforcing, PassiveEnvChecker

    while isinstance(env, (OrderEnforcing, PassiveEnvChecker)):
        env = env.env
    return env is env.unwrapped and hasattr(env, "config")


def seed_draws(env: Any) -> frozenset[str]:
    """What an episode of ``env`` draws from its reset seed.

    Some of ``"schedule"``, ``"reference"``, ``"noise"`` (the env's
    configuration), and ``"unknown"`` for a plant other than ARX or a wrapper
    other than Gymnasium's checkers (a fault may draw). Empty: every seed gives the
    same episode.
    """
    if not _plain(env):
        return frozenset({"unknown"})
    c = env.unwrapped.config
    out = set() if c.plant == "arx" else {"unknown"}
    if not isinstance(c.default_schedule, (ModelSchedule, PhysicalSchedule)):
        out.add("schedule")
    if c.default_reference.random:
        out.add("reference")
    if c.measurement_noise_std > 0:
        out.add("noise")
    return frozenset(out)


class _Deal:
    """A schedule callable that deals ``schedules`` in turn, whatever the ``rng``.

    A vector env's reset draws its envs' schedules in env order: env ``i`` gets the
    ``i``-th (autoresets go on dealing).
    """

    def __init__(self, schedules: list[Any]) -> None:
        self.schedules = schedules
        self.turn = 0

    def __call__(self, rng: Any) -> Any:
        out = self.schedules[self.turn % len(self.schedules)]
        self.turn += 1
        return out


def vector_twin(envs: list[Any], seeds: list[int]) -> tuple[Any, list[Any]] | None:
    """The native vector env that plays the episodes of ``envs``, and their schedules.

    Env ``i`` of it plays ``envs[i]`` reset with ``seeds[i]``, bit for bit, where the
    episodes draw nothing but their schedule (:func:`seed_draws`) and the envs
    differ in nothing but it (one env id and keyword arguments, no notification):
    the envs are reset to read their schedules, and the vector env deals env ``i``
    the ``i``-th (DESIGN.md, "Seeds": env i of the vector env is a single env where
    nothing is drawn). None where it would not play them.
    """
    import gymnasium as gym

    def settings(env: Any) -> str | None:  # the env id and keywords but schedule
        spec = env.unwrapped.spec
        if spec is None or seed_draws(env) - {"schedule"}:
            return None
        if env.unwrapped.config.notification != "none":
            return None
        kw = sorted((k, v) for k, v in spec.kwargs.items() if k != "schedule")
        return repr((spec.id, kw))

    spec = envs[0].unwrapped.spec
    first = settings(envs[0])
    if first is None or any(settings(env) != first for env in envs[1:]):
        return None
    kwargs = {k: v for k, v in spec.kwargs.items() if k != "schedule"}
    schedules = []
    for env, seed in zip(envs, seeds, strict=True):
        env.reset(seed=seed)
        schedules.append(env.unwrapped.schedule)
    deal = _Deal(schedules)
    venv = gym.make_vec(
        spec.id, num_envs=len(envs), vectorization_mode="vector_entry_point",
        schedule=deal, **kwargs,
    )  # fmt: skip
    deal.turn = 0  # (the configuration drew one to learn the orders)
    return venv, schedules


def param_error(traj: Trajectory) -> np.ndarray | None:
    """``||theta_hat - theta|| / ||theta||`` per sample (None without an estimate)."""
    if traj.theta_hat is None or traj.theta_true is None:
        return None
    d = np.linalg.norm(traj.theta_hat - traj.theta_true, axis=1)
    return d / np.linalg.norm(traj.theta_true, axis=1)


#: The parameter error below which an estimate has reconverged.
RECONVERGENCE_THRESHOLD = 0.05


def reconvergence_time(traj: Trajectory) -> list[float | None]:
    """For each change: time after it from which param_error stays below 5 %.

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
        bad = np.flatnonzero(~(pe[idx] < RECONVERGENCE_THRESHOLD))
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


#: The band of :func:`time_to_recover`: this times the oracle's tracking error, plus
#: :data:`RECOVERY_MARGIN`.
RECOVERY_RATIO = 1.1
#: The band's absolute part [m] (2.5 % of the paper's 40 mm reference step).
RECOVERY_MARGIN = 1e-3
#: The least time a loop must stay in the band, to the segment's end, to count [s].
RECOVERY_HOLD = 1.0


def time_to_recover(traj: Trajectory, oracle_error: np.ndarray) -> float | None:
    """Seconds from the first change until the loop tracks within the oracle's band.

    The band at sample k is :data:`RECOVERY_RATIO` times the oracle's tracking error
    on the same episode, ``|r(k) - y_oracle(k)|`` (``oracle_error``, one entry per
    sample), plus :data:`RECOVERY_MARGIN`. The time is that of the first sample from
    which the true tracking error ``|r(k) - y(k)|`` stays within the band up to the
    next change (or the episode's end), for at least :data:`RECOVERY_HOLD`. 0 when
    it never leaves the band; None without a change, for an episode that ended
    early, or when it is not back in the band by :data:`RECOVERY_HOLD` before the
    segment's end.
    """
    if not traj.change_times or traj.terminated:
        return None
    e = np.abs(traj.reference - traj.position)
    n = min(e.size, np.asarray(oracle_error).size)
    t = traj.time[:n]
    tc = traj.change_times[0]
    end = traj.change_times[1] if len(traj.change_times) > 1 else math.inf
    seg = np.flatnonzero((t >= tc - 1e-9) & (t < end - 1e-9))
    if seg.size == 0:
        return None
    band = RECOVERY_RATIO * np.asarray(oracle_error)[seg] + RECOVERY_MARGIN
    out = np.flatnonzero(e[seg] > band)
    if out.size == 0:
        return 0.0
    if out[-1] == seg.size - 1:
        return None
    back = float(t[seg[out[-1] + 1]])
    return back - tc if t[seg[-1]] + traj.dt - back >= RECOVERY_HOLD - 1e-9 else None


def metrics(traj: Trajectory) -> dict[str, Any]:
    """All metrics of a trajectory.

    Returns a flat dict: ``<name>`` over the whole episode, ``<name>_before`` and
    ``<name>_after`` over the windows before the first change and after the last one
    (when there is a change), ``reconvergence_time`` (first change, seconds; None
    when it never settles or there is no estimate), ``final_param_error``,
    ``detection_delay`` (:func:`detection_delay`),
    ``cost``. ``terminated`` and ``n_steps`` say whether the episode ended early
    (the benchmark's ``cost_ratio`` is :mod:`baselines.benchmark.aggregate`'s).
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
