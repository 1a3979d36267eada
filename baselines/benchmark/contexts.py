"""Context sets (CARL's protocol): how agents generalise to changes never seen.

A *context* is one episode's plant change of ``EHA-Random-v0``
(:class:`eha_gym.core.models.RandomChangeSampler`): H changes once, at time ``t``,
to ``A' = A_H + alpha (A_H' - A_H)``, ``B' = kappa B_H``. The shipped EHA-Random-v0
agents were trained on the sampler's ranges, the *training context set*; a context
set here is the same law with its own ranges and its own seeds
(:data:`CONTEXT_SETS`, the specification):

``train``
    the sampler's ranges: alpha in [-1, 1.5], kappa in [0.4, 1.6], t in [10, 40] s;
    seeds: the training envs' first resets (``TRAIN_SEED_OFFSET + 1000 s + i``,
    run seeds s = 0-9). Not evaluated by default: it is the set the agents saw.
``interpolation``
    the training ranges on fresh seeds 20000-20999 (never a training, validation
    or test seed of the RL protocol): contexts like those of training, episodes
    never seen.
``alpha_low``, ``alpha_high``
    alpha in [-2, -1) (the opposite of the paper's A change, up to twice the
    training's largest) or (1.5, 2.5] (a larger A change in the paper's
    direction: the slow pole moves further outside the unit circle), kappa and t
    in the training ranges; seeds 21000-21999, 22000-22999.
``gain_low``, ``gain_high``
    kappa in [0.25, 0.4) or (1.6, 2.0], alpha and t in the training ranges; seeds
    23000-23999, 24000-24999.
``early``, ``late``
    t in [3, 9.95] s or [40.05, 47] s (the sample grid just outside [10, 40]: the
    time is rounded to a 0.05 s sample), alpha and kappa in the training ranges;
    seeds 25000-25999, 26000-26999.

Every extrapolation set moves one axis out of the training range and keeps the
other two in it. The oracle (the pole placement on the true plant) keeps the loop
on every set (no episode lost on the first 100 seeds of each; ``docs/CONTEXTS.md``).

A job (:class:`ContextJob`) plays one controller or agent on one episode of a set and
gives one row (:func:`run_context_batch`: the seeds of a (set, controller) step
together, by :func:`baselines.benchmark.jobs.scripted_rollouts` for a scripted
controller, :func:`baselines.evaluation.rollouts` with
:meth:`baselines.rl.Agent.exact_rows` for an agent, the rows the single rollouts
give). :func:`summarize` scores the rows as the benchmark does
(:func:`baselines.benchmark.aggregate.score_matrix`: training seeds x episodes;
IQM with stratified-bootstrap 95 % intervals and the probability of improvement of
:mod:`baselines.common.intervals`).
"""

from __future__ import annotations

import gzip
import io
import json
import math
import time
import traceback
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from eha_gym.core.models import RandomChangeSampler, paper_models

__all__ = [
    "AGENT_ENV",
    "CONTEXT_SETS",
    "CONTROLLERS",
    "DEFAULT_CONTROLLERS",
    "EVALUATED_SETS",
    "ROW_COLUMNS",
    "TABLES_BEGIN",
    "TABLES_END",
    "TRAINING_RANGES",
    "ContextJob",
    "ContextSet",
    "agent_groups",
    "build_jobs",
    "context_set",
    "read_rows",
    "render_page",
    "render_tables",
    "run_context_batch",
    "run_context_jobs",
    "set_seeds",
    "sets_table",
    "summarize",
    "write_rows",
]

#: The env the agents were trained on and every context set plays.
AGENT_ENV = "EHA-Random-v0"

_DEFAULT = RandomChangeSampler()
#: The training ranges: RandomChangeSampler's defaults (EHA-Random-v0's sampler).
TRAINING_RANGES: dict[str, tuple[float, float]] = {
    "alpha": _DEFAULT.alpha_range,
    "gain": _DEFAULT.gain_range,
    "change_time": _DEFAULT.change_time_range,
}

_KINDS = ("train", "interpolation", "extrapolation")


@dataclass(frozen=True)
class ContextSet:
    """A named set of contexts: the sampler's ranges and the seeds of its episodes.

    Attributes
    ----------
    name : str
        The set's name (a key of :data:`CONTEXT_SETS`).
    kind : str
        ``"train"``, ``"interpolation"`` or ``"extrapolation"``.
    axis : str or None
        The axis an extrapolation set moves out of the training range (``"alpha"``,
        ``"gain"``, ``"change_time"``); None otherwise.
    alpha_range, gain_range, change_time_range : (float, float)
        The ranges of the set's draws (:class:`RandomChangeSampler`'s).
    seeds : range
        The reset seeds of its episodes (episode ``i`` is ``seeds[i]``).
    description : str
        One line for the docs.
    """

    name: str
    kind: str
    axis: str | None
    alpha_range: tuple[float, float]
    gain_range: tuple[float, float]
    change_time_range: tuple[float, float]
    seeds: range
    description: str

    def __post_init__(self) -> None:
        if self.kind not in _KINDS:
            raise ValueError(f"unknown kind {self.kind!r}; expected one of {_KINDS}")
        if self.axis not in (None, *TRAINING_RANGES):
            raise ValueError(
                f"unknown axis {self.axis!r}; expected None or one of "
                f"{list(TRAINING_RANGES)}"
            )
        if not isinstance(self.seeds, range) or len(self.seeds) == 0:
            raise ValueError(
                f"the seeds of context set {self.name!r} must be a non-empty range, "
                f"got {self.seeds!r}"
            )
        self.sampler  # noqa: B018  (validates the ranges)

    @property
    def sampler(self) -> RandomChangeSampler:
        """The sampler of the set's episodes."""
        return RandomChangeSampler(
            change_time_range=self.change_time_range,
            alpha_range=self.alpha_range,
            gain_range=self.gain_range,
        )

    def make_env(self) -> Any:
        """``EHA-Random-v0`` drawing its changes from the set's sampler."""
        import gymnasium as gym

        import eha_gym  # noqa: F401  (registers the ids)

        return gym.make(AGENT_ENV, schedule=self.sampler)


def _seeds(block: int) -> range:
    return range(20_000 + 1_000 * block, 21_000 + 1_000 * block)


def _sets() -> dict[str, ContextSet]:
    from baselines.rl.hyperparameters import TRAIN_SEED_OFFSET

    a, g, t = (TRAINING_RANGES[k] for k in ("alpha", "gain", "change_time"))
    specs = [
        ("train", "train", None, a, g, t,
         range(TRAIN_SEED_OFFSET, TRAIN_SEED_OFFSET + 10_000),
         "the training contexts (the agents' training envs' first resets)"),
        ("interpolation", "interpolation", None, a, g, t, _seeds(0),
         "the training ranges, unseen episodes"),
        ("alpha_low", "extrapolation", "alpha", (-2.0, -1.0), g, t, _seeds(1),
         "the A change opposite to the paper's, beyond the training's"),
        ("alpha_high", "extrapolation", "alpha", (1.5, 2.5), g, t, _seeds(2),
         "a larger A change in the paper's direction"),
        ("gain_low", "extrapolation", "gain", a, (0.25, 0.4), t, _seeds(3),
         "a larger loss of flow gain"),
        ("gain_high", "extrapolation", "gain", a, (1.6, 2.0), t, _seeds(4),
         "a larger rise of flow gain"),
        ("early", "extrapolation", "change_time", a, g, (3.0, 9.95), _seeds(5),
         "the change before 10 s"),
        ("late", "extrapolation", "change_time", a, g, (40.05, 47.0), _seeds(6),
         "the change after 40 s"),
    ]  # fmt: skip
    return {s[0]: ContextSet(*s) for s in specs}


#: The context sets, by name (module docstring).
CONTEXT_SETS: dict[str, ContextSet] = _sets()

#: The sets of the default run: every set but ``train``.
EVALUATED_SETS: tuple[str, ...] = tuple(n for n in CONTEXT_SETS if n != "train")


def context_set(name: str) -> ContextSet:
    """The context set ``name``; ValueError naming it and the known ones."""
    if name not in CONTEXT_SETS:
        raise ValueError(
            f"unknown context set {name!r}; expected one of {list(CONTEXT_SETS)}"
        )
    return CONTEXT_SETS[name]


def set_seeds(name: str, n: int) -> range:
    """The first ``n`` seeds of set ``name``.

    Raises
    ------
    ValueError
        For an unknown set, or ``n`` outside ``[1, len(seeds)]`` (an empty range).
    """
    seeds = context_set(name).seeds
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= len(seeds):
        raise ValueError(
            f"the number of seeds of context set {name!r} must lie in "
            f"[1, {len(seeds)}], got {n!r}"
        )
    return seeds[:n]


# ------------------------------------------------------------------ controllers
def _scripted(name: str) -> Callable[[Any], Any]:
    def make(env: Any) -> Any:
        from baselines.benchmark.jobs import SCRIPTED_CONTROLLERS

        return SCRIPTED_CONTROLLERS[name](env)

    return make


def _paper(env: Any) -> Any:
    from baselines.control.self_tuning import SelfTuningController

    return SelfTuningController.paper(env=env)


#: The scripted controllers a job may run: the default self-tuning controller (the
#: supervisor), the paper's (``SelfTuningController.paper()``), the fixed design, the
#: oracle and the oracle MPC (the benchmark's, without preview).
CONTROLLERS: dict[str, Callable[[Any], Any]] = {
    "self_tuning": _scripted("self_tuning"),
    "self_tuning_paper": _paper,
    "fixed": _scripted("fixed"),
    "oracle": _scripted("oracle"),
    "oracle_mpc": _scripted("oracle_mpc"),
}

#: The scripted controllers of the default run (all of them).
DEFAULT_CONTROLLERS: tuple[str, ...] = tuple(CONTROLLERS)

_SELF_TUNING = ("self_tuning", "self_tuning_paper")


def agent_groups(models_dir: str | Path = "models") -> dict[str, dict[str, str]]:
    """The agents of ``models_dir`` trained on EHA-Random-v0 without notification.

    ``{group: {name: checkpoint}}`` (:func:`baselines.benchmark.jobs.
    discover_agents`'s names); an agent whose observations carry the parameters
    (``notification``) cannot play these episodes and is left out.
    """
    from baselines.benchmark.jobs import (
        agent_group,
        agent_notification,
        discover_agents,
    )

    out: dict[str, dict[str, str]] = {}
    for name, path in discover_agents(models_dir).items():
        meta = Path(path).with_name("metadata.json")
        env_id = json.loads(meta.read_text()).get("env_id") if meta.is_file() else None
        if env_id == AGENT_ENV and agent_notification(path) == "none":
            out.setdefault(agent_group(name), {})[name] = path
    return out


# ------------------------------------------------------------------ jobs
@dataclass(frozen=True)
class ContextJob:
    """One (controller, set, seed): picklable, and the identity of its row."""

    controller: str
    context: str
    seed: int
    agent: str | None = None
    """The checkpoint of the agent named ``controller`` (None: a scripted one)."""

    @property
    def key(self) -> tuple[str, str, int]:
        """``(context, controller, seed)``, the row's identity (for ``--resume``)."""
        return (self.context, self.controller, self.seed)


def build_jobs(
    controllers: Sequence[str],
    sets: Sequence[str],
    n_seeds: int,
    agents: dict[str, str] | None = None,
) -> list[ContextJob]:
    """The jobs of a run: each set, each controller and agent, its first seeds.

    ``agents`` maps an agent's name (``<group>_seed<k>``) to its checkpoint.

    Raises
    ------
    ValueError
        For an unknown set or controller, or ``n_seeds`` out of a set's range.
    """
    for c in controllers:
        if c not in CONTROLLERS:
            raise ValueError(
                f"unknown controller {c!r}; expected one of {list(CONTROLLERS)}"
            )
    players = [(c, None) for c in controllers] + list((agents or {}).items())
    return [
        ContextJob(name, s, seed, path)
        for s in sets
        for name, path in players
        for seed in set_seeds(s, n_seeds)
    ]


def _batches(jobs: Iterable[ContextJob]) -> list[tuple[ContextJob, ...]]:
    groups: dict[tuple[str, str], list[ContextJob]] = {}
    for j in jobs:
        groups.setdefault((j.context, j.controller), []).append(j)
    return [tuple(g) for g in groups.values()]


_DA1 = float((paper_models()[1].A - paper_models()[0].A)[1])
_A1, _B1 = float(paper_models()[0].A[1]), float(paper_models()[0].B[1])


def _row(job: ContextJob, traj: Any) -> dict[str, Any]:
    """The row of ``job``'s trajectory: post-change cost, lost, the context drawn.

    The context is read back from the plant that produced the samples after the
    change (``theta_true``): ``alpha`` from a1, the gain from b1.
    """
    from baselines.evaluation import window_metrics

    t = traj.change_times[0] if traj.change_times else math.nan
    k = int(math.ceil(t / traj.dt - 1e-9)) if traj.change_times else None
    theta = traj.theta_true
    after = theta[k] if k is not None and theta is not None and k < len(theta) else None
    post = float(window_metrics(traj, t)["cost"]) if traj.change_times else math.nan
    return {
        "context": job.context,
        "controller": job.controller,
        "seed": job.seed,
        "agent": job.agent,
        "post_change_cost": post if math.isfinite(post) else None,
        "cost": traj.cost,
        "lost": bool(traj.terminated),
        "change_time": t if traj.change_times else None,
        "alpha": None if after is None else (float(after[0]) - _A1) / _DA1,
        "gain": None if after is None else float(after[3]) / _B1,
        "error": None,
    }


def _make(job: ContextJob, env: Any) -> Any:
    if job.agent is not None:
        from baselines.benchmark.jobs import make_controller

        return make_controller(job.controller, env, {job.controller: job.agent})
    return CONTROLLERS[job.controller](env)


def _one(job: ContextJob) -> dict[str, Any]:
    """One job alone (never raises: a failure is a row with ``error``)."""
    from baselines.evaluation import rollout

    try:
        env = context_set(job.context).make_env()
        return _row(job, rollout(env, _make(job, env), seed=job.seed))
    except Exception as e:  # reported in the row; the other jobs go on
        return {
            "context": job.context,
            "controller": job.controller,
            "seed": job.seed,
            "agent": job.agent,
            "error": f"{type(e).__name__}: {e}\n{traceback.format_exc(limit=6)}",
        }


def run_context_batch(batch: tuple[ContextJob, ...]) -> Any:
    """The rows of a batch of one (set, controller) (never raises).

    Each row is, to the bit, the one the job's single rollout gives: an agent's
    episodes step together under :meth:`baselines.rl.Agent.exact_rows`, a scripted
    controller's under its batched twin
    (:func:`baselines.benchmark.jobs.scripted_rollouts`); a controller without a
    twin (the oracle MPC), or a batch that fails, runs its jobs one by one. A row's
    ``wall_time`` and ``cpu_time`` [s] are the batch's over its jobs. Returns a
    :class:`baselines.benchmark.jobs.BatchResult`.
    """
    from baselines.benchmark.jobs import BatchResult, JobResult, scripted_rollouts

    t0, c0 = time.perf_counter(), time.process_time()
    first = batch[0]
    seeds = [j.seed for j in batch]
    try:
        import sys

        envs = [context_set(j.context).make_env() for j in batch]
        ctrl = _make(first, envs[0])
        if "torch" in sys.modules:  # one thread a worker (the benchmark's rule)
            sys.modules["torch"].set_num_threads(1)
        if first.agent is not None:
            from baselines.evaluation import rollouts

            trajs = rollouts(envs, ctrl.exact_rows(), seeds)
        else:
            trajs = scripted_rollouts(envs, ctrl, seeds)
        rows = None if trajs is None else [
            _row(j, t) for j, t in zip(batch, trajs, strict=True)
        ]  # fmt: skip
    except Exception:  # one by one: each failure in its own row
        rows = None
    if rows is None:
        rows = [_one(j) for j in batch]
    wall = (time.perf_counter() - t0) / len(batch)
    cpu = (time.process_time() - c0) / len(batch)
    return BatchResult(
        [JobResult({**r, "wall_time": wall, "cpu_time": cpu}) for r in rows]
    )


def run_context_jobs(
    jobs: Iterable[ContextJob],
    backend: str = "process",
    workers: int | None = None,
    address: str | None = None,
) -> Iterator[dict[str, Any]]:
    """Yield the rows of ``jobs`` as their batches finish.

    The batches (one per (set, controller)) run on a backend of
    :func:`baselines.common.backends.run`; a batch with an error row is retried
    once, one that raised twice gives its jobs rows with its ``error``.
    """
    from baselines.common.backends import JobFailure, run

    stream = run(_batches(jobs), run_context_batch, backend, workers, address,
                 retries=1)  # fmt: skip
    for batch, res in stream:
        if isinstance(res, JobFailure):
            for j in batch:
                yield {"context": j.context, "controller": j.controller,
                       "seed": j.seed, "agent": j.agent, "error": str(res)}  # fmt: skip
            continue
        yield from (r.row for r in res.results)


# ------------------------------------------------------------------ rows on disk
#: The columns of the committed rows (``docs/contexts/results.csv.gz``).
ROW_COLUMNS = ("context", "controller", "seed", "post_change_cost", "lost")


def write_rows(path: str | Path, rows: Iterable[dict[str, Any]]) -> None:
    """The rows' :data:`ROW_COLUMNS` as a gzipped CSV (reproducible bytes)."""
    lines = [",".join(ROW_COLUMNS)]
    for r in rows:
        cost = r.get("post_change_cost")
        lines.append(
            f"{r['context']},{r['controller']},{int(r['seed'])},"
            f"{'' if cost is None else repr(float(cost))},{int(bool(r.get('lost')))}"
        )
    text = "\n".join(lines) + "\n"
    buf = io.BytesIO()
    with gzip.GzipFile(fileobj=buf, mode="wb", mtime=0, filename="") as f:
        f.write(text.encode())
    Path(path).write_bytes(buf.getvalue())


def read_rows(path: str | Path) -> list[dict[str, Any]]:
    """The rows :func:`write_rows` wrote."""
    lines = gzip.decompress(Path(path).read_bytes()).decode().splitlines()
    out = []
    for line in lines[1:]:
        ctx, ctrl, seed, cost, lost = line.split(",")
        out.append(
            {
                "context": ctx,
                "controller": ctrl,
                "seed": int(seed),
                "post_change_cost": float(cost) if cost else None,
                "lost": lost == "1",
            }
        )
    return out


# ------------------------------------------------------------------ summary
def _benchmark_rows(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows in the benchmark's form (``kind``, ``scenario``), with ``ratio``.

    ``ratio``: the post-change cost over the oracle's on the same episode (set and
    seed); None where either is missing.
    """
    oracle = {
        (r["context"], r["seed"]): r.get("post_change_cost")
        for r in rows
        if r["controller"] == "oracle" and not r.get("error")
    }
    out = []
    for r in rows:
        if r.get("error"):
            continue
        cost, ref = r.get("post_change_cost"), oracle.get((r["context"], r["seed"]))
        ratio = cost / ref if cost is not None and ref else None
        out.append({**r, "kind": "episode", "scenario": r["context"], "ratio": ratio})
    return out


_Cells = dict[tuple[str, str], list[dict[str, Any]]]


def _matrix(
    by_cell: _Cells, sets: Sequence[str], group: str, key: str
) -> tuple[np.ndarray, list[tuple[str, int]]]:
    """Training seeds x episodes of ``group`` over ``sets``, side by side.

    Each set's matrix is :func:`baselines.benchmark.aggregate.score_matrix`'s, of
    the rows of ``by_cell[(set, group)]``.
    """
    from baselines.benchmark.aggregate import score_matrix

    parts, cols = [], []
    for s in sets:
        m, seeds = score_matrix(by_cell.get((s, group), []), s, group, key)
        if m:
            parts.append(np.asarray(m, dtype=float))
            cols += [(s, e) for e in seeds]
    if not parts or len({p.shape[0] for p in parts}) != 1:
        return np.zeros((0, 0)), []
    return np.hstack(parts), cols


def _interval(by_cell: _Cells, sets: Sequence[str], group: str, key: str) -> Any:
    """IQM [95 % CI] of ``key`` over ``sets`` (None without rows).

    An agent's training seeds are its runs within each episode, a scripted
    controller's episodes are its runs (the benchmark's rule).
    """
    from baselines.common.intervals import iqm_interval

    x, _ = _matrix(by_cell, sets, group, key)
    if x.size == 0:
        return None
    return iqm_interval(x if group not in CONTROLLERS else x.T)


def _poi(by_cell: _Cells, sets: Sequence[str], x: str, y: str) -> float:
    """P(x's post-change cost < y's on the same episode), runs x runs."""
    from baselines.common.intervals import probability_of_improvement

    mx, cx = _matrix(by_cell, sets, x, "post_change_cost")
    my, cy = _matrix(by_cell, sets, y, "post_change_cost")
    both = sorted(set(cx) & set(cy))
    ix, iy = [cx.index(c) for c in both], [cy.index(c) for c in both]
    return probability_of_improvement(mx[:, ix], my[:, iy])


def _groups(rows: Sequence[dict[str, Any]]) -> list[str]:
    from baselines.benchmark.jobs import agent_group

    found = list(dict.fromkeys(agent_group(r["controller"]) for r in rows))
    scripted = [c for c in CONTROLLERS if c in found]
    return scripted + [g for g in found if g not in CONTROLLERS]


def summarize(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The tables' numbers: per (set, controller) and the verdict per set.

    Returns a dict with ``cells`` (one per set and controller or agent group:
    ``episodes`` (runs x episodes), ``lost``, ``cost`` and ``ratio``, each an
    :class:`~baselines.common.intervals.Interval` of the IQM), ``verdicts`` (per
    set: the best self-tuning controller and the best agent by IQM post-change
    cost, and the probability the first costs less on the same episode) and
    ``gaps`` (per controller: the IQM ratio to the oracle on ``interpolation``, on
    every extrapolation set pooled, and per extrapolation set).
    """
    from baselines.benchmark.jobs import agent_group

    brows = _benchmark_rows(rows)
    by_cell: _Cells = {}
    for r in brows:
        by_cell.setdefault((r["context"], agent_group(r["controller"])), []).append(r)
    sets = [s for s in CONTEXT_SETS if any(k[0] == s for k in by_cell)]
    groups = _groups(brows)
    cells = []
    for s in sets:
        for g in groups:
            mine = by_cell.get((s, g), [])
            if not mine:
                continue
            cells.append(
                {
                    "context": s,
                    "controller": g,
                    "episodes": len(mine),
                    "lost": sum(bool(r["lost"]) for r in mine),
                    "cost": _interval(by_cell, [s], g, "post_change_cost"),
                    "ratio": _interval(by_cell, [s], g, "ratio"),
                }
            )
    cost = {(c["context"], c["controller"]): c["cost"] for c in cells}
    verdicts = []
    agents = [g for g in groups if g not in CONTROLLERS]
    for s in sets:
        a = [c for c in _SELF_TUNING if cost.get((s, c))]
        g = [c for c in agents if cost.get((s, c))]
        if not a or not g:
            continue
        best_a = min(a, key=lambda c: cost[(s, c)].value)
        best_g = min(g, key=lambda c: cost[(s, c)].value)
        verdicts.append(
            {
                "context": s,
                "self_tuning": best_a,
                "agent": best_g,
                "p_self_tuning_better": _poi(by_cell, [s], best_a, best_g),
            }
        )
    extra = [s for s in sets if CONTEXT_SETS[s].kind == "extrapolation"]
    ratio = {(c["context"], c["controller"]): c["ratio"] for c in cells}
    gaps = []
    if "interpolation" in sets and extra:
        for g in groups:
            if g == "oracle":
                continue
            gaps.append(
                {
                    "controller": g,
                    "interpolation": ratio.get(("interpolation", g)),
                    "extrapolation": _interval(by_cell, extra, g, "ratio"),
                    "per_set": {s: ratio.get((s, g)) for s in extra},
                }
            )
    return {"cells": cells, "verdicts": verdicts, "gaps": gaps}


# ------------------------------------------------------------------ tables
def _ci(v: Any) -> str:
    return "-" if v is None else f"{v.value:.4g} [{v.low:.4g}, {v.high:.4g}]"


def _range(r: tuple[float, float]) -> str:
    return f"{r[0]:g} - {r[1]:g}"


def sets_table(names: Sequence[str]) -> str:
    """The context sets as a Markdown table (ranges and seeds)."""
    lines = [
        "| set | kind | alpha | gain kappa | change time [s] | seeds | what |",
        "|---|---|---|---|---|---|---|",
    ]
    for n in names:
        c = CONTEXT_SETS[n]
        lines.append(
            f"| `{n}` | {c.kind} | {_range(c.alpha_range)} | {_range(c.gain_range)} "
            f"| {_range(c.change_time_range)} | {c.seeds.start}-{c.seeds.stop - 1} "
            f"| {c.description} |"
        )
    return "\n".join(lines) + "\n"


def _lost(cell: dict[str, Any]) -> str:
    return f"{cell['lost']} of {cell['episodes']} episodes"


def _value(v: Any) -> str:
    return "-" if v is None else f"{v.value:.4g}"


def _gap(gp: dict[str, Any]) -> str:
    i, e = gp["interpolation"], gp["extrapolation"]
    return "-" if i is None or e is None else f"{e.value / i.value:.3g}x"


def _gap_line(gaps: list[dict[str, Any]]) -> str:
    """The agents' gap against the self-tuning controllers' (one line)."""
    agents = [g for g in gaps if g["controller"] not in CONTROLLERS]
    stc = [g for g in gaps if g["controller"] in _SELF_TUNING]
    parts = []
    for what, gs in (("agents", agents), ("self-tuning controllers", stc)):
        if gs:
            cells = ", ".join(
                f"`{g['controller']}` {_value(g['interpolation'])} -> "
                f"{_value(g['extrapolation'])} ({_gap(g)})"
                for g in gs
            )
            parts.append(f"the {what}' {cells}")
        else:
            parts.append(f"no {what}")
    return (
        "Gap, IQM ratio to the oracle on interpolation -> extrapolation (pooled): "
        + "; ".join(parts)
        + ".\n"
    )


def render_tables(summary: dict[str, Any]) -> str:
    """The result tables and verdict lines of ``docs/CONTEXTS.md``."""
    out = [
        "## Post-change cost per set\n",
        "| set | controller | episodes | lost | post-change cost, IQM [95 % CI] "
        "| / oracle, IQM [95 % CI] |",
        "|---|---|---|---|---|---|",
    ]
    for c in summary["cells"]:
        out.append(
            f"| `{c['context']}` | `{c['controller']}` | {c['episodes']} | {c['lost']} "
            f"| {_ci(c['cost'])} | {_ci(c['ratio'])} |"
        )
    cells = {(c["context"], c["controller"]): c for c in summary["cells"]}
    cost = {k: c["cost"] for k, c in cells.items()}
    out += ["", "## Adaptation against learning, per set\n"]
    wins: dict[str, list[str]] = {"adaptation": [], "learning": []}
    lines = []
    for v in summary["verdicts"]:
        s, a, g = v["context"], v["self_tuning"], v["agent"]
        ia, ig = cost[(s, a)], cost[(s, g)]
        win = "adaptation" if ia.value <= ig.value else "learning"
        wins[win].append(f"`{s}`")
        lines.append(
            f"- **{s}**: {win} wins: best self-tuning `{a}` {_ci(ia)}, best agent "
            f"`{g}` {_ci(ig)} ({ig.value / ia.value:.3g}x the self-tuning's IQM); "
            f"`{a}` costs less than `{g}` on the same episode with probability "
            f"{v['p_self_tuning_better']:.2f}; lost: `{a}` {_lost(cells[(s, a)])}, "
            f"`{g}` {_lost(cells[(s, g)])}."
        )
    if lines:
        out.append(
            f"Adaptation wins {len(wins['adaptation'])} of the {len(lines)} sets"
            + (f" ({', '.join(wins['adaptation'])})" if wins["adaptation"] else "")
            + f", learning {len(wins['learning'])}"
            + (f" ({', '.join(wins['learning'])})" if wins["learning"] else "")
            + ".\n"
        )
    out += lines
    if summary["gaps"]:
        extra = list(summary["gaps"][0]["per_set"])
        out += [
            "",
            "## Generalisation gap: IQM ratio to the oracle, interpolation against "
            "extrapolation\n",
            "Per extrapolation set, the IQM ratio alone (its interval is in the "
            "first table).\n",
            "| controller | interpolation | extrapolation (pooled) | gap | "
            + " | ".join(f"`{s}`" for s in extra)
            + " |",
            "|---|---|---|---|" + "---|" * len(extra),
        ]
        for gp in summary["gaps"]:
            i, e = gp["interpolation"], gp["extrapolation"]
            out.append(
                f"| `{gp['controller']}` | {_ci(i)} | {_ci(e)} | {_gap(gp)} | "
                + " | ".join(_value(gp["per_set"][s]) for s in extra)
                + " |"
            )
        out += ["", _gap_line(summary["gaps"])]
    return "\n".join(out) + "\n"


# ------------------------------------------------------------------ the page
#: The markers around the generated tables of ``docs/CONTEXTS.md``.
TABLES_BEGIN = "<!-- BEGIN contexts: tables (scripts/contexts.py --doc) -->"
TABLES_END = "<!-- END contexts: tables -->"

_METHOD = """\
Every set is `EHA-Random-v0` with its own `RandomChangeSampler` ranges
(`gym.make("EHA-Random-v0", schedule=RandomChangeSampler(...))`): H changes once, at
time t, to `A' = A_H + alpha (A_H' - A_H)`, `B' = kappa B_H`; the reference and the
rest of the episode are EHA-Random-v0's. The shipped agents were trained and selected
on the sampler's own ranges (`train`; validation seeds 50000-50099, test seeds 0-49):
`interpolation` draws from those ranges on seeds no agent was trained, selected or
tested on; each extrapolation set moves one axis out of the training range and keeps
the other two in it. The change time is rounded to the 0.05 s sample, so `early`
ends at 9.95 s and `late` starts at 40.05 s: no draw lands on the training range's
10 s or 40 s. The sets as data: `baselines/benchmark/contexts.py`
(`CONTEXT_SETS`).

Post-change cost: the env's per-step costs (`info["cost"]`) summed over the steps
whose sample lies at or after the change, the termination charge included (as in
`docs/STRESS.md`); a lost episode (ended at the safety bound) counts with that
cost. Ratio: the post-change cost over the oracle's (the pole placement on the true
plant, `OracleController`) on the same episode; it makes sets whose post-change
windows differ in length (`early`, `late`) comparable. IQM and 95 % intervals as
the benchmark computes them (`baselines.common.intervals`, 2000 stratified
bootstrap resamples): an agent's cell pools its training seeds x episodes (the
training seeds are its runs within each episode), a scripted controller's
episodes are its runs. `self_tuning` is the default `SelfTuningController()` (the
supervisor), `self_tuning_paper` `SelfTuningController.paper()`, `fixed` the fixed
pole placement on H, `oracle_mpc` the oracle MPC without preview. The verdict per
set compares the self-tuning controller and the agent group of lowest IQM
post-change cost; the probability is that of a lower post-change cost on the same
episode (runs x runs pairs, `probability_of_improvement`). The IQM leaves out the
worst quarter of the episodes, so it does not see a share of lost episodes below a
quarter: read the lost counts beside it (each verdict line gives both). Gap: the
IQM ratio on the extrapolation sets pooled over that on `interpolation` (1: no
loss off the training range).
"""


def render_page(rows: Sequence[dict[str, Any]], run: dict[str, Any]) -> str:
    """The whole of ``docs/CONTEXTS.md``: sets, method, provenance and tables.

    ``run`` is the run's record (``docs/contexts/run.json``): ``command``,
    ``created``, ``machine``, ``versions``, ``commit``, ``seeds``, ``cpu_s`` (the
    jobs' CPU time summed over the processes that ran them), ``wall_s``,
    ``workers``, ``backend``.
    """
    summary = summarize(rows)
    have = {c["context"] for c in summary["cells"]}
    sets = [s for s in CONTEXT_SETS if s == "train" or s in have]
    vers = ", ".join(f"{k} {v}" for k, v in run["versions"].items() if v)
    n_ctrl = len({c["controller"] for c in summary["cells"]})
    return (
        "# Context sets: generalisation to changes not trained on\n\n"
        "Generated by `scripts/contexts.py --doc docs/CONTEXTS.md` from the rows in "
        "`docs/contexts/results.csv.gz`; do not edit by hand. CARL's protocol "
        "(Benjamins et al., 2023): train and test context sets over the change's "
        "size (alpha), its B gain (kappa) and its time, with interpolation and "
        "extrapolation test sets, to see whether the agents generalise to changes "
        "they were not trained on, against the self-tuning controller, which needs "
        "no training.\n\n" + sets_table(sets) + "\n" + _METHOD + "\n"
        f"Command: `{run['command']}`  \n"
        f"The first {run['seeds']} seeds of every evaluated set, {n_ctrl} controllers "
        f"and agent groups, {len(rows)} episodes (every training seed of an agent "
        f"plays every episode); CPU time {run['cpu_s'] / 60:.1f} min (the jobs' "
        f"processes summed; {run['wall_s'] / 60:.1f} min wall with {run['workers']} "
        f"{run['backend']} workers on {run['machine']}).  \n"
        f"{run['created']}, commit {run['commit']}.  \nVersions: {vers}.\n\n"
        f"{TABLES_BEGIN}\n{render_tables(summary)}{TABLES_END}\n"
    )
