"""Training sweeps: seeds x algorithms x scenarios, each run trained and evaluated.

Each :class:`TrainJob` trains one run with :func:`baselines.rl.training.train` (model
selection on the validation seeds) into its own checkpoint folder, then evaluates the
selected model on held-out seeds (the benchmark's episodes; never seen in training or
selection) with :func:`baselines.evaluation.rollout` (cost: summed ``info["cost"]``).
:func:`run_sweep` runs the jobs on the serial, process or Ray backend
(:func:`baselines.common.backends.run`), appends one row per finished job to
``OUT/sweep.jsonl`` (``resume=True`` skips the finished ones), copies the best
checkpoint per (algorithm, scenario) to ``OUT/best/<algo>_<scenario>/`` and writes
the table ``OUT/sweep.md``. ``scripts/sweep.py`` is its command line;
:mod:`baselines.rl.tuning` the optional Ray Tune search before it.

Importing this module does not import torch (the jobs do, in their workers).
"""

from __future__ import annotations

import dataclasses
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

__all__ = [
    "SweepSpec",
    "TrainJob",
    "build_jobs",
    "evaluate",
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
    seeds : int
        Training seeds ``0..seeds-1`` per (algorithm, scenario).
    timesteps : int
        Budget per run [env steps].
    hparams : dict
        Overrides of the defaults for every algorithm.
    eval_seeds : int
        Held-out evaluation episodes per run: seeds ``0..eval_seeds-1``.
    val_episodes : int
        Validation episodes per periodic evaluation (model selection).
    eval_freq : int, optional
        Validation period (default: training's ``timesteps / 15``).
    """

    algos: list[str] = field(default_factory=lambda: ["ppo"])
    scenarios: list[str] = field(default_factory=lambda: ["paper", "random"])
    seeds: int = 3
    timesteps: int = 50_000
    hparams: dict[str, Any] = field(default_factory=dict)
    eval_seeds: int = 5
    val_episodes: int = 3
    eval_freq: int | None = None

    def check(self) -> None:
        """Raise ValueError naming the first bad value (before any work)."""
        from baselines.common.scenarios import SCENARIOS
        from baselines.rl.hyperparameters import check_algo

        for a in self.algos:
            check_algo(a)
        for s in self.scenarios:
            if s not in SCENARIOS:
                raise ValueError(
                    f"unknown scenario {s!r}; expected one of {sorted(SCENARIOS)}"
                )
        for name in ("seeds", "timesteps", "eval_seeds", "val_episodes"):
            if getattr(self, name) < 1:
                flag = name.replace("_", "-")
                raise ValueError(f"--{flag} must be >= 1, got {getattr(self, name)}")

    @property
    def hparams_json(self) -> str:
        """The overrides as canonical JSON (sorted keys): part of a row's identity."""
        return json.dumps(self.hparams, sort_keys=True)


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
    eval_seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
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


def build_jobs(
    spec: SweepSpec, out: Path, hparams: dict[str, str] | None = None
) -> list[TrainJob]:
    """The sweep's jobs, algorithm-major (the table's order).

    ``hparams`` maps ``"<algo>_<scenario>"`` to overrides (canonical JSON) found by
    the tuning (default: ``spec.hparams`` for every one).
    """
    jobs = []
    for algo in spec.algos:
        for scenario in spec.scenarios:
            hp = (hparams or {}).get(f"{algo}_{scenario}", spec.hparams_json)
            for seed in range(spec.seeds):
                name = run_id(algo, scenario, seed, spec.timesteps, hp)
                ckpt = str((out / "runs" / name).resolve())
                eval_seeds = tuple(range(spec.eval_seeds))
                jobs.append(
                    TrainJob(algo, scenario, seed, spec.timesteps, hp, ckpt,
                             eval_seeds, spec.val_episodes, spec.eval_freq)
                )  # fmt: skip
    return jobs


def evaluate(
    checkpoint: str | Path, scenario: str, seeds: tuple[int, ...]
) -> list[float]:
    """Cost (summed ``info["cost"]``) of a checkpoint on episodes of ``scenario``."""
    from baselines.common.scenarios import make_env
    from baselines.evaluation import rollout
    from baselines.rl.checkpoints import load_agent

    env = make_env(scenario)
    agent = load_agent(checkpoint, env=env)
    costs = [float(rollout(env, agent, seed=s).cost) for s in seeds]
    env.close()
    return costs


def _train_and_evaluate(job: TrainJob) -> dict[str, Any]:
    import numpy as np

    from baselines.common.scenarios import SCENARIOS
    from baselines.rl.training import TrainConfig, train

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
    with (ckpt / "train.log").open("w") as f:
        meta = train(config, log=lambda line: print(line, file=f, flush=True)).metadata
    costs = evaluate(ckpt, job.scenario, job.eval_seeds)
    return {
        "env_id": env_id,
        "eval_costs": costs,
        "eval_cost_mean": float(np.mean(costs)),
        "eval_cost_std": float(np.std(costs)),
        "val_cost": meta.get("best_eval_cost_mean"),
        "best_timesteps": meta.get("best_timesteps"),
        "trained_timesteps": meta.get("trained_timesteps"),
        "train_wall_time": meta.get("wall_time_s"),
    }


def _empty_row(job: TrainJob) -> dict[str, Any]:
    row: dict[str, Any] = {
        k: getattr(job, k) for k in ("algo", "scenario", "seed", "timesteps", "hparams")
    }
    keys = ("env_id", "eval_costs", "eval_cost_mean", "eval_cost_std", "val_cost",
            "best_timesteps", "trained_timesteps", "train_wall_time",
            "wall_time")  # fmt: skip
    row |= dict.fromkeys(keys) | {"checkpoint": job.checkpoint}
    return row | {"eval_seeds": list(job.eval_seeds), "error": None}


def run_train_job(job: TrainJob) -> dict[str, Any]:
    """Train one run, evaluate it; never raises (an error row instead).

    The evaluation log of the training goes to ``CHECKPOINT/train.log``.
    """
    t0 = time.perf_counter()
    row = _empty_row(job)
    try:
        row.update(_train_and_evaluate(job))
    except Exception as e:  # reported in the row, the other jobs go on
        row["error"] = f"{type(e).__name__}: {e}\n{traceback.format_exc(limit=8)}"
    row["wall_time"] = time.perf_counter() - t0
    return row


def failure_row(job: TrainJob, error: str) -> dict[str, Any]:
    """A row for a job whose worker raised or died (no result came back)."""
    return (
        _empty_row(job)
        | dataclasses.asdict(job)
        | {
            "eval_seeds": list(job.eval_seeds),
            "error": error,
        }
    )


# ----------------------------------------------------------------- summarising
def select_best(rows: list[dict[str, Any]], out: Path) -> dict[str, dict[str, Any]]:
    """Copy the lowest-eval-cost checkpoint of each (algorithm, scenario) to OUT/best/.

    Returns ``{"<algo>_<scenario>": row}`` of the selected runs.
    """
    best: dict[str, dict[str, Any]] = {}
    for r in rows:
        if r.get("error") or r.get("eval_cost_mean") is None:
            continue
        name = f"{r['algo']}_{r['scenario']}"
        if name not in best or r["eval_cost_mean"] < best[name]["eval_cost_mean"]:
            best[name] = r
    for name, r in best.items():
        dest = out / "best" / name
        tmp = out / "best" / f".{name}.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.copytree(r["checkpoint"], tmp)
        shutil.rmtree(dest, ignore_errors=True)
        tmp.rename(dest)
    return best


#: Files of a run that a shipped checkpoint keeps (not its train.log).
#: Files of a run copied by :func:`export_runs` (the statistics where there are some).
EXPORTED_FILES = (
    "best_model.zip",
    "metadata.json",
    "obs_statistics.npz",
    "vecnormalize.pkl",
)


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
    beside the training command it already records, ``"test_seeds"`` and
    ``"test_costs"`` (the row's held-out evaluation). A folder is replaced whole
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
        meta = json.loads((tmp / "metadata.json").read_text())
        meta["sweep_command"] = command
        # The sweep's held-out evaluation (the benchmark's episodes), as measured.
        meta["test_seeds"], meta["test_costs"] = r["eval_seeds"], r["eval_costs"]
        cli.atomic_write_text(tmp / "metadata.json", json.dumps(meta, indent=1) + "\n")
        shutil.rmtree(target, ignore_errors=True)
        tmp.rename(target)
    from baselines.rl.checkpoints import model_card

    for group in {t.parent for t in targets}:
        cli.atomic_write_text(group / "README.md", model_card(group))
    return list(targets)


def summarize(rows: list[dict[str, Any]], best: dict[str, dict[str, Any]]) -> str:
    """Markdown table per (algo, scenario): IQM [95 % CI] over seeds x episodes, mean.

    The IQM and its stratified-bootstrap interval (:mod:`baselines.benchmark.
    intervals`, rliable's statistics) are over the matrix of training seeds x
    evaluation episodes (every run evaluated on the same episodes, each episode a
    task); the mean ± std is over the seeds of each run's mean.
    """
    import numpy as np

    from baselines.common.intervals import iqm_interval

    lines = [
        "| algorithm | scenario | eval cost IQM [95 % CI] (seeds x episodes) | "
        "mean ± std over seeds | best seed | best cost | n |",
        "|---|---|---|---|---|---|---|",
    ]
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["algo"], r["scenario"]), []).append(r)
    for (algo, scenario), rs in groups.items():
        ok = [
            r for r in rs if not r.get("error") and r.get("eval_cost_mean") is not None
        ]
        ci, cell, bs, bc = "-", "-", "-", "-"
        if ok:
            v = np.array([r["eval_cost_mean"] for r in ok], dtype=float)
            cell = f"{v.mean():.4g} ± {v.std():.2g}"
            costs = [r.get("eval_costs") or [] for r in ok]
            if costs[0] and all(len(c) == len(costs[0]) for c in costs):
                ci = str(iqm_interval(np.array(costs, dtype=float)))
            if b := best.get(f"{algo}_{scenario}"):
                bs, bc = b["seed"], f"{b['eval_cost_mean']:.4g}"
        n_err = len(rs) - len(ok)
        n = f"{len(ok)}" + (f", {n_err} failed" if n_err else "")
        lines.append(f"| {algo} | {scenario} | {ci} | {cell} | {bs} | {bc} | {n} |")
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
        f"Command: `{prov['command']}` (commit {prov['commit']}, {prov['machine']}, "
        f"{wall:.0f} s wall).", "",
        f"Evaluation cost (summed info['cost']) of each run's selected checkpoint on "
        "the "
        f"held-out seeds {list(range(spec.eval_seeds))} of its training scenario; mean "
        "± std over the training seeds (a run's own cost is its mean over those "
        f"episodes). Budget {spec.timesteps} env steps per run; overrides "
        f"`{spec.hparams_json}`.", "",
        table, "", "## Best checkpoints", "",
    ]  # fmt: skip
    md += [
        f"- `best/{name}/` (seed {r['seed']}, cost {r['eval_cost_mean']:.4g}): "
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
    return f"eval cost {row['eval_cost_mean']:.4g} ({wall:.0f} s)"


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
    interrupted sweep (``KeyboardInterrupt`` propagates) resumes where it stopped.

    Parameters
    ----------
    jobs : list of TrainJob
        From :func:`build_jobs`.
    out : Path
        The sweep's folder.
    backend, workers, address
        As :func:`baselines.common.backends.run` (``retries=1``).
    resume : bool
        Keep the finished rows of the log and run only the missing jobs.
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
        stream = run(todo, run_train_job, backend=backend, workers=workers,
                     address=address, retries=1)  # fmt: skip
        for i, (job, res) in enumerate(stream, 1):
            row = failure_row(job, str(res)) if isinstance(res, JobFailure) else res
            cli.append_jsonl(f, row)
            results[job.key] = row
            say(f"[{i}/{len(todo)}] {job.algo} {job.scenario} seed {job.seed}: "
                f"{_status(row)}")  # fmt: skip
    return [results[j.key] for j in jobs if j.key in results]
