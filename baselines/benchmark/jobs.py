"""The benchmark's job model: scenarios, controllers, one job -> one row.

A job is a pure, picklable description ``(kind, controller, scenario, seed)``; running
it gives one row of the results schema (:data:`ROW_FIELDS`). ``kind`` is ``"episode"``
(a controller on an episode) or ``"optimum"`` (the clairvoyant bound of that
episode). Backends (serial, a local process pool, Ray;
:mod:`baselines.common.backends`) only decide where jobs run, never what they
return, so every backend writes the same rows. :func:`plan_jobs` lists the jobs of a
run; :mod:`baselines.benchmark.runner` runs them into a resumable log. They run in
batches (:func:`batch_jobs`, :func:`run_batch`): an agent's episodes step together,
one batched forward pass a step, and give the rows :func:`run_job` gives, to the bit.
"""

from __future__ import annotations

import functools
import json
import math
import re
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from baselines.common.scenarios import (
    FAULT_SCENARIOS,
    MPC_PREVIEW,
    NONLINEAR_SCENARIOS,
    SCENARIOS,
    check_scenario,
    make_env,
)

__all__ = [
    "SCENARIOS",
    "SCRIPTED_CONTROLLERS",
    "BatchResult",
    "Job",
    "batch_jobs",
    "run_batch",
    "scripted_rollouts",
    "run_job",
    "run_jobs",
    "make_env",
    "make_controller",
    "discover_agents",
    "ROW_FIELDS",
    "MPC_PREVIEW",
    "agent_fits",
    "agent_group",
    "agent_name",
    "agent_notification",
    "agent_train_seed",
    "check_agent",
    "plan_jobs",
    "resolve_controllers",
    "resolve_scenarios",
    "row_as_dict",
    "scenario_notification",
]


@functools.cache
def offline_model(scenario: str) -> Any:
    """The design model of a scenario (None: H; the nonlinear plant: identified)."""
    if scenario in NONLINEAR_SCENARIOS:
        from baselines.identification import identify_offline_model

        env_id, kwargs = SCENARIOS[scenario]
        return identify_offline_model(env_id, seed=0, **kwargs)
    return None


def scenario_notification(scenario: str) -> str:
    """The change-notification level a scenario's observations carry.

    >>> scenario_notification("random"), scenario_notification("random_parameters")
    ('none', 'parameters')
    """
    return str(SCENARIOS[scenario][1].get("notification", "none"))


@functools.cache
def agent_notification(path: str | Path) -> str:
    """The notification level an agent was trained with (its ``metadata.json``).

    ``"none"`` when the checkpoint has no metadata beside it or it names none.
    Read once per checkpoint (``plan_jobs`` asks for every scenario).
    """
    meta = Path(path).with_name("metadata.json")
    if not meta.is_file():
        return "none"
    kwargs = json.loads(meta.read_text()).get("env_kwargs") or {}
    return str(kwargs.get("notification", "none"))


def agent_fits(path: str | Path, scenario: str) -> bool:
    """Whether an agent's observations are a scenario's (the same notification).

    An agent trained with the parameters observed cannot act on an episode that
    does not show them, and the other way round: such pairs are not planned.
    """
    return agent_notification(path) == scenario_notification(scenario)


def applicable(controller: str, scenario: str) -> bool:
    """Whether a controller (or the bound) can run on a scenario."""
    if scenario in NONLINEAR_SCENARIOS:
        return controller not in ("oracle_mpc", "oracle_mpc_preview", "clairvoyant")
    return True


def _tuned_kwargs() -> dict[str, Any]:
    from baselines.control.tuning import TUNED_ANTI_WINDUP, TUNED_T

    return {"T": np.array(TUNED_T), "anti_windup": np.array(TUNED_ANTI_WINDUP)}


def _fixed(env: Any, design_model: Any = None, **kw: Any) -> Any:
    from baselines.control.fixed import FixedPolePlacementController

    return FixedPolePlacementController(design_model, env=env, **kw)


def _stc(env: Any, design_model: Any = None, **kw: Any) -> Any:
    from baselines.control.self_tuning import SelfTuningController

    return SelfTuningController(design_model, env=env, **kw)


def _oracle(env: Any, design_model: Any = None, **kw: Any) -> Any:
    from baselines.control.fixed import OracleController

    return OracleController(env=env, **kw)  # knows the plant: no design model


def _mpc(env: Any, design_model: Any = None) -> Any:
    from baselines.optimal import OracleMPCController

    return OracleMPCController(env=env, horizon=MPC_PREVIEW)


def _tuned(factory: Callable[..., Any]) -> Callable[..., Any]:
    """``factory`` with baselines.control.tuning's T and anti-windup."""

    def make(env: Any, design_model: Any = None) -> Any:
        return factory(env, design_model, **_tuned_kwargs())

    return make


PREVIEW_CONTROLLERS = frozenset({"oracle_mpc_preview"})


#: name -> ``factory(env, design_model=None)``. ``design_model`` is the model the
#: fixed and self-tuning controllers start from (None: the paper's H; see
#: :func:`offline_model`); the oracles and the MPC read the true plant from the env.
#: "_tuned" variants use baselines.control.tuning's T with anti-windup.
SCRIPTED_CONTROLLERS: dict[str, Callable[..., Any]] = {
    "fixed": _fixed,
    "self_tuning": _stc,
    "oracle": _oracle,
    "fixed_tuned": _tuned(_fixed),
    "self_tuning_tuned": _tuned(_stc),
    "oracle_tuned": _tuned(_oracle),
    "oracle_mpc": _mpc,
    "oracle_mpc_preview": _mpc,
}

ROW_FIELDS = (
    "kind",
    "controller",
    "scenario",
    "seed",
    "cost",
    "rmse",
    "rmse_before",
    "rmse_after",
    "mf_rmse",
    "mf_rmse_before",
    "mf_rmse_after",
    "iae",
    "max_abs_error",
    "u_rms",
    "u_tv",
    "saturation_fraction",
    "reconvergence_time",
    "final_param_error",
    "n_resets",
    "cost_after",
    "detection_delay",
    "time_to_recover",
    "terminated",
    "n_steps",
    "wall_time",
    "error",
)


#: An agent's name for one training seed: ``<group>_seed<k>`` (its checkpoint lies in
#: ``models/<group>/seed<k>/``).
_SEED_SUFFIX = re.compile(r"_seed(\d+)$")


def discover_agents(models_dir: str | Path = "models") -> dict[str, str]:
    """Committed RL checkpoints: ``{name: path}``.

    ``<group>/seed<k>/best_model.zip`` (one training seed of an agent) is named
    ``<group>_seed<k>``; ``<name>/best_model.zip`` (a single run) ``<name>``.
    """
    root = Path(models_dir)
    if not root.is_dir():
        return {}
    found = sorted(root.glob("*/best_model.zip")) + sorted(
        root.glob("*/seed*/best_model.zip")
    )
    agents = {agent_name(p): str(p) for p in found}
    return dict(sorted(agents.items(), key=lambda kv: _natural(kv[0])))


def _natural(name: str) -> tuple[str, int]:
    m = _SEED_SUFFIX.search(name)
    return (name[: m.start()], int(m.group(1))) if m else (name, -1)


def agent_group(name: str) -> str:
    """The agent a training seed belongs to: ``name`` without ``_seed<k>``.

    >>> agent_group("ppo_eha_v0_seed3"), agent_group("self_tuning")
    ('ppo_eha_v0', 'self_tuning')
    """
    return _SEED_SUFFIX.sub("", name)


def agent_train_seed(name: str) -> int | None:
    """The training seed in an agent's name (None without ``_seed<k>``).

    >>> agent_train_seed("ppo_eha_v0_seed3"), agent_train_seed("fixed")
    (3, None)
    """
    m = _SEED_SUFFIX.search(name)
    return int(m.group(1)) if m else None


def make_controller(
    name: str,
    env: Any,
    agents: dict[str, str] | None = None,
    *,
    scenario: str | None = None,
) -> Any:
    """A scripted controller or a loaded RL agent, by name.

    Parameters
    ----------
    name : str
        A key of :data:`SCRIPTED_CONTROLLERS` or of ``agents``.
    env : gymnasium.Env
        The env it will control (from :func:`make_env`).
    agents : dict of str to str, optional
        Agent name -> checkpoint path.
    scenario : str, optional
        The scenario of ``env``: the fixed and self-tuning controllers start from
        its design model (:func:`offline_model`; None, the default, and every
        linear scenario: the paper's H).
    """
    if name in SCRIPTED_CONTROLLERS:
        design_model = offline_model(scenario) if scenario else None
        return SCRIPTED_CONTROLLERS[name](env, design_model)
    if agents and name in agents:
        agent = _load_agent(agents[name])
        agent.check_env(env)
        return agent
    known = sorted(SCRIPTED_CONTROLLERS) + sorted(agents or {})
    raise ValueError(f"unknown controller {name!r}; expected one of {known}")


@functools.lru_cache(maxsize=64)
def _load_agent(path: str) -> Any:
    """A checkpoint, loaded once per worker process, its rows exact.

    The agent is stateless (a recurrent policy's state travels through
    ``predict``), so sharing it between episodes is safe; with
    :meth:`~baselines.rl.Agent.exact_rows` an episode's row is the same whether it
    runs alone or in a batch.
    """
    from baselines.rl import load_agent

    return load_agent(path).exact_rows()


def agent_name(path: str | Path) -> str:
    """The controller name of a checkpoint.

    ``.../<group>/seed<k>/best_model.zip`` gives ``<group>_seed<k>``,
    ``.../<name>/best_model.zip`` gives ``<name>``, ``.../<name>.zip`` ``<name>``.

    >>> agent_name("models/ppo_eha_v0/seed2/best_model.zip")
    'ppo_eha_v0_seed2'
    """
    p = Path(path)
    if p.name != "best_model.zip":
        return p.stem
    if re.fullmatch(r"seed\d+", p.parent.name):
        return f"{p.parent.parent.name}_{p.parent.name}"
    return p.parent.name


def resolve_scenarios(scenarios: Iterable[str], *, faults: bool = False) -> list[str]:
    """The scenarios to run: ``scenarios`` (checked), plus the faults if asked.

    Raises
    ------
    ValueError
        Naming an unknown scenario and the known ones.
    """
    out = list(dict.fromkeys(scenarios))
    if faults:
        out += [s for s in FAULT_SCENARIOS if s not in out]
    for s in out:
        check_scenario(s)
    return out


def resolve_controllers(
    controllers: Iterable[str] | None, agents: dict[str, str]
) -> list[str]:
    """The controllers to run (default: every scripted controller, then ``agents``).

    Raises
    ------
    ValueError
        Naming an unknown controller and the known ones.
    """
    known = list(SCRIPTED_CONTROLLERS) + list(agents)
    out = list(dict.fromkeys(controllers)) if controllers else known
    for c in out:
        if c not in known:
            raise ValueError(
                f"unknown controller {c!r}; expected one of "
                f"{sorted(SCRIPTED_CONTROLLERS) + sorted(agents)}"
            )
    return out


def check_agent(name: str, path: str) -> None:
    """Check a checkpoint's files, so that a broken one fails before any job runs.

    Without loading it (no torch in the main process): the RL extra is installed,
    the zip is whole (its members' checksums) and holds SB3's ``data`` and
    ``policy.pth``, and the observation statistics beside it are readable. A
    checkpoint that passes and still cannot load fails in its jobs' rows.

    Raises
    ------
    ImportError
        Naming the ``rl`` extra when stable-baselines3 is missing.
    ValueError
        Naming the checkpoint and what is wrong with it.
    """
    import importlib.util
    import zipfile

    if importlib.util.find_spec("stable_baselines3") is None:
        raise ImportError(
            f"agent {name!r} needs the RL extra: pip install 'eha-gym[rl]'"
        )
    try:
        with zipfile.ZipFile(path) as z:
            broken = z.testzip()
            missing = sorted({"data", "policy.pth"} - set(z.namelist()))
        stats = Path(path).parent / "obs_statistics.npz"
        if stats.is_file():
            with np.load(stats, allow_pickle=False) as f:
                if f["mean"].shape != f["var"].shape:
                    raise ValueError(f"{stats.name}: mean and var differ in shape")
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as e:
        raise ValueError(
            f"cannot load checkpoint {path!r} for agent {name!r}: {e}"
        ) from e
    if broken or missing:
        what = f"member {broken!r} is corrupt" if broken else f"no {missing}"
        raise ValueError(f"cannot load checkpoint {path!r} for agent {name!r}: {what}")


#: The (scenario, seed) whose episodes keep their arrays for the figures.
TRAJECTORY_OF = ("paper", 0)


def plan_jobs(
    scenarios: Iterable[str],
    controllers: Iterable[str],
    seeds: int,
    agents: dict[str, str] | None = None,
    agent_seeds: int | None = None,
) -> list[Job]:
    """Every job of a benchmark run, in the order of its results files.

    The clairvoyant bound of each (scenario, seed) first, then each controller on
    each scenario and seed, skipping the pairs :func:`applicable` rules out. RL
    agents (the keys of ``agents``) run on the first ``agent_seeds`` episodes
    (default ``seeds``): an agent group of several training seeds already gives
    seeds x episodes samples. The episodes of :data:`TRAJECTORY_OF` keep their arrays
    for the figures (of an agent group, its first training seed only).
    """
    scenarios, controllers = list(scenarios), list(controllers)
    agents = agents or {}
    n_agent = seeds if agent_seeds is None else agent_seeds
    if n_agent < 1:
        raise ValueError(f"agent_seeds must be >= 1, got {n_agent}")
    jobs = [
        Job("optimum", "clairvoyant", s, seed)
        for s in scenarios
        for seed in range(max(seeds, n_agent if agents else 0))
        if applicable("clairvoyant", s)
    ]
    first_seed: dict[str, str] = {}
    for c in controllers:
        first_seed.setdefault(agent_group(c), c)
    for s in scenarios:
        for c in controllers:
            if not applicable(c, s) or (c in agents and not agent_fits(agents[c], s)):
                continue
            n = n_agent if c in agents else seeds
            drawn = first_seed[agent_group(c)] == c
            for seed in range(n):
                keep = drawn and (s, seed) == TRAJECTORY_OF
                jobs.append(Job("episode", c, s, seed, agents.get(c), keep))
    return jobs


@dataclass(frozen=True)
class Job:
    """One unit of benchmark work; picklable, and its own identity in results files."""

    kind: str
    controller: str
    scenario: str
    seed: int
    agent_path: str | None = None
    keep_trajectory: bool = False

    @property
    def key(self) -> tuple[str, str, str, int]:
        """Identity of the row it produces (used by --resume)."""
        return (self.kind, self.controller, self.scenario, self.seed)


@dataclass
class JobResult:
    """A row, and optionally the episode's arrays for figures."""

    row: dict[str, Any]
    trajectory: dict[str, Any] | None = field(default=None)


def _clean(v: Any) -> Any:
    if isinstance(v, (np.floating, np.integer, np.bool_)):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def run_job(job: Job) -> JobResult:
    """Run one job and return its row (never raises: a failure is an ``error`` row)."""
    t0 = time.perf_counter()
    row = _new_row(job)
    traj_out = None
    try:
        _limit_threads()
        if job.kind == "optimum":
            from baselines.optimal import clairvoyant_optimum

            clean = "paper" if job.scenario in FAULT_SCENARIOS else job.scenario
            sol = clairvoyant_optimum(make_env(clean), seed=job.seed)
            row["cost"] = float(sol.cost)
        elif job.kind == "episode":
            from baselines.evaluation import rollout

            env = make_env(job.scenario, mpc=job.controller in PREVIEW_CONTROLLERS)
            agents = {job.controller: job.agent_path} if job.agent_path else None
            policy = make_controller(job.controller, env, agents, scenario=job.scenario)
            _limit_threads()
            traj_out = _episode_row(job, rollout(env, policy, seed=job.seed), row)
        else:
            raise ValueError(f"unknown job kind {job.kind!r}")
    except Exception as e:  # reported in the row, the other jobs go on
        row["error"] = f"{type(e).__name__}: {e}\n{traceback.format_exc(limit=6)}"
    row["wall_time"] = time.perf_counter() - t0
    return JobResult(row, traj_out)


@functools.lru_cache(maxsize=256)
def _oracle_error(scenario: str, seed: int) -> np.ndarray:
    """The oracle's tracking error ``|r - y|`` per sample of one episode (cached)."""
    from baselines.evaluation import rollout

    env = make_env(scenario)
    traj = rollout(env, make_controller("oracle", env, scenario=scenario), seed=seed)
    return np.abs(traj.reference - traj.position)


def _new_row(job: Job) -> dict[str, Any]:
    row: dict[str, Any] = {k: None for k in ROW_FIELDS}
    row.update(
        kind=job.kind, controller=job.controller, scenario=job.scenario, seed=job.seed
    )
    return row


def _episode_row(job: Job, traj: Any, row: dict[str, Any]) -> dict[str, Any] | None:
    """Fill ``row`` with the metrics of ``traj``; the arrays the figures keep."""
    from baselines.evaluation import metrics

    m = metrics(traj)
    for k in ROW_FIELDS:
        if k in m:
            row[k] = _clean(m[k])
    if traj.change_times and job.scenario in SCENARIOS:
        from baselines.evaluation import time_to_recover

        band = _oracle_error(job.scenario, job.seed)
        row["time_to_recover"] = _clean(time_to_recover(traj, band))
    if not job.keep_trajectory:
        return None
    return {
        "time": traj.time,
        "reference": traj.reference,
        "position": traj.position,
        "voltage": traj.voltage,
        "theta_hat": traj.theta_hat,
        "theta_true": traj.theta_true,
        "change_times": traj.change_times,
        "reset_times": traj.reset_times,
    }


def batch_jobs(jobs: Iterable[Job]) -> list[tuple[Job, ...]]:
    """The jobs grouped for :func:`run_batch`, in the order of their first job.

    The episodes of one agent (a checkpoint), on every scenario, form one batch:
    they step together, one batched forward pass a step
    (:func:`baselines.evaluation.rollouts`), and the checkpoint is loaded once for
    them all. The episodes of a
    scripted controller on a scenario form one batch (its batched twin steps them
    together), and so do the bounds of a scenario.
    """
    out: list[list[Job]] = []
    groups: dict[tuple[Any, ...], list[Job]] = {}
    for j in jobs:
        key = (j.kind, j.controller, j.agent_path or j.scenario)
        if key not in groups:
            groups[key] = []
            out.append(groups[key])
        groups[key].append(j)
    return [tuple(b) for b in out]


@dataclass
class BatchResult:
    """The results of a batch's jobs, in its order."""

    results: list[JobResult]

    @property
    def row(self) -> dict[str, Any]:
        """A row with an error if one has (what the backends' retries look at)."""
        rows = [r.row for r in self.results]
        return next((r for r in rows if r.get("error")), rows[0] if rows else {})


@functools.cache
def _draws_nothing(scenario: str, mpc: bool) -> bool:
    from baselines.evaluation import seed_draws

    return not seed_draws(make_env(scenario, mpc=mpc))


def _episode_of(job: Job) -> tuple[str, int | None]:
    """The episode a job plays: every seed of a scenario that draws nothing is one."""
    mpc = job.controller in PREVIEW_CONTROLLERS
    scenario = (
        "paper"
        if job.kind == "optimum" and job.scenario in FAULT_SCENARIOS
        else job.scenario
    )
    if scenario in SCENARIOS and _draws_nothing(scenario, mpc):
        return (scenario, None)
    return (scenario, job.seed)


def run_batch(batch: tuple[Job, ...]) -> BatchResult:
    """Run a batch of :func:`batch_jobs` (never raises).

    Each row is, to the bit, the one :func:`run_job` gives. The jobs of one
    episode (the seeds of a scenario whose episodes draw nothing from the seed:
    ``paper``, ``printed``) run it once and share its row. The episodes left step
    together where they can (an agent's: its layers run a batch row by row,
    :meth:`baselines.rl.Agent.exact_rows`; a scripted controller's:
    :func:`scripted_rollouts`), the others one by one; a row's ``wall_time`` is the
    batch's time over its jobs. Should the batch fail, its episodes run one by one,
    each with its own row or error.
    """
    t0 = time.perf_counter()
    groups: dict[tuple[str, int | None], list[Job]] = {}
    for j in batch:
        groups.setdefault(_episode_of(j), []).append(j)
    # The job that keeps its arrays plays the episode of its group.
    played = [next((j for j in g if j.keep_trajectory), g[0]) for g in groups.values()]
    try:
        _limit_threads()
        results = _run_together(played) if len(played) > 1 else None
    except Exception:  # one by one: each failure in its own row
        results = None
    if results is None:
        results = [run_job(j) for j in played]
    share = (time.perf_counter() - t0) / len(batch)
    out = {}
    for job, res, g in zip(played, results, groups.values(), strict=True):
        for j in g:
            row = {**res.row, "seed": j.seed, "wall_time": share}
            out[j] = JobResult(row, res.trajectory if j is job else None)
    return BatchResult([out[j] for j in batch])


def _run_together(batch: list[Job]) -> list[JobResult] | None:
    """The episodes of ``batch`` stepped together; None where they cannot be."""
    from baselines.evaluation import rollouts, vector_twin

    first = batch[0]
    if first.kind != "episode":
        return None
    envs = [make_env(j.scenario) for j in batch]
    seeds = [j.seed for j in batch]
    trajs: list[Any] | None  # None: the controller has no batched twin
    if first.agent_path is not None:
        agents = {first.controller: first.agent_path}
        policy = make_controller(first.controller, envs[0], agents)
        for env in envs[1:]:
            policy.check_env(env)
        _limit_threads()
        vector = vector_twin(envs, seeds)
        if vector is None:
            trajs = rollouts(envs, policy, seeds)
        else:
            trajs = rollouts(vector[0], policy, seeds, schedules=vector[1])
    else:
        if first.controller in PREVIEW_CONTROLLERS:
            return None
        ctrl = make_controller(first.controller, envs[0], scenario=first.scenario)
        trajs = scripted_rollouts(envs, ctrl, seeds)
        if trajs is None:
            return None
    rows = [_new_row(j) for j in batch]
    kept = [_episode_row(j, t, r) for j, t, r in zip(batch, trajs, rows, strict=True)]
    return [JobResult(r, t) for r, t in zip(rows, kept, strict=True)]


def scripted_rollouts(
    envs: list[Any], controller: Any, seeds: list[int]
) -> list[Any] | None:
    """The episodes of ``envs`` under copies of ``controller``, stepped together.

    Episode ``i`` is :func:`baselines.evaluation.rollout` of ``envs[i]`` with
    ``seeds[i]`` under a fresh copy of ``controller`` (a scripted controller built
    on ``envs[0]``), to the bit: its batched twin (:mod:`baselines.control`, the same
    settings) runs the rows, on the native vector env where it plays the episodes
    (:func:`baselines.evaluation.vector_twin`), else on ``envs`` in lockstep. None
    where the controller has no batched twin, the twin refuses its options, or
    integral action is on (the twins' 6x6 solves round otherwise).
    """
    from baselines.control.fixed import FixedPolePlacementController, OracleController
    from baselines.control.self_tuning import SelfTuningController
    from baselines.evaluation import rollouts, vector_twin

    twins = (FixedPolePlacementController, OracleController, SelfTuningController)
    if not isinstance(controller, twins) or controller.integral:
        return None
    try:  # the twin of the same settings (baselines.control.policy's hook)
        twin = controller._make_batched(len(envs))
    except ValueError:  # an option only the single controller has
        return None
    vector = vector_twin(envs, seeds)
    if vector is None:
        return rollouts(envs, twin, seeds)
    return rollouts(vector[0], twin, seeds, schedules=vector[1])


def _limit_threads() -> None:
    # Two processes on two cores: one torch thread each (only where torch is loaded:
    # importing it costs a worker ~1 s).
    import sys

    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(1)


def run_jobs(
    jobs: Iterable[Job],
    backend: str = "process",
    workers: int | None = None,
    address: str | None = None,
) -> Iterator[tuple[Job, JobResult]]:
    """Run jobs on a backend, yielding ``(job, result)`` as each finishes.

    The jobs run in batches (:func:`batch_jobs`: an agent's episodes together),
    yielded job by job; a batch with an error row is retried once.
    ``backend`` is ``"serial"``, ``"process"`` (a local process pool, default
    ``os.cpu_count()`` workers) or ``"ray"`` (Ray tasks on the cluster at
    ``address``, default a local one); see :mod:`baselines.common.backends`. A job
    whose worker died on both attempts gets a row with the error.
    """
    from baselines.common.backends import run_batches

    def failed(job: Job, error: str) -> JobResult:
        return JobResult({**_new_row(job), "error": error})

    yield from run_batches(
        batch_jobs(jobs), run_batch, failed, backend, workers, address
    )


def row_as_dict(job: Job, res: JobResult) -> dict[str, Any]:
    """The row with its job's identity (for JSON lines)."""
    out = dict(res.row)
    out.update(asdict(job))
    out.pop("keep_trajectory", None)
    return out
