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
drawn. :func:`summarize` pairs the rows with the oracle of the same desired
polynomial and gives the table of ``docs/STRESS.md``.
"""

from __future__ import annotations

import math
import statistics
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
    "NOTES",
    "RIG_NOTES",
    "design_model",
    "doc_section",
    "draw_episode",
    "make_env",
    "post_change_cost",
    "ratios",
    "render_gap_table",
    "render_table",
    "run_stress_batch",
    "run_stress_job",
    "run_stress_jobs",
    "summarize",
    "write_doc_section",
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
DEFAULT_CONTROLLERS: tuple[str, ...] = ("fixed", "self_tuning", "oracle")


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


def _check_controller(name: str) -> None:
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; expected one of {CONTROLLERS}")


def _make(job: StressJob, env: Any, episode: Episode) -> Any:
    """The job's controller on ``env``: a scripted one, or its agent's checkpoint."""
    if job.agent is not None:
        from baselines.benchmark.jobs import make_controller

        return make_controller(job.controller, env, {job.controller: job.agent})
    _check_controller(job.controller)
    return _factory(job.controller)(env, design_model(episode))


def agent_fits(path: str, family: str) -> bool:
    """Whether an agent was trained on the family's plant (rig or ARX), untold."""
    import json

    meta = json.loads((Path(path).parent / "metadata.json").read_text())
    rig = meta.get("env_id") == _RIG
    told = (meta.get("env_kwargs") or {}).get("notification", "none") != "none"
    return rig == (family in RIG_FAMILIES) and not told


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
    from baselines.common.backends import JobFailure, run

    stream = run(batch_stress_jobs(jobs), run_batch, backend, workers, address,
                 retries=1)  # fmt: skip
    for batch, res in stream:
        if isinstance(res, JobFailure):
            for job in batch:
                yield {**_new_row(job), "error": str(res)}
            continue
        yield from (r.row for r in res.results)


def _partner(controller: str, base: str) -> str:
    """The ``base`` controller ("oracle", "fixed") of the same desired polynomial."""
    return f"{base}_tuned" if controller.endswith("_tuned") else base


def ratios(rows: Sequence[dict[str, Any]]) -> list[float | None]:
    """Each row's post-change cost over that of the oracle with the same T.

    The partner is ``oracle`` (``oracle_tuned`` for ``*_tuned`` controllers) on the
    same family and seed; None where it is missing or either cost is undefined.
    """
    cost = {
        (r["family"], r["controller"], r["seed"]): r.get("post_change_cost")
        for r in rows
    }
    out: list[float | None] = []
    for r in rows:
        mine = r.get("post_change_cost")
        ref = cost.get((r["family"], _partner(r["controller"], "oracle"), r["seed"]))
        out.append(mine / ref if mine is not None and ref else None)
    return out


def summarize(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One entry per (family, controller), in the order first seen.

    Keys: ``family``, ``controller``, ``seeds``, ``within_1_1`` and ``within_1_2``
    (shares of seeds with a ratio at most 1.1 and 1.2), ``median_ratio``,
    ``worst_ratio`` and ``worst_seed``, ``lost``, ``lost_oracle_survives``,
    ``lost_fixed_survives`` (against the partner of the same T); against the
    fixed controller of the same T on the same seeds: ``mean_ratio`` (mean ratio to
    the oracle), ``gap_closed`` (``(m_fixed - m) / (m_fixed - 1)`` with ``m`` the
    mean ratio to the oracle over the seeds both have; 1: the oracle's cost, 0:
    the fixed controller's; None if ``m_fixed <= 1``: the oracle is no better than
    the fixed controller, no gap to close), ``mean_vs_fixed`` (mean of
    the per-seed post-change cost over the fixed controller's), ``worst_vs_fixed``
    and ``worst_vs_fixed_seed``, ``worse_than_fixed`` (seeds above
    :data:`TARGET_VS_FIXED` times the fixed cost).
    """
    rows = [r for r in rows if not r.get("error")]
    groups: dict[tuple[str, str], list[tuple[dict[str, Any], float | None]]] = {}
    from baselines.benchmark.jobs import agent_group

    for r, q in zip(rows, ratios(rows), strict=True):  # an agent's seeds pooled
        groups.setdefault((r["family"], agent_group(r["controller"])), []).append(
            (r, q)
        )
    out = []
    for (family, ctrl), members in groups.items():
        qs = [(q, r["seed"]) for r, q in members if q is not None]
        worst = max(qs, key=lambda x: x[0], default=(None, None))  # first worst seed
        survivors = {
            base: {
                r["seed"]
                for r in rows
                if (r["family"], r["controller"]) == (family, _partner(ctrl, base))
                and not r["lost"]
            }
            for base in ("oracle", "fixed")
        }

        out.append(
            {
                "family": family,
                "controller": ctrl,
                "seeds": len(members),
                "within_1_1": _share([q for q, _ in qs], 1.1),
                "within_1_2": _share([q for q, _ in qs], 1.2),
                "median_ratio": statistics.median(q for q, _ in qs) if qs else None,
                "worst_ratio": worst[0],
                "worst_seed": worst[1],
                "lost": sum(bool(r["lost"]) for r, _ in members),
                "lost_oracle_survives": _lost_in(members, survivors["oracle"]),
                "lost_fixed_survives": _lost_in(members, survivors["fixed"]),
                **_against_fixed(family, ctrl, members, rows, qs),
            }
        )
    return out


#: The target of the rig families (issue 13): at least this share of the gap
#: between the fixed controller and the oracle closed ...
TARGET_GAP_CLOSED = 0.5
#: ... and never more than this factor of the fixed controller's post-change cost.
TARGET_VS_FIXED = 1.01


def _against_fixed(
    family: str,
    ctrl: str,
    members: list[tuple[dict[str, Any], float | None]],
    rows: Sequence[dict[str, Any]],
    qs: list[tuple[float, int]],
) -> dict[str, Any]:
    """Mean ratio, share of the fixed-oracle gap closed, cost against fixed's."""
    fixed_name = _partner(ctrl, "fixed")
    fixed = {
        r["seed"]: r.get("post_change_cost")
        for r in rows
        if (r["family"], r["controller"]) == (family, fixed_name)
    }
    fixed_q = {
        r["seed"]: q
        for r, q in zip(rows, ratios(rows), strict=True)
        if (r["family"], r["controller"]) == (family, fixed_name) and q is not None
    }
    paired = [(q, fixed_q[seed], seed) for q, seed in qs if seed in fixed_q]
    vs = [
        (r["post_change_cost"] / fixed[r["seed"]], r["seed"])
        for r, _ in members
        if r.get("post_change_cost") is not None and fixed.get(r["seed"])
    ]
    mean_q = statistics.fmean(q for q, _, _ in paired) if paired else None
    mean_fixed = statistics.fmean(f for _, f, _ in paired) if paired else None
    gap = None
    if mean_q is not None and mean_fixed is not None and mean_fixed > 1.0:
        gap = (mean_fixed - mean_q) / (mean_fixed - 1.0)
    worst = max(vs, key=lambda x: x[0], default=(None, None))
    return {
        "mean_ratio": statistics.fmean(q for q, _ in qs) if qs else None,
        "gap_closed": gap,
        "mean_vs_fixed": statistics.fmean(v for v, _ in vs) if vs else None,
        "worst_vs_fixed": worst[0],
        "worst_vs_fixed_seed": worst[1],
        "worse_than_fixed": sum(v > TARGET_VS_FIXED for v, _ in vs),
    }


def _lost_in(members: list[tuple[dict[str, Any], Any]], seeds: set[int]) -> int:
    return sum(bool(r["lost"]) and r["seed"] in seeds for r, _ in members)


def _share(qs: list[float], level: float) -> float | None:
    return sum(q <= level for q in qs) / len(qs) if qs else None


def _fmt(v: Any, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def render_table(summary: Sequence[dict[str, Any]]) -> str:
    """The summary as a Markdown table (ratios to the oracle of the same T)."""
    head = (
        "| family | controller | seeds | <= 1.1x | <= 1.2x | median | worst (seed) "
        "| lost | lost, oracle survives | lost, fixed survives |\n"
        "|---|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = [
        f"| {s['family']} | {s['controller']} | {s['seeds']} "
        f"| {_fmt(s['within_1_1'], '.0%')} | {_fmt(s['within_1_2'], '.0%')} "
        f"| {_fmt(s['median_ratio'], '.4g')} "
        f"| {_fmt(s['worst_ratio'], '.4g')} ({_fmt(s['worst_seed'], 'd')}) "
        f"| {s['lost']} | {s['lost_oracle_survives']} | {s['lost_fixed_survives']} |"
        for s in summary
    ]
    return head + "\n".join(lines) + "\n"


def render_gap_table(summary: Sequence[dict[str, Any]]) -> str:
    """The summary against the fixed controller, with the target's verdict.

    Target (issue 13's rig target): ``gap_closed >= TARGET_GAP_CLOSED`` (where
    there is a gap: ``gap_closed`` None passes) and the cost never above
    ``TARGET_VS_FIXED`` times the fixed controller's, read per family
    (``mean_vs_fixed``) and per seed (``worse_than_fixed == 0``). The fixed and
    oracle rows have no verdict.
    """
    head = (
        "| family | controller | mean ratio | gap closed | mean vs fixed "
        "| seeds > 1.01x fixed | worst vs fixed (seed) | target: family | "
        "target: every seed |\n|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = []
    for s in summary:
        if (
            _partner(s["controller"], "oracle") == s["controller"]
            or _partner(s["controller"], "fixed") == s["controller"]
        ):
            verdict = ("", "")
        else:
            ok = (
                (s["gap_closed"] is None or s["gap_closed"] >= TARGET_GAP_CLOSED)
                and s["mean_vs_fixed"] is not None
                and s["mean_vs_fixed"] <= TARGET_VS_FIXED
            )
            verdict = (
                "met" if ok else "missed",
                "met" if ok and s["worse_than_fixed"] == 0 else "missed",
            )
        lines.append(
            f"| {s['family']} | {s['controller']} "
            f"| {_fmt(s['mean_ratio'], '.4g')} | {_fmt(s['gap_closed'], '.0%')} "
            f"| {_fmt(s['mean_vs_fixed'], '.4g')} | {s['worse_than_fixed']} "
            f"| {_fmt(s['worst_vs_fixed'], '.4g')} "
            f"({_fmt(s['worst_vs_fixed_seed'], 'd')}) | {verdict[0]} | {verdict[1]} |"
        )
    return head + "\n".join(lines) + "\n"


#: The rig section's notes of ``docs/STRESS.md`` (``scripts/stress.py --doc``).
#: The definitions under the stress tables (scripts/stress.py's --doc sections).
NOTES = """\
Post-change cost: the env's per-step costs (info["cost"]) summed over the steps
whose sample lies at or after the first change, the termination charge included.
Ratio: post-change cost over that of the oracle with the same desired polynomial
(`oracle`; `oracle_tuned` for `*_tuned`), same family and seed. Lost: terminated at
the safety bound; "lost, oracle survives" and "lost, fixed survives" count the lost
episodes whose partner of the same T (`oracle`/`fixed`, or their `_tuned` variants)
was not lost. The default reference steps at every 2.5 s (samples 50 m): "at a step"
puts the first sample of the new plant on a step sample, "between steps" at least 10
samples (0.5 s) from every step. The families in full are in the docstring of
`baselines/benchmark/stress.py`. `oracle_delay<d>`: the oracle that uses each new
plant's design only d samples after the change (`OracleController(delay=d)`): the
oracle's pole placement when it learns of each change d samples late and then knows
the new plant exactly. An RL agent's row (`ppo_eha_v0`: models/ppo_eha_v0/)
pools its training seeds: its "seeds" are episodes x training seeds, its lost counts
are episodes.
"""


RIG_NOTES = """\
The rig families run on `EHA-Physical-v1` (the nonlinear rig of
`eha_gym.core.hydraulics`, 50 um sensor noise, the 55-95 mm square wave). The
fixed and self-tuning controllers start from the rig's offline identification (the
commissioned rig, seed 0); the oracle uses the reference ARX model of the
parameters in force (`info["theta"]`), so it is the certainty-equivalence design
on the best linear model, not a bound: on a family whose change the linear model
hardly sees, fixed and self-tuning may beat it. Gap closed: `(m_fixed - m) /
(m_fixed - 1)` with `m` the mean ratio to the oracle over the seeds (1: the
oracle's cost; 0: the fixed controller's). Mean vs fixed: the mean over the seeds
of the post-change cost over the fixed controller's; seeds > 1.01x fixed counts the
seeds above 1.01 times it. Target (issue 13): gap closed >= 50 % and never more
than 1 % worse than fixed, read per family (mean vs fixed <= 1.01) and per seed
(no seed above 1.01x).
"""


def doc_section(families: Iterable[str]) -> str | None:
    """The docs/STRESS.md section of a run's families: "arx", "rig" (None: mixed)."""
    rig = {f in RIG_FAMILIES for f in families}
    return None if len(rig) != 1 else ("rig" if rig == {True} else "arx")


def _marker(section: str, end: bool = False) -> str:
    return f"<!-- {'END' if end else 'BEGIN'} stress section: {section} -->"


def write_doc_section(path: str, section: str, text: str) -> None:
    """Put ``text`` into the section ``section`` of the page ``path``.

    The section lies between its markers: replaced where the page has them,
    appended where it has not (a new page: the section alone).
    """
    from baselines.cli import atomic_write_text

    begin, end = _marker(section), _marker(section, end=True)
    block = f"{begin}\n{text}{end}\n"
    page = Path(path).read_text() if Path(path).exists() else ""
    if begin in page and end in page:
        i, j = page.index(begin), page.index(end) + len(end) + 1
        page = page[:i] + block + page[j:]
    else:
        page = (page + "\n" if page else "") + block
    atomic_write_text(path, page)
