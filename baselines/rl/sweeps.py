"""Training sweeps: seeds x algorithms x scenarios, each run trained and evaluated.

Each :class:`TrainJob` trains one run with :func:`baselines.rl.training.train` (model
selection on the validation episodes, :func:`baselines.rl.episodes.
validation_episodes`) into its own checkpoint folder, then evaluates the selected and
the final checkpoint on the scenario's held-out test episodes
(:func:`scenario_test_episodes`: the benchmark's episode 0 first; never used in
selection) with :func:`baselines.evaluation.rollout` (cost: summed
``info["cost"]``).
:func:`run_sweep` runs the jobs on the serial, process or Ray backend
(:func:`baselines.common.backends.run`), appends one row per finished job to
``OUT/sweep.jsonl`` (``resume=True`` skips the finished ones), copies the best
checkpoint per (algorithm, scenario) to ``OUT/best/<algo>_<scenario>/`` and writes
the table ``OUT/sweep.md``. ``scripts/sweep.py`` is its command line.

Importing this module does not import torch (the jobs do, in their workers).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import re
import shutil
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from baselines import cli
from baselines.rl.episodes import Episode

__all__ = [
    "SweepSpec",
    "TrainJob",
    "build_jobs",
    "evaluate",
    "scenario_test_episodes",
    "export_group",
    "export_runs",
    "failure_row",
    "row_key",
    "run_id",
    "run_sweep",
    "run_train_job",
    "select_best",
    "summarize",
    "write_report",
]


@dataclass
class SweepSpec:
    """What a sweep trains: the grid, the budget and the evaluation.

    Parameters
    ----------
    algos : list of str
        Algorithms (:data:`~baselines.rl.hyperparameters.ALGOS`).
    scenarios : list of str
        Training scenarios (``baselines.common.scenarios.SCENARIOS``); evaluation on
        the same.
    seeds : int, optional
        Training seeds ``0..seeds-1`` per (algorithm, scenario) (default the
        algorithm's :data:`~baselines.rl.hyperparameters.SWEEP_SEEDS`: 10 for PPO
        and RecurrentPPO, 5 for SAC and TD3).
    timesteps : int
        Budget per run [env steps] (default the matched budget,
        :data:`~baselines.rl.hyperparameters.MATCHED_TIMESTEPS`).
    hparams : dict
        Overrides of the defaults for every algorithm.
    test_episodes : int, optional
        Held-out test episodes per run: the first ``test_episodes`` of
        :func:`scenario_test_episodes` (default all of them).
    val_episodes : int
        Validation episodes per periodic evaluation (model selection).
    eval_freq : int, optional
        Validation period (default: training's ``timesteps / 15``).
    """

    algos: list[str] = field(default_factory=lambda: ["ppo"])
    scenarios: list[str] = field(default_factory=lambda: ["paper", "random"])
    seeds: int | None = None
    timesteps: int = field(default_factory=lambda: _matched())
    hparams: dict[str, Any] = field(default_factory=dict)
    test_episodes: int | None = None
    val_episodes: int = 3
    eval_freq: int | None = None

    def check(self) -> None:
        """Raise ValueError naming the first bad value (before any work)."""
        from baselines.common.scenarios import check_scenario
        from baselines.rl.hyperparameters import check_algo

        for a in self.algos:
            check_algo(a)
        for s in self.scenarios:
            check_scenario(s)
        for name in ("seeds", "timesteps", "test_episodes", "val_episodes"):
            if getattr(self, name) is not None and getattr(self, name) < 1:
                flag = name.replace("_", "-")
                raise ValueError(f"--{flag} must be >= 1, got {getattr(self, name)}")

    def seeds_of(self, algo: str) -> int:
        """Training seeds of ``algo``: ``seeds`` or the algorithm's default."""
        from baselines.rl.hyperparameters import SWEEP_SEEDS

        return self.seeds or SWEEP_SEEDS[algo]

    @property
    def hparams_json(self) -> str:
        """The overrides as canonical JSON (sorted keys): part of a row's identity."""
        return json.dumps(self.hparams, sort_keys=True)


def _matched() -> int:
    from baselines.rl.hyperparameters import MATCHED_TIMESTEPS

    return MATCHED_TIMESTEPS


def scenario_test_episodes(scenario: str) -> list[Episode]:
    """The held-out test episodes of a training scenario.

    :func:`baselines.rl.episodes.held_out_episodes` of the scenario's env: on
    EHA-v0 (and every fixed-schedule env) the paper episode, square waves of 4 s
    and 7 s and random steps on seeds 0-9 (13 episodes); on EHA-Random-v0 seeds
    0-49. The first is always the benchmark's episode 0.

    Raises
    ------
    ValueError
        Naming an unknown scenario and listing the known ones.
    """
    from baselines.common.scenarios import check_scenario
    from baselines.rl.episodes import held_out_episodes

    return held_out_episodes(*check_scenario(scenario))


@dataclass(frozen=True)
class TrainJob:
    """One training run and its evaluation; picklable; one row of sweep.jsonl."""

    algo: str
    scenario: str
    seed: int
    timesteps: int
    hparams: str
    """Hyperparameter overrides, canonical JSON (sorted keys)."""
    checkpoint: str
    """Checkpoint folder of the run."""
    test_episodes: tuple[Episode, ...] = (Episode(0),)
    """Held-out test episodes (:func:`scenario_test_episodes`)."""
    val_episodes: int = 3
    eval_freq: int | None = None

    @property
    def key(self) -> tuple[str, str, int, int, str]:
        """Identity of the row it produces (used to resume)."""
        return (self.algo, self.scenario, self.seed, self.timesteps, self.hparams)


def row_key(row: dict[str, Any]) -> tuple[Any, ...]:
    """The :attr:`TrainJob.key` of a row of sweep.jsonl."""
    return (row["algo"], row["scenario"], row["seed"], row["timesteps"], row["hparams"])


def run_id(algo: str, scenario: str, seed: int, timesteps: int, hparams: str) -> str:
    """Folder name of a run: readable parts and a hash of budget and overrides."""
    digest = hashlib.sha1(f"{timesteps}|{hparams}".encode()).hexdigest()[:6]
    return f"{algo}_{scenario}_seed{seed}_{digest}"


def build_jobs(spec: SweepSpec, out: Path) -> list[TrainJob]:
    """The sweep's jobs, algorithm-major (the table's order)."""
    jobs = []
    hp = spec.hparams_json
    for algo in spec.algos:
        for scenario in spec.scenarios:
            test = tuple(scenario_test_episodes(scenario)[: spec.test_episodes])
            for seed in range(spec.seeds_of(algo)):
                name = run_id(algo, scenario, seed, spec.timesteps, hp)
                ckpt = str((out / "runs" / name).resolve())
                jobs.append(
                    TrainJob(algo, scenario, seed, spec.timesteps, hp, ckpt,
                             test, spec.val_episodes, spec.eval_freq)
                )  # fmt: skip
    return jobs


def evaluate(
    checkpoint: str | Path,
    scenario: str,
    episodes: list[Episode] | tuple[Episode, ...],
) -> list[float]:
    """Cost (summed ``info["cost"]``) of a checkpoint on episodes of ``scenario``.

    ``episodes``: e.g. :func:`scenario_test_episodes`.
    """
    from baselines.common.scenarios import make_env
    from baselines.evaluation import rollout
    from baselines.rl.checkpoints import load_agent

    env = make_env(scenario)
    agent = load_agent(checkpoint, env=env)
    costs = [
        float(rollout(env, agent, seed=e.seed, options=e.options).cost)
        for e in episodes
    ]
    env.close()
    return costs


def _train_and_evaluate(job: TrainJob, resume: bool) -> dict[str, Any]:
    import numpy as np

    from baselines.common.scenarios import SCENARIOS
    from baselines.rl.training import FINAL_DIR, TrainConfig, train

    env_id, env_kwargs = SCENARIOS[job.scenario]
    ckpt = Path(job.checkpoint)
    ckpt.mkdir(parents=True, exist_ok=True)
    config = TrainConfig(
        algo=job.algo,
        env_id=env_id,
        out=ckpt,
        timesteps=job.timesteps,
        seed=job.seed,
        env_kwargs=dict(env_kwargs),
        hyperparameters=json.loads(job.hparams),
        eval_freq=job.eval_freq,
        eval_episodes=job.val_episodes,
    )
    with (ckpt / "train.log").open("a" if resume else "w") as f:
        log = functools.partial(print, file=f, flush=True)
        meta = train(config, log=log, resume=resume).metadata
    costs = evaluate(ckpt, job.scenario, job.test_episodes)
    final = evaluate(ckpt / FINAL_DIR, job.scenario, job.test_episodes)
    return {
        "env_id": env_id,
        "eval_costs": costs,
        "eval_cost_mean": float(np.mean(costs)),
        "eval_cost_std": float(np.std(costs)),
        "final_eval_costs": final,
        "final_eval_cost_mean": float(np.mean(final)),
        "val_cost": meta.get("best_eval_cost_mean"),
        "final_val_cost": meta.get("final_eval_cost_mean"),
        "best_timesteps": meta.get("best_timesteps"),
        "trained_timesteps": meta.get("trained_timesteps"),
        "train_wall_time": meta.get("wall_time_s"),
    }


def _empty_row(job: TrainJob) -> dict[str, Any]:
    row: dict[str, Any] = {
        k: getattr(job, k) for k in ("algo", "scenario", "seed", "timesteps", "hparams")
    }
    keys = ("env_id", "eval_costs", "eval_cost_mean", "eval_cost_std",
            "final_eval_costs", "final_eval_cost_mean", "val_cost", "final_val_cost",
            "best_timesteps", "trained_timesteps", "train_wall_time",
            "wall_time")  # fmt: skip
    row |= dict.fromkeys(keys) | {"checkpoint": job.checkpoint}
    row["eval_seeds"] = [e.seed for e in job.test_episodes]
    row["eval_episodes"] = [e.as_dict() for e in job.test_episodes]  # in full
    return row | {"error": None}


def run_train_job(job: TrainJob, resume: bool = False) -> dict[str, Any]:
    """Train one run, evaluate it; never raises (an error row instead).

    The evaluation log of the training goes to ``CHECKPOINT/train.log``. With
    ``resume``, an interrupted run continues from its last evaluation
    (:func:`baselines.rl.training.train`).
    """
    t0 = time.perf_counter()
    row = _empty_row(job)
    try:
        row.update(_train_and_evaluate(job, resume))
    except Exception as e:  # reported in the row, the other jobs go on
        row["error"] = f"{type(e).__name__}: {e}\n{traceback.format_exc(limit=8)}"
    row["wall_time"] = time.perf_counter() - t0
    return row


def failure_row(job: TrainJob, error: str) -> dict[str, Any]:
    """A row for a job whose worker raised or died (no result came back)."""
    fields = {f.name: getattr(job, f.name) for f in dataclasses.fields(job)}
    fields.pop("test_episodes")
    return _empty_row(job) | fields | {"error": error}


# ----------------------------------------------------------------- summarising
def select_best(rows: list[dict[str, Any]], out: Path) -> dict[str, dict[str, Any]]:
    """Copy the lowest-validation-cost run of each (algorithm, scenario) to OUT/best/.

    The run is chosen on its validation cost (``val_cost``, the episodes of model
    selection), never on the test cost it is then reported with. Returns
    ``{"<algo>_<scenario>": row}`` of the selected runs.
    """
    best: dict[str, dict[str, Any]] = {}
    for r in rows:
        if r.get("error") or None in (r.get("eval_cost_mean"), r.get("val_cost")):
            continue
        name = f"{r['algo']}_{r['scenario']}"
        if name not in best or r["val_cost"] < best[name]["val_cost"]:
            best[name] = r
    for name, r in best.items():
        dest = out / "best" / name
        tmp = out / "best" / f".{name}.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.copytree(r["checkpoint"], tmp)
        shutil.rmtree(dest, ignore_errors=True)
        tmp.rename(dest)
    return best


#: Files of a run copied by :func:`export_runs` (the statistics where there are
#: some), and the folder of its final checkpoint (not its train.log).
EXPORTED_FILES = (
    "best_model.zip",
    "metadata.json",
    "obs_statistics.npz",
    "vecnormalize.pkl",
)
EXPORTED_FINAL = "final"


def export_group(row: dict[str, Any]) -> str:
    """The models/ folder of a sweep row's agent: ``<algo>_<env>[_<kwargs>]``.

    ``<env>`` is the training env id in lower case with ``_`` for ``-``; a
    scenario with env keywords adds their values, so that agents of one env id
    trained on different observations or plants do not share a folder.

    >>> export_group({"algo": "ppo", "env_id": "EHA-v0", "scenario": "paper"})
    'ppo_eha_v0'
    >>> export_group(
    ...     {"algo": "ppo", "env_id": "EHA-Random-v0", "scenario": "random_parameters"}
    ... )
    'ppo_eha_random_v0_parameters'
    """
    from baselines.common.scenarios import SCENARIOS

    _, kwargs = SCENARIOS.get(row.get("scenario", ""), ("", {}))
    parts = [row["algo"], row["env_id"], *(str(v) for _, v in sorted(kwargs.items()))]
    return "_".join(re.sub(r"[^0-9a-z]+", "_", p.lower()).strip("_") for p in parts)


def export_runs(
    rows: list[dict[str, Any]], dest: Path, command: str | None = None
) -> list[Path]:
    """Copy every finished run to ``dest/<algo>_<env>/seed<k>/`` (the models/ layout).

    ``<algo>_<env>`` is :func:`export_group` (``ppo_eha_v0``), the layout
    :func:`baselines.benchmark.jobs.discover_agents`
    reads as one agent of several training seeds. Each copy's ``metadata.json``
    gains ``"sweep_command"`` (``command``, default this process's command line),
    beside the training command it already records, ``"test_seeds"``,
    ``"test_episodes"`` (in full), ``"test_costs"`` (the selected checkpoint's) and
    ``"final_test_costs"`` (the final checkpoint's, copied in ``final/``). A folder
    is replaced whole
    (written beside it, then renamed); each group folder gets its model card
    (:func:`baselines.rl.checkpoints.model_card`). Returns the folders written.

    Raises
    ------
    ValueError
        If two rows would go to the same folder (two budgets or overrides of one
        algorithm, env and seed): export one sweep configuration at a time.
    """
    command = command or cli.provenance()["command"]
    targets: dict[Path, dict[str, Any]] = {}
    for r in rows:
        if r.get("error") or not r.get("env_id"):
            continue
        target = dest / export_group(r) / f"seed{r['seed']}"
        if target in targets:
            raise ValueError(
                f"two runs export to {str(target)!r} (timesteps "
                f"{targets[target]['timesteps']} and {r['timesteps']}, overrides "
                f"{targets[target]['hparams']} and {r['hparams']})"
            )
        targets[target] = r
    for target, r in targets.items():
        tmp = target.parent / f".{target.name}.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        for name in EXPORTED_FILES:
            if (Path(r["checkpoint"]) / name).exists() or name in EXPORTED_FILES[:2]:
                shutil.copy2(Path(r["checkpoint"]) / name, tmp / name)
        if (Path(r["checkpoint"]) / EXPORTED_FINAL).is_dir():
            src = Path(r["checkpoint"]) / EXPORTED_FINAL
            shutil.copytree(src, tmp / EXPORTED_FINAL)
        meta = json.loads((tmp / "metadata.json").read_text())
        meta["sweep_command"] = command
        # The sweep's held-out evaluation (the benchmark's episode 0 first), as
        # measured, of the selected and of the final checkpoint.
        meta["test_seeds"], meta["test_costs"] = r["eval_seeds"], r["eval_costs"]
        meta["test_episodes"] = r.get("eval_episodes")
        meta["final_test_costs"] = r.get("final_eval_costs")
        cli.atomic_write_text(tmp / "metadata.json", json.dumps(meta, indent=1) + "\n")
        shutil.rmtree(target, ignore_errors=True)
        tmp.rename(target)
    from baselines.rl.checkpoints import model_card

    for group in {t.parent for t in targets}:
        cli.atomic_write_text(group / "README.md", model_card(group))
    return list(targets)


def _task_matrix(rows: list[dict[str, Any]], key: str) -> Any:
    """The runs x distinct-tasks matrix of ``key`` (None: missing or ragged)."""
    import numpy as np

    from baselines.common.intervals import distinct_tasks

    costs = [r.get(key) or [] for r in rows]
    if not costs or not costs[0] or any(len(c) != len(costs[0]) for c in costs):
        return None
    return distinct_tasks(np.array(costs, dtype=float))


def summarize(rows: list[dict[str, Any]], best: dict[str, dict[str, Any]]) -> str:
    """Markdown table per (algorithm, scenario, budget): test cost IQM [95 % CI].

    The IQM and its stratified-bootstrap interval (:mod:`baselines.common.
    intervals`, rliable's statistics) are over the matrix of training seeds x
    tasks, for the selected and for the final checkpoints. The tasks are the
    distinct test episodes: episodes that give every run the same cost (the seeds
    of a deterministic env, which all give one episode) are one task
    (:func:`~baselines.common.intervals.distinct_tasks`), so such a scenario
    measured on several seeds is seeds x 1, as rliable has it. The mean ± std is
    over the seeds of each run's mean test cost; the best seed is the one of the
    lowest *validation* cost (the one copied to ``best/``), with its test cost.
    """
    import numpy as np

    from baselines.common.intervals import iqm_interval

    lines = [
        "| algorithm | scenario | budget | runs | tasks "
        "| selected: test cost IQM [95 % CI] | final: test cost IQM [95 % CI] "
        "| selected: mean ± std over seeds | best seed (validation) | its test cost |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    groups: dict[tuple[str, str, Any], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["algo"], r["scenario"], r["timesteps"]), []).append(r)
    for (algo, scenario, budget), rs in groups.items():
        ok = [
            r for r in rs if not r.get("error") and r.get("eval_cost_mean") is not None
        ]
        ci, final_ci, cell, tasks, bs, bc = "-", "-", "-", "-", "-", "-"
        if ok:
            v = np.array([r["eval_cost_mean"] for r in ok], dtype=float)
            cell = f"{v.mean():.4g} ± {v.std():.2g}"
            if (m := _task_matrix(ok, "eval_costs")) is not None:
                ci, tasks = str(iqm_interval(m)), str(m.shape[1])
            if (m := _task_matrix(ok, "final_eval_costs")) is not None:
                final_ci = str(iqm_interval(m))
            b = best.get(f"{algo}_{scenario}")
            if b is not None and b in ok:
                bs, bc = b["seed"], f"{b['eval_cost_mean']:.4g}"
        n_err = len(rs) - len(ok)
        n = f"{len(ok)}" + (f", {n_err} failed" if n_err else "")
        lines.append(
            f"| {algo} | {scenario} | {budget} | {n} | {tasks} | {ci} | {final_ci} "
            f"| {cell} | {bs} | {bc} |"
        )
    return "\n".join(lines)


def write_report(
    out: Path,
    rows: list[dict[str, Any]],
    best: dict[str, dict[str, Any]],
    spec: SweepSpec,
    wall: float,
) -> str:
    """Write OUT/sweep.md (table, best runs, failures, provenance); return the table."""
    table = summarize(rows, best)
    prov = cli.provenance() | {"wall_time_s": round(wall, 1)}
    md = [
        "# Training sweep", "",
        f"Command: `{prov['command']}` ({prov['machine']}, "
        f"{wall:.0f} s wall).", "",
        "Test cost (summed info['cost']) of each run's selected checkpoint (lowest "
        "validation cost; validation episodes are no test episode) and of its final "
        "checkpoint, on the held-out test episodes of its training scenario "
        "(baselines.rl.sweeps.scenario_test_episodes"
        + (f", the first {spec.test_episodes}" if spec.test_episodes else "")
        + "; the benchmark's episode 0 first). IQM over training seeds x tasks "
        "(identical episodes count once); mean ± std over the training seeds of "
        f"each run's mean. Budget {spec.timesteps} env steps per run; overrides "
        f"`{spec.hparams_json}`.", "",
        table, "", "## Best checkpoints", "",
    ]  # fmt: skip
    md += [
        f"- `best/{name}/` (seed {r['seed']}, validation cost {r['val_cost']:.4g}, "
        f"test cost {r['eval_cost_mean']:.4g}): "
        f"`python scripts/benchmark.py --agent {out}/best/{name}/best_model.zip`"
        for name, r in best.items()
    ] or ["(none)"]
    if errors := [r for r in rows if r.get("error")]:
        md += ["", "## Failed jobs", ""] + [
            f"- {r['algo']} / {r['scenario']} / seed {r['seed']}: "
            f"{str(r['error']).splitlines()[0]}"
            for r in errors
        ]
    md += ["", "## Provenance", "", "```", json.dumps(prov, indent=1), "```", ""]
    cli.atomic_write_text(out / "sweep.md", "\n".join(md))
    return table


# ------------------------------------------------------------------------- run
def _status(row: dict[str, Any]) -> str:
    if row.get("error"):
        return "FAILED " + str(row["error"]).splitlines()[0]
    wall = row.get("wall_time") or math.nan
    return (
        f"test cost {row['eval_cost_mean']:.4g} (final checkpoint "
        f"{row['final_eval_cost_mean']:.4g}; {wall:.0f} s)"
    )


def run_sweep(
    jobs: list[TrainJob],
    out: Path,
    *,
    backend: str = "process",
    workers: int | None = None,
    address: str | None = None,
    resume: bool = False,
    echo: Callable[[str], None] | None = None,
) -> list[dict[str, Any]]:
    """Run ``jobs`` (skipping the finished ones of ``OUT/sweep.jsonl`` if ``resume``).

    Each finished job's row is appended to ``OUT/sweep.jsonl`` at once, so an
    interrupted sweep (``KeyboardInterrupt`` propagates) resumes where it stopped,
    its interrupted runs from their last evaluation.

    Parameters
    ----------
    jobs : list of TrainJob
        From :func:`build_jobs`.
    out : Path
        The sweep's folder.
    backend, workers, address
        As :func:`baselines.common.backends.run`.
    resume : bool
        Keep the finished rows of the log and run only the missing jobs; continue
        an interrupted run from its last evaluation.
    echo : callable, optional
        Receives one progress line per finished job (and one at the start).

    Returns
    -------
    list of dict
        One row per job, in the order of ``jobs``.
    """
    from baselines.common.backends import JobFailure, run

    say = echo or (lambda _line: None)
    log = out / "sweep.jsonl"
    done = cli.load_done(log, row_key) if resume else {}
    if log.exists():  # a line cut by a crash must not swallow the next row
        cli.rewrite_jsonl(log, done.values())
    todo = [j for j in jobs if j.key not in done]
    say(f"{len(jobs)} jobs ({len(jobs) - len(todo)} already done), backend {backend}")
    results = dict(done)
    with log.open("a") as f:
        job_fn = functools.partial(run_train_job, resume=resume)
        stream = run(todo, job_fn, backend=backend, workers=workers,
                     address=address)  # fmt: skip
        for i, (job, res) in enumerate(stream, 1):
            row = failure_row(job, str(res)) if isinstance(res, JobFailure) else res
            cli.append_jsonl(f, row)
            results[job.key] = row
            say(f"[{i}/{len(todo)}] {job.algo} {job.scenario} seed {job.seed}: "
                f"{_status(row)}")  # fmt: skip
    return [results[j.key] for j in jobs if j.key in results]
