"""The seeded stress suite: families of plant changes, one job -> one row, the summary.

A *family* draws one episode from a seed (``family + seed -> episode``,
deterministic): the model schedule, the sensor noise and the env that plays it. Every
episode uses the default reference of ``EHA-v0``, the 10-50 mm square wave with a 5 s
period, whose level changes at the samples ``k = 50 m`` (every 2.5 s). ``H`` and
``H'`` are the paper's models (``eha_gym.paper_models()``, sign-consistent reading);
``alpha`` and ``kappa`` below are drawn uniformly.

Families (:data:`FAMILIES`, the descriptions are the specification):

``gain_b``
    H -> (A_H, kappa B_H) at 25 s, kappa in [0.4, 1.6] (a B-gain change alone).
``gain_ab``
    H -> (A_H', kappa B_H) at 25 s, kappa in [0.4, 1.6] (the paper's A change and a
    B-gain change).
``at_step``
    H -> the EHA-Random-v0 change (A_H + alpha (A_H' - A_H), kappa B_H; alpha in
    [-1, 1.5], kappa in [0.4, 1.6]) at a reference step: change sample 50 m, m in
    {2, ..., 18} (t = 5.0, 7.5, ..., 45.0 s).
``between_steps``
    the same change between reference steps: change sample 50 m + d, m in
    {2, ..., 17}, d in {10, ..., 40} (at least 0.5 s from every reference step;
    t in [5.5, 44.5] s).
``two_changes``, ``three_changes``
    2 or 3 changes at samples in [100, 900] (5-45 s), at least 100 samples (5 s)
    apart; each new plant an independent EHA-Random-v0 change of H.
``plant_stable``, ``plant_unstable``
    H -> another third-order plant at 25 s with poles p1, p2, p3: the slow pole p1
    in [0.98, 0.9995] (stable, near-integrators included) or in [1.0, 1.005]
    (mildly unstable: at most +0.1 rad/s); (p2, p3) with probability 1/2 real, p2 in
    [0.6, 0.85] and p3 in [0, 0.3] (H: 0.7185, 0.1249), else a complex pair of
    radius in [0.5, 0.85] and angle in [0.05, 0.5] rad. B has H's zeros and is
    scaled so that the gain without the slow pole, ``B(1) / ((1 - p2)(1 - p3))``,
    is kappa times H's, kappa in [0.4, 1.6].
``noise``
    the paper's episode (H -> H' at 25 s) with sensor noise of std sigma in
    [0, 200] um.
``random``
    ``EHA-Random-v0`` itself, ``reset(seed=seed)``.

Rig families (:data:`RIG_FAMILIES`, on ``EHA-Physical-v1``, the nonlinear rig of
:mod:`eha_gym.core.hydraulics`, with its registered 50 um sensor noise and its
55-95 mm square wave; not in the default run, see ``docs/STRESS.md``):

``rig``
    ``EHA-Physical-v1``'s own episode: the supply drops 40 -> 25 bar at 25 s.
``rig_<name>`` for each ``name`` of
:data:`eha_gym.core.hydraulics.SCENARIO_FAMILIES` (supply_pressure_drop,
entrained_air, seal_wear, load_mass, valve_wear, pump_flow_loss)
    nominal parameters -> the family's changed parameters at sample k in [200, 800]
    (t = 10-40 s), each changed field moved linearly by a severity s in [0.5, 1]
    of the documented change: ``p0 + s (p1 - p0)`` (s = 1: the family of
    ``docs/PHYSICAL.md``). ``rig_pump_flow_loss`` always takes the full change
    (s = 1): the pump's flow limit is a threshold the loop reaches only near the
    full change (docs/PHYSICAL.md).

The fixed and self-tuning controllers on the rig start from its offline
identification (:func:`baselines.benchmark.jobs.offline_model` of
``physical_v1``: the commissioned rig, seed 0); the oracle reads the reference ARX
model of the parameters in force (``info["theta"]``).

A job (:class:`StressJob`) runs one controller or agent on one episode and gives
one row (:func:`run_stress_job`; :func:`run_stress_batch` a (family, controller)
together): the *post-change cost*, whether the episode was lost and the plants
drawn. :func:`baselines.benchmark.stress_summary.summarize` pairs the rows with the
oracle of the same desired polynomial and gives the tables of ``docs/STRESS.md``.
"""

from __future__ import annotations

import math
import time
import traceback
import zlib
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from baselines.control.presets import PRESETS
from eha_gym.core.models import ARXModel, ModelSchedule, paper_models

__all__ = [
    "CONTROLLERS",
    "DEFAULT_CONTROLLERS",
    "EXTRA_CONTROLLERS",
    "build_jobs",
    "ARX_FAMILIES",
    "FAMILIES",
    "RIG_FAMILIES",
    "Episode",
    "Family",
    "StressJob",
    "batch_stress_jobs",
    "design_model",
    "draw_episode",
    "known_controllers",
    "make_env",
    "post_change_cost",
    "run_stress_batch",
    "run_stress_job",
    "run_logged",
    "run_stress_jobs",
    "row_key",
]

_DT = 0.05
_H, _H2 = paper_models("sign-consistent")
_H_FAST = sorted(_H.poles().real)[:2]  # 0.1249, 0.7185
_H_FAST_GAIN = float(np.prod([1.0 - p for p in _H_FAST]))


@dataclass(frozen=True)
class Episode:
    """One drawn episode of a family.

    Attributes
    ----------
    family : str
        The family's name.
    seed : int
        The seed it was drawn from (also the env's ``reset`` seed).
    env_id : str
        ``"EHA-v0"``, ``"EHA-Random-v0"`` (then ``schedule`` is None: the env
        draws it) or ``"EHA-Physical-v1"`` (then ``schedule`` is None, the env's
        default episode, or a tuple of ``(time, HydraulicParams, ramp)``).
    schedule : ModelSchedule, tuple or None
        The plants and their start times [s].
    noise_std : float
        Sensor noise std [m].
    """

    family: str
    seed: int
    env_id: str
    schedule: ModelSchedule | tuple[tuple[float, Any, float], ...] | None
    noise_std: float = 0.0
    severity: float | None = None


@dataclass(frozen=True)
class Family:
    """A named rule ``rng -> (schedule, noise std)`` with its one-line description."""

    description: str
    draw: Callable[[np.random.Generator], tuple[Any, float]]
    env_id: str = "EHA-v0"


def _at(*plants: tuple[int, ARXModel]) -> ModelSchedule:
    """H from 0 s, then each ``(change sample, model)``."""
    return ModelSchedule(((0.0, _H), *((k * _DT, m) for k, m in plants)))


def _kappa(rng: np.random.Generator) -> float:
    return float(rng.uniform(0.4, 1.6))


def _random_change(rng: np.random.Generator) -> ARXModel:
    """The EHA-Random-v0 law: ``A_H + alpha (A_H' - A_H)``, ``kappa B_H``."""
    alpha = float(rng.uniform(-1.0, 1.5))
    kappa = _kappa(rng)
    return ARXModel(_H.A + alpha * (_H2.A - _H.A), kappa * _H.B, _DT, "random change")


def _change_samples(rng: np.random.Generator, n: int) -> list[int]:
    """``n`` sorted change samples in [100, 900], at least 100 apart (rejection)."""
    while True:
        ks = sorted(int(k) for k in rng.integers(100, 901, size=n))
        if all(b - a >= 100 for a, b in zip(ks[:-1], ks[1:], strict=True)):
            return ks


def _other_plant(rng: np.random.Generator, slow: tuple[float, float]) -> ARXModel:
    p1 = float(rng.uniform(*slow))
    if rng.uniform() < 0.5:
        fast = np.array([rng.uniform(0.6, 0.85), rng.uniform(0.0, 0.3)], complex)
    else:
        radius, angle = rng.uniform(0.5, 0.85), rng.uniform(0.05, 0.5)
        fast = radius * np.exp(1j * angle * np.array([1.0, -1.0]))
    A = np.poly(np.r_[p1, fast]).real
    fast_gain = float(np.prod(1.0 - fast).real)
    B = _H.B * _kappa(rng) * fast_gain / _H_FAST_GAIN
    return ARXModel(A, B, _DT, "other plant")


def _noiseless(schedule: ModelSchedule) -> tuple[ModelSchedule, float]:
    return schedule, 0.0


FAMILIES: dict[str, Family] = {
    "gain_b": Family(
        "H -> (A_H, kappa B_H) at 25 s, kappa in [0.4, 1.6]",
        lambda rng: _noiseless(_at((500, _H.with_gain(_kappa(rng))))),
    ),
    "gain_ab": Family(
        "H -> (A_H', kappa B_H) at 25 s, kappa in [0.4, 1.6]",
        lambda rng: _noiseless(_at((500, _H2.with_gain(_kappa(rng))))),
    ),
    "at_step": Family(
        "H -> EHA-Random-v0 change at a reference step: t = 2.5 m s, m in {2..18}",
        lambda rng: _noiseless(
            _at((50 * int(rng.integers(2, 19)), _random_change(rng)))
        ),
    ),
    "between_steps": Family(
        "H -> EHA-Random-v0 change between steps: sample 50 m + d, m in {2..17}, "
        "d in {10..40} (>= 0.5 s from a step)",
        lambda rng: _noiseless(
            _at(
                (
                    50 * int(rng.integers(2, 18)) + int(rng.integers(10, 41)),
                    _random_change(rng),
                )
            )
        ),
    ),
    "two_changes": Family(
        "2 EHA-Random-v0 changes of H at samples in [100, 900], >= 100 apart",
        lambda rng: _noiseless(
            _at(*((k, _random_change(rng)) for k in _change_samples(rng, 2)))
        ),
    ),
    "three_changes": Family(
        "3 EHA-Random-v0 changes of H at samples in [100, 900], >= 100 apart",
        lambda rng: _noiseless(
            _at(*((k, _random_change(rng)) for k in _change_samples(rng, 3)))
        ),
    ),
    "plant_stable": Family(
        "H -> other plant at 25 s, slow pole in [0.98, 0.9995]",
        lambda rng: _noiseless(_at((500, _other_plant(rng, (0.98, 0.9995))))),
    ),
    "plant_unstable": Family(
        "H -> other plant at 25 s, slow pole in [1.0, 1.005]",
        lambda rng: _noiseless(_at((500, _other_plant(rng, (1.0, 1.005))))),
    ),
    "noise": Family(
        "H -> H' at 25 s, sensor noise std in [0, 200] um",
        lambda rng: (_at((500, _H2)), float(rng.uniform(0.0, 200e-6))),
    ),
    "random": Family(
        "EHA-Random-v0, reset(seed=seed)", lambda rng: (None, 0.0), "EHA-Random-v0"
    ),
}


#: The stress families on the ARX plants (``EHA-v0``, ``EHA-Random-v0``).
ARX_FAMILIES: tuple[str, ...] = tuple(FAMILIES)

_RIG = "EHA-Physical-v1"
_RIG_NOISE = 5e-5  # EHA-Physical-v1's registered sensor noise [m]


def _rig_change(
    name: str, full_only: bool
) -> Callable[[np.random.Generator], tuple[Any, float]]:
    """The draw of ``rig_<name>``: change sample, severity, changed parameters."""

    def draw(rng: np.random.Generator) -> tuple[Any, float]:
        from dataclasses import fields, replace

        from eha_gym.core.hydraulics import SCENARIO_FAMILIES, HydraulicParams

        k = int(rng.integers(200, 801))
        s = 1.0 if full_only else float(rng.uniform(0.5, 1.0))
        p0 = HydraulicParams()
        p1 = SCENARIO_FAMILIES[name][1](p0)
        moved = {
            f.name: getattr(p0, f.name)
            + s * (getattr(p1, f.name) - getattr(p0, f.name))
            for f in fields(p0)
            if getattr(p1, f.name) != getattr(p0, f.name)
        }
        return ((0.0, p0, 0.0), (k * _DT, replace(p0, **moved), 0.0)), s

    return draw


def _rig_families() -> dict[str, Family]:
    from eha_gym.core.hydraulics import SCENARIO_FAMILIES

    out = {
        "rig": Family(
            "EHA-Physical-v1's episode: supply 40 -> 25 bar at 25 s",
            lambda rng: (None, 1.0),
            _RIG,
        )
    }
    for name, (desc, _) in SCENARIO_FAMILIES.items():
        full = name == "pump_flow_loss"
        out[f"rig_{name}"] = Family(
            f"{desc} at sample k in [200, 800]"
            + (" (full change)" if full else ", severity s in [0.5, 1]"),
            _rig_change(name, full),
            _RIG,
        )
    return out


#: The stress families on the rig ``EHA-Physical-v1`` (module docstring).
RIG_FAMILIES: tuple[str, ...] = tuple(_rig_families())
FAMILIES.update(_rig_families())


def draw_episode(family: str, seed: int) -> Episode:
    """The episode of ``family`` drawn from ``seed`` (deterministic).

    Parameters
    ----------
    family : str
        A key of :data:`FAMILIES`.
    seed : int
        A non-negative integer. The family's generator is seeded with ``(seed,
        crc32(family))``, so families draw independently for the same seed.

    Raises
    ------
    ValueError
        For an unknown family or a seed that is not a non-negative integer.
    """
    if family not in FAMILIES:
        raise ValueError(f"unknown family {family!r}; expected one of {list(FAMILIES)}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    fam = FAMILIES[family]
    rng = np.random.default_rng([int(seed), zlib.crc32(family.encode())])
    schedule, noise = fam.draw(rng)
    if fam.env_id == _RIG:  # the rig's draw gives the severity; its noise is fixed
        return Episode(family, int(seed), _RIG, schedule, _RIG_NOISE, noise)
    return Episode(family, int(seed), fam.env_id, schedule, noise)


def make_env(episode: Episode) -> Any:
    """The gymnasium env that plays ``episode`` (reset with ``seed=episode.seed``)."""
    import gymnasium as gym

    import eha_gym  # noqa: F401  (registers the ids)

    if episode.schedule is None:
        return gym.make(episode.env_id, measurement_noise_std=episode.noise_std)
    return gym.make(
        episode.env_id,
        schedule=episode.schedule,
        measurement_noise_std=episode.noise_std,
    )


def design_model(episode: Episode) -> Any:
    """The model the fixed and self-tuning controllers of ``episode`` start from.

    None (the paper's H) on the ARX plants; on the rig its offline identification
    (:func:`baselines.benchmark.jobs.offline_model` of ``"physical_v1"``: the rig as
    commissioned, the same for every rig episode).
    """
    if episode.env_id != _RIG:
        return None
    from baselines.benchmark.jobs import offline_model

    return offline_model("physical_v1")


def post_change_cost(traj: Any) -> float:
    """The cost of a trajectory from its first change to its end.

    The env's per-step costs (info["cost"]) summed over the steps that produce
    the samples at or after the first change, the termination charge included; NaN
    if the episode has no change or ended before it.
    """
    from baselines.evaluation import window_metrics

    if not traj.change_times:
        return math.nan
    return float(window_metrics(traj, traj.change_times[0])["cost"])


#: Samples after each change that the settled cost leaves out (1 s at 20 Hz).
SETTLE_SAMPLES = 20


def settled_cost(traj: Any, skip: int = SETTLE_SAMPLES) -> float:
    """:func:`post_change_cost` without the ``skip`` samples from each change on.

    What remains once each change's transient is over: the steps whose sample lies
    at or after the first change, except those within ``skip`` samples of any
    change (NaN as :func:`post_change_cost`).
    """
    if not traj.change_times:
        return math.nan
    t = traj.time
    keep = t >= traj.change_times[0] - 1e-9
    for tc in traj.change_times:
        keep &= ~((t >= tc - 1e-9) & (t < tc + skip * traj.dt - 1e-9))
    keep[0] = False  # y(0) is no step's result
    steps = keep[1:]  # step k produced sample k+1
    return float(np.sum(traj.step_cost[steps[: traj.step_cost.size]]))


def _oracle_delayed(delay: int) -> Callable[..., Any]:
    def make(env: Any, design_model: Any = None) -> Any:
        from baselines.control.fixed import OracleController

        return OracleController(env=env, delay=delay)  # knows the plant, d late

    return make


def _self_tuning_preset(name: str) -> Callable[..., Any]:
    def make(env: Any, design_model: Any = None) -> Any:
        from baselines.control.self_tuning import SelfTuningController

        return SelfTuningController.preset(name, design_model, env=env)

    return make


#: Controllers of the stress suite beyond the benchmark's: ``self_tuning_<name>`` for
#: every preset of :data:`baselines.control.presets.PRESETS` (``self_tuning`` is the
#: default, the supervisor), and ``oracle_delay<d>`` (d = 1, 2, 3, 5, 6), the oracle
#: using each new plant's design d samples after the change (``OracleController``):
#: what a controller that learns of the change that late, and then knows the new
#: plant exactly, reaches.
EXTRA_CONTROLLERS: dict[str, Callable[..., Any]] = {
    **{f"oracle_delay{d}": _oracle_delayed(d) for d in (1, 2, 3, 5, 6)},
    **{f"self_tuning_{name}": _self_tuning_preset(name) for name in PRESETS},
}


def _factory(name: str) -> Callable[..., Any]:
    from baselines.benchmark.jobs import SCRIPTED_CONTROLLERS

    return EXTRA_CONTROLLERS.get(name) or SCRIPTED_CONTROLLERS[name]


def _controllers() -> tuple[str, ...]:
    from baselines.benchmark.jobs import PREVIEW_CONTROLLERS, SCRIPTED_CONTROLLERS

    names = [n for n in SCRIPTED_CONTROLLERS if n not in PREVIEW_CONTROLLERS]
    return (*names, *EXTRA_CONTROLLERS)


#: Controllers a job may run (the benchmark's scripted ones without reference preview).
CONTROLLERS: tuple[str, ...] = _controllers()

#: The controllers of the default run (the ``_tuned`` ones on request: run time).
DEFAULT_CONTROLLERS: tuple[str, ...] = (
    "fixed",
    "self_tuning",
    "oracle",
    "oracle_delay6",
)


@dataclass(frozen=True)
class StressJob:
    """One (controller, family, seed): picklable, and the identity of its row."""

    controller: str
    family: str
    seed: int
    agent: str | None = None
    """The checkpoint of an RL agent named ``controller`` (None: a scripted one)."""

    @property
    def key(self) -> tuple[str, str, int]:
        """``(family, controller, seed)``, the row's identity (for ``--resume``)."""
        return (self.family, self.controller, self.seed)


def _as_float(x: float) -> float | None:
    return x if math.isfinite(x) else None


def _make(job: StressJob, env: Any, episode: Episode) -> Any:
    """The job's controller on ``env``: a scripted one, or its agent's checkpoint."""
    if job.agent is not None:
        from baselines.benchmark.jobs import make_controller

        return make_controller(job.controller, env, {job.controller: job.agent})
    if job.controller not in CONTROLLERS:
        raise ValueError(
            f"unknown controller {job.controller!r}; expected one of {CONTROLLERS}"
        )
    return _factory(job.controller)(env, design_model(episode))


def agent_fits(path: str, family: str) -> bool:
    """Whether an agent was trained on the family's plant (rig or ARX), untold."""
    import json

    meta = json.loads((Path(path).parent / "metadata.json").read_text())
    rig = meta.get("env_id") == _RIG
    told = (meta.get("env_kwargs") or {}).get("notification", "none") != "none"
    return rig == (family in RIG_FAMILIES) and not told


def known_controllers(models_dir: str | Path) -> list[str]:
    """:data:`CONTROLLERS` and the agents of ``models_dir`` by group or seed."""
    from baselines.benchmark.jobs import agent_group, discover_agents

    agents = discover_agents(models_dir)
    return [*CONTROLLERS, *sorted({agent_group(n) for n in agents} | set(agents))]


def build_jobs(
    controllers: Sequence[str],
    families: Sequence[str],
    seeds: Iterable[int],
    models_dir: str | Path = "models",
) -> list[StressJob]:
    """The jobs of a run: controllers x families x seeds, seed-major.

    Scripted controllers (:data:`CONTROLLERS`) and agents of ``models_dir`` by
    group or seed, each agent on the families it fits (:func:`agent_fits`).
    """
    from baselines.benchmark.jobs import agent_group, discover_agents

    agents = discover_agents(models_dir)
    players = {
        c: [(c, None)] if c in CONTROLLERS
        else [(n, p) for n, p in agents.items() if c in (n, agent_group(n))]
        for c in controllers
    }  # fmt: skip
    return [
        StressJob(name, f, s, path)
        for s in seeds
        for f in families
        for c in controllers
        for name, path in players[c]
        if path is None or agent_fits(path, f)
    ]


def _episode_row(episode: Episode, traj: Any) -> dict[str, Any]:
    """The row's measurements of ``episode``'s trajectory."""
    samples = [int(math.ceil(t / traj.dt - 1e-9)) for t in traj.change_times]
    assert traj.theta_true is not None
    return {
        "post_change_cost": _as_float(post_change_cost(traj)),
        "settled_cost": _as_float(settled_cost(traj)),
        "cost": traj.cost,
        "lost": traj.terminated,
        "lost_at": float(traj.time[-1]) if traj.terminated else None,
        "change_times": list(traj.change_times),
        "plants": [
            traj.theta_true[k].tolist() if k < traj.theta_true.shape[0] else None
            for k in samples
        ],
        "noise_std": episode.noise_std,
        "severity": episode.severity,
        "n_steps": traj.n_steps,
    }


def _new_row(job: StressJob) -> dict[str, Any]:
    return {"family": job.family, "controller": job.controller, "seed": job.seed}


def _error(e: Exception) -> str:
    return f"{type(e).__name__}: {e}\n{traceback.format_exc(limit=6)}"


def run_stress_job(job: StressJob) -> dict[str, Any]:
    """Run one job; its row (never raises: a failure is a row with ``error``).

    Row keys: ``family``, ``controller``, ``seed``, ``post_change_cost`` (None when
    the episode ended before its first change), ``cost`` (whole episode), ``lost``,
    ``lost_at`` [s], ``change_times`` [s], ``plants`` (theta in force from each
    change), ``noise_std`` [m], ``severity`` (rig families; else None),
    ``n_steps``, ``wall_time`` [s], ``error``.
    """
    from baselines.evaluation import rollout

    t0 = time.perf_counter()
    row = _new_row(job)
    try:
        episode = draw_episode(job.family, job.seed)
        env = make_env(episode)
        ctrl = _make(job, env, episode)
        row.update(_episode_row(episode, rollout(env, ctrl, seed=job.seed)))
        row["error"] = None
    except Exception as e:  # reported in the row; the other jobs go on
        row["error"] = _error(e)
    row["wall_time"] = time.perf_counter() - t0
    return row


def batch_stress_jobs(jobs: Iterable[StressJob]) -> list[tuple[StressJob, ...]]:
    """The jobs grouped by (family, controller), in the order of their first job."""
    groups: dict[tuple[str, str], list[StressJob]] = {}
    for j in jobs:
        groups.setdefault((j.family, j.controller), []).append(j)
    return [tuple(g) for g in groups.values()]


def run_stress_batch(batch: tuple[StressJob, ...]) -> Any:
    """The rows of a batch of one (family, controller) (never raises).

    Each row is, to the bit, the one :func:`run_stress_job` gives: the controller's
    batched twin steps the seeds' episodes together
    (:func:`baselines.benchmark.jobs.scripted_rollouts`: on one native vector env
    where it plays them, else on their envs in lockstep), a row's ``wall_time`` the
    batch's time over its jobs. A controller without a twin for its options, or a
    batch that fails, runs its jobs one by one. Returns a
    :class:`baselines.benchmark.jobs.BatchResult` of the rows.
    """
    from baselines.benchmark.jobs import BatchResult, JobResult, scripted_rollouts

    t0 = time.perf_counter()
    try:
        first = batch[0]
        episodes = [draw_episode(j.family, j.seed) for j in batch]
        envs = [make_env(e) for e in episodes]
        ctrl = _make(first, envs[0], episodes[0])
        trajs = None
        if first.agent is not None:  # one batched predict a step
            from baselines.evaluation import rollouts

            trajs = rollouts(envs, ctrl.exact_rows(), [j.seed for j in batch])
        elif len(batch) > 1:
            trajs = scripted_rollouts(envs, ctrl, [j.seed for j in batch])
    except Exception:  # one by one: each failure in its own row
        trajs = None
    if trajs is None:
        return BatchResult([JobResult(run_stress_job(j)) for j in batch])
    share = (time.perf_counter() - t0) / len(batch)
    rows = [
        {**_new_row(j), **_episode_row(e, t), "error": None, "wall_time": share}
        for j, e, t in zip(batch, episodes, trajs, strict=True)
    ]
    return BatchResult([JobResult(r) for r in rows])


def run_stress_jobs(
    jobs: Iterable[StressJob],
    backend: str = "process",
    workers: int | None = None,
    address: str | None = None,
    run_batch: Callable[[tuple[StressJob, ...]], Any] = run_stress_batch,
) -> Iterator[dict[str, Any]]:
    """Yield the rows of ``jobs`` as their batches finish.

    The jobs run in batches (:func:`batch_stress_jobs`, ``run_batch``: a module that
    adds families wraps :func:`run_stress_batch`, so workers import it) on a backend
    of :func:`baselines.common.backends.run` (a batch with an error row is retried
    once; one that raised twice gives its jobs rows with its ``error``).
    """
    from baselines.benchmark.jobs import JobResult
    from baselines.common.backends import run_batches

    def failed(job: StressJob, error: str) -> Any:
        return JobResult({**_new_row(job), "error": error})

    batches = batch_stress_jobs(jobs)
    for _, res in run_batches(batches, run_batch, failed, backend, workers, address):
        yield res.row


def row_key(row: dict[str, Any]) -> tuple[str, str, int]:
    """A row's identity, the :attr:`StressJob.key` of its job."""
    return (row["family"], row["controller"], int(row["seed"]))


def run_logged(
    jobs: Sequence[StressJob],
    log: Path,
    options: Any,
    show_progress: bool,
    run_batch: Callable[[tuple[StressJob, ...]], Any] = run_stress_batch,
) -> tuple[list[dict[str, Any]], int]:
    """Run the jobs without a row in the log ``log``, appending each row as it comes.

    ``options`` is a script's :class:`baselines.cli.BackendOptions` (``resume``
    keeps the finished rows of ``log``, :func:`baselines.cli.pending`). Returns the
    row of every job that has one, in the order of ``jobs`` (the errors also go to
    stderr), and how many jobs ran.
    """
    import sys

    from baselines import cli

    done, todo = cli.pending(log, jobs, row_key, options.resume)
    rows = dict(done)
    with log.open("a") as f, cli.progress(len(todo), enabled=show_progress) as bar:
        for row in run_stress_jobs(todo, options.backend, options.workers,
                                   options.address, run_batch):  # fmt: skip
            cli.append_jsonl(f, row)
            rows[row_key(row)] = row
            bar.update(1)
    chosen = [rows[j.key] for j in jobs if j.key in rows]
    for r in chosen:
        if r.get("error"):
            print(f"error in {row_key(r)}: {r['error']}", file=sys.stderr)
    return chosen, len(todo)
