"""Throughput cases of ``scripts/speed.py``: envs and training.

:func:`run_all` measures, in this process, each case of :data:`PARTS` with the sizes
of a :class:`SpeedConfig` into a :class:`Results` (median, min and max over the
repeats; cases of a ratio are interleaved so that the drifts of a shared machine hit
both alike); :func:`ratios` and :func:`table` turn them into the report. The floor
:func:`unwritten_observation_env` is the vector step without writing its observation.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import eha_gym  # noqa: F401

__all__ = [
    "PARTS",
    "Results",
    "SpeedConfig",
    "draw_actions",
    "ratios",
    "run_all",
    "table",
    "unwritten_observation_env",
]

_ROOT = Path(__file__).resolve().parents[1]

Case = tuple[str, Callable[[], float], dict[str, Any]]


@dataclass
class SpeedConfig:
    """Sizes of the speed measurements (the options of ``scripts/speed.py``)."""

    repeats: int = 5
    """repeats of every measurement (median, min and max are reported)"""
    n_envs: int = 8192
    """N of the vector-env measurements"""
    single_steps: int = 4000
    """steps per repeat of a single env"""
    vector_steps: int = 250
    """steps per repeat of a vector env (each steps all N envs)"""
    ppo_timesteps: int = 5120
    """timesteps of each PPO run"""
    ppo_n_envs: int = 8
    """envs of the PPO runs"""
    physical_n_envs: int = 1024
    """N of the rig's vector env (EHA-Physical-v1), against its single
    envs"""
    physical_steps: int = 300
    """steps per repeat of the single physical env (vector: 4x its env-steps / N,
    at least 10 steps)"""
    no_ppo: bool = False
    """skip the PPO measurements"""
    no_benchmark: bool = False
    """skip timing scripts/benchmark.py --quick --no-figures"""


def _fmt(x: float) -> str:
    return f"{x:.3g}" if abs(x) < 1e4 else f"{x:,.0f}"


class Results:
    """Rows ``(group, name, unit, samples)`` and skipped parts, in run order."""

    def __init__(self, echo: bool = True) -> None:
        self.rows: list[dict[str, Any]] = []
        self.skipped: list[dict[str, str]] = []
        self.echo = echo

    def add(
        self, group: str, name: str, unit: str, samples: list[float], **extra: Any
    ) -> None:
        """Record a measurement (and print its median when ``echo``)."""
        row = {
            "group": group,
            "name": name,
            "unit": unit,
            "median": statistics.median(samples),
            "min": min(samples),
            "max": max(samples),
            "samples": samples,
            **extra,
        }
        self.rows.append(row)
        if self.echo:
            print(
                f"  {group:<12} {name:<46} {_fmt(row['median']):>10} {unit}", flush=True
            )

    def skip(self, group: str, why: str) -> None:
        """Record a part that could not run, and why."""
        self.skipped.append({"group": group, "why": why})
        if self.echo:
            print(f"  {group:<12} skipped: {why}", flush=True)

    def get(self, name: str) -> float | None:
        """The median of the measurement ``name`` (None if not measured)."""
        for r in self.rows:
            if r["name"] == name:
                return float(r["median"])
        return None


def _interleaved(
    res: Results, group: str, unit: str, cases: list[Case], repeats: int
) -> None:
    """Run every case once per repeat, in turn, after one warm-up run each.

    Drifts of a shared machine then hit every figure of a ratio alike.
    """
    for _, fn, _ in cases:
        fn()
    samples: list[list[float]] = [[] for _ in cases]
    for _ in range(repeats):
        for i, (_, fn, _) in enumerate(cases):
            samples[i].append(fn())
    for (name, _, extra), got in zip(cases, samples, strict=True):
        res.add(group, name, unit, got, **extra)


# ------------------------------------------------------------------ floors
def unwritten_observation_env(num_envs: int) -> Any:
    """EHA-v0's native vector env whose observation is allocated but not written.

    Everything else of the step as it is: what the step would cost if its (N, 9)
    float64 observation were free. A floor for the random-action ratio, not an env
    (its observations are garbage).
    """
    from eha_gym.vector_env import EHAVectorEnv

    class UnwrittenObservation(EHAVectorEnv):
        def _observe(self, rk: Any) -> np.ndarray:
            return np.empty((self.observation_layout.size, self.num_envs)).T

    return UnwrittenObservation(num_envs=num_envs)


# ------------------------------------------------------------------ envs
def draw_actions(space: Any, n: int, seed: int = 0) -> list[Any]:
    """``n`` actions of ``space`` drawn ahead from a seeded generator (uniform).

    A list of one object per step for every space (ints for ``Discrete``, arrays
    of ``space.shape`` for ``MultiDiscrete`` and ``Box``, batched ones included), so
    that no env pays the harness's work in its step.
    """
    rng = np.random.default_rng(seed)
    if isinstance(space, gym.spaces.Discrete):
        return rng.integers(0, int(space.n), size=n).tolist()
    if isinstance(space, gym.spaces.MultiDiscrete):
        return list(rng.integers(0, space.nvec, size=(n, *space.shape)))
    low, high = space.low, space.high
    return list(rng.uniform(low, high, size=(n, *space.shape)).astype(space.dtype))


def _random_action_rate(env: Any, actions: Any) -> Callable[[], float]:
    """Steps/s with actions drawn ahead, reset on terminated or truncated."""

    def run() -> float:
        env.reset(seed=0)
        t0 = time.perf_counter()
        for a in actions:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()
        return len(actions) / (time.perf_counter() - t0)

    return run


def single_envs_random(cfg: SpeedConfig, res: Results) -> None:
    """Steps/s of EHA-v0 and CartPole-v1 with random actions (drawn ahead), resets."""
    cases: list[Case] = []
    for env_id in ("EHA-v0", "CartPole-v1"):
        env = gym.make(env_id)
        actions = draw_actions(env.action_space, cfg.single_steps)
        rate = _random_action_rate(env, actions)
        cases.append((f"{env_id} gym.make random actions", rate, {}))
    _interleaved(res, "random actions", "steps/s", cases, cfg.repeats)


def _vector_random_rate(envs: Any, actions: Any) -> Callable[[], float]:
    n = envs.num_envs

    def run() -> float:
        envs.reset(seed=0)
        t0 = time.perf_counter()
        for a in actions:
            envs.step(a)
        return len(actions) * n / (time.perf_counter() - t0)

    return run


def vector_envs(cfg: SpeedConfig, res: Results) -> None:
    """Env-steps/s of EHA-v0's and CartPole's vector envs at N, random actions."""
    from gymnasium.envs.classic_control.cartpole import CartPoleVectorEnv

    N = cfg.n_envs
    steps = cfg.vector_steps
    make: dict[str, Any] = dict(num_envs=N, vectorization_mode="vector_entry_point")
    envs = (
        ("EHAVectorEnv", gym.make_vec("EHA-v0", **make)),
        (
            "EHAVectorEnv float32 observations",
            gym.make_vec("EHA-v0", **make, observation_dtype=np.float32),
        ),
        ("CartPoleVectorEnv", CartPoleVectorEnv(num_envs=N)),
        ("observation unwritten (floor)", unwritten_observation_env(N)),
    )
    cases: list[Case] = []
    for name, e in envs:
        rate = _vector_random_rate(e, draw_actions(e.action_space, steps))
        cases.append((f"{name} N={N} random actions", rate, {"n_envs": N}))
    _interleaved(res, "vector env", "env-steps/s", cases, cfg.repeats)


class _StepBatchOnly:
    """The rig's vector env's kernel alone: ``hydraulics.step_batch`` of N rigs.

    The state at rest, the command of the drawn action, nothing else.
    """

    def __init__(self, num_envs: int) -> None:
        from eha_gym.core import hydraulics

        self._params = hydraulics.HydraulicParams()
        self.num_envs = num_envs
        self._step_batch = hydraulics.step_batch
        self._x0 = np.tile(hydraulics.initial_state(self._params), (num_envs, 1))

    def reset(self, seed: int | None = None) -> Any:
        """Back to rest."""
        self._x = self._x0.copy()
        return None, {}

    def step(self, actions: Any) -> Any:
        """One period of every rig."""
        u = actions[:, 0].astype(np.float64) * 10.0  # as the env: a * u_max
        self._x = self._step_batch(self._params, self._x, u)
        return self._x


def physical_vector(cfg: SpeedConfig, res: Results) -> None:
    """EHA-Physical-v1: the single env, the vector env, the kernel.

    Each runs the rig's physics compiled by numba where it is installed
    (:mod:`eha_gym.core.jit`; ``EHA_GYM_NUMBA=0`` at import for plain Python).
    """
    N = cfg.physical_n_envs
    steps = max(10, cfg.physical_steps * 4 // N)
    single = gym.make("EHA-Physical-v1")
    make: dict[str, Any] = dict(num_envs=N, vectorization_mode="vector_entry_point")
    vec = gym.make_vec("EHA-Physical-v1", **make)
    actions = draw_actions(vec.action_space, steps)
    single_actions = draw_actions(single.action_space, cfg.physical_steps)
    cases: list[Case] = [
        (
            "EHA-Physical-v1 gym.make random actions",
            _random_action_rate(single, single_actions),
            {},
        ),
        (
            f"HydraulicVectorEnv N={N} random actions",
            _vector_random_rate(vec, actions),
            {"n_envs": N},
        ),
        (
            f"hydraulics.step_batch alone (kernel) N={N}",
            _vector_random_rate(_StepBatchOnly(N), actions),
            {"n_envs": N},
        ),
    ]
    _interleaved(res, "physical", "env-steps/s", cases, cfg.repeats)


# ------------------------------------------------------------------ training
def _ppo_rate(
    make: Callable[[], Any],
    timesteps: int,
    n_steps: int,
    shares: list[float] | None = None,
) -> Callable[[], float]:
    """PPO timesteps/s of ``learn``, and the share of it spent in the envs' step.

    Each run appends to ``shares`` the percentage of ``learn``'s time spent in the
    envs' ``step`` (the rest: the policy and the learner).
    """
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class Timed(VecEnvWrapper):
        seconds = 0.0

        def reset(self) -> Any:
            return self.venv.reset()

        def step_wait(self) -> Any:
            t = time.perf_counter()
            out = self.venv.step_wait()
            Timed.seconds += time.perf_counter() - t
            return out

    def run() -> float:
        venv = Timed(make())
        Timed.seconds = 0.0
        model = PPO(
            "MlpPolicy",
            venv,
            n_steps=n_steps,
            batch_size=256,
            n_epochs=2,
            seed=0,
            device="cpu",
            verbose=0,
        )
        t0 = time.perf_counter()
        model.learn(total_timesteps=timesteps)
        wall = time.perf_counter() - t0
        if shares is not None:
            shares.append(100.0 * Timed.seconds / wall)
        venv.close()
        return float(model.num_timesteps / wall)

    return run


def ppo(cfg: SpeedConfig, res: Results) -> None:
    """PPO timesteps/s through SB3's make_vec_env (DummyVecEnv and SubprocVecEnv)."""
    if cfg.no_ppo:
        res.skip("ppo", "--no-ppo (or --quick)")
        return
    try:
        import torch
        from stable_baselines3.common.env_util import make_vec_env
    except ImportError as e:
        res.skip("ppo", f"stable-baselines3/torch not installed ({e})")
        return
    torch.set_num_threads(1)
    n = cfg.ppo_n_envs
    from stable_baselines3.common.vec_env import SubprocVecEnv

    makers: list[tuple[str, Callable[[], Any]]] = [
        (
            "PPO make_vec_env (DummyVecEnv)",
            lambda: make_vec_env("EHA-v0", n_envs=n, seed=0),
        ),
        (
            "PPO make_vec_env (SubprocVecEnv)",
            lambda: make_vec_env("EHA-v0", n_envs=n, seed=0, vec_env_cls=SubprocVecEnv),
        ),
    ]
    n_steps = 128
    settings = dict(n_envs=n, n_steps=n_steps, n_epochs=2, batch_size=256)
    shares: list[list[float]] = [[] for _ in makers]
    cases: list[Case] = [
        (name, _ppo_rate(make, cfg.ppo_timesteps, n_steps, got), settings)
        for (name, make), got in zip(makers, shares, strict=True)
    ]
    _interleaved(res, "ppo", "timesteps/s", cases, cfg.repeats)
    for (name, _), got in zip(makers, shares, strict=True):  # less the warm-up's
        res.add("ppo", f"{name}: env step share of learn()", "%", got[1:])


def benchmark_wall_time(cfg: SpeedConfig, res: Results) -> None:
    """Wall time of ``scripts/benchmark.py --quick --no-figures`` (a subprocess)."""
    if cfg.no_benchmark:
        res.skip("benchmark", "--no-benchmark (or --quick)")
        return
    script = _ROOT / "scripts" / "benchmark.py"
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, str(script), "--quick", "--no-figures", "--no-progress"]
        t0 = time.perf_counter()
        proc = subprocess.run(
            [*cmd, "--out", tmp], cwd=_ROOT, capture_output=True, text=True
        )
        wall = time.perf_counter() - t0
    if proc.returncode != 0:
        tail = proc.stderr.strip()[-300:]
        res.skip(
            "benchmark", f"scripts/benchmark.py failed (exit {proc.returncode}): {tail}"
        )
        return
    res.add(
        "benchmark",
        "benchmark.py --quick --no-figures",
        "s",
        [wall],
        command=" ".join(cmd[1:4]),
    )


#: The parts :func:`run_all` runs, in order.
PARTS: tuple[Callable[[SpeedConfig, Results], None], ...] = (
    single_envs_random,
    vector_envs,
    physical_vector,
    ppo,
    benchmark_wall_time,
)


def run_all(cfg: SpeedConfig) -> Results:
    """Every part of :data:`PARTS` with the sizes of ``cfg``."""
    res = Results()
    for part in PARTS:
        part(cfg, res)
    return res


# ------------------------------------------------------------------ report
def _ratio_specs(cfg: SpeedConfig) -> list[tuple[str, str, str]]:
    """(label, numerator, denominator) of every ratio of the report."""
    specs = []
    for env_id in ("EHA-v0", "EHA-Physical-v1"):
        specs.append(
            (
                f"{env_id} / CartPole-v1, single, random actions",
                f"{env_id} gym.make random actions",
                "CartPole-v1 gym.make random actions",
            )
        )
    N = cfg.n_envs
    for name in (
        "EHAVectorEnv",
        "EHAVectorEnv float32 observations",
        "observation unwritten (floor)",
    ):
        specs.append(
            (
                f"{name} / CartPoleVectorEnv, N={N}, random actions",
                f"{name} N={N} random actions",
                f"CartPoleVectorEnv N={N} random actions",
            )
        )
    P = cfg.physical_n_envs
    for name in ("HydraulicVectorEnv", "hydraulics.step_batch alone (kernel)"):
        row = f"{name} N={P}" + (" random actions" if "Vector" in name else "")
        label = f"{name} / EHA-Physical-v1 single, N={P}, per env-step"
        specs.append((label, row, "EHA-Physical-v1 gym.make random actions"))
    specs.append(
        (
            "PPO SubprocVecEnv / make_vec_env",
            "PPO make_vec_env (SubprocVecEnv)",
            "PPO make_vec_env (DummyVecEnv)",
        )
    )
    return specs


def ratios(res: Results, cfg: SpeedConfig) -> list[tuple[str, float]]:
    """Ratios of medians measured in the same run (those whose parts both ran)."""
    out = []
    for label, num, den in _ratio_specs(cfg):
        a, b = res.get(num), res.get(den)
        if a is not None and b is not None and b > 0:
            out.append((label, a / b))
    return out


def table(
    res: Results, rat: list[tuple[str, float]], groups: Sequence[str] | None = None
) -> str:
    """Markdown: the measurements (median, min, max), the skipped parts, ratios.

    ``groups``: the measurement groups to list (default every one); the ratios are
    always all there.
    """
    lines = [
        "| group | measurement | median | min | max | unit |",
        "|---|---|---:|---:|---:|---|",
    ]
    for r in res.rows:
        if groups is not None and r["group"] not in groups:
            continue
        cells = [_fmt(r[k]) for k in ("median", "min", "max")]
        lines.append(
            f"| {r['group']} | {r['name']} | " + " | ".join(cells) + f" | {r['unit']} |"
        )
    for s in res.skipped:
        lines.append(f"| {s['group']} | skipped: {s['why']} | | | | |")
    lines += ["", "| ratio (medians, same run) | value |", "|---|---:|"]
    lines += [f"| {label} | {v:.3g} |" for label, v in rat]
    return "\n".join(lines)
