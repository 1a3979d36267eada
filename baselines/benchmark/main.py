"""The main job: every controller and agent on the same episodes, against the bound.

``python scripts/benchmark.py`` and the ``eha-benchmark`` command run :func:`main`::

    eha-benchmark                # the defaults: every controller and agent, every
                                 # scenario, 20 seeds (5 per agent)
    eha-benchmark --quick        # smoke run: 1 seed, the paper scenario
    eha-benchmark --publish      # the defaults into docs/benchmark and the README
    eha-benchmark --agent runs/x/best_model.zip --resume

Scenarios (all 6 by default): paper (EHA-v0, H -> H' at 25 s), printed (the models
as printed), random (EHA-Random-v0), random_parameters (random's episodes with the
true parameters observed), noise (50 um sensor noise), physical_v1 (EHA-Physical-v1,
the rig: no bound and no MPC); --faults adds 6 fault scenarios. Controllers: fixed,
self_tuning and oracle pole placement, the same tuned to the cost (fixed_tuned,
self_tuning_tuned, oracle_tuned), oracle_mpc (knows the plant, 10-step horizon, sees
no reference preview) and oracle_mpc_preview (the same MPC, seeing r(k+1..k+10)), and
every agent in models/ (and each --agent).

Each run writes, in its output folder, results.jsonl (rows appended as jobs finish:
--resume finishes an interrupted run), results.json, results.csv, summary.md,
headline.md (the README's table) and the figures.
"""

from __future__ import annotations

import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

from tyro.conf import UseAppendAction

from baselines import cli

#: The repository (the models/ folder, README.md and docs/benchmark of --publish).
ROOT = Path(__file__).resolve().parents[2]

DEFAULT_SCENARIOS = (
    "paper",
    "printed",
    "random",
    "random_parameters",
    "noise",
    "physical_v1",
)


@dataclass
class Args:
    """Command-line arguments of the benchmark."""

    out: str = "benchmark_results"
    """output folder"""
    seeds: int = 20
    """number of seeds: episodes 0..seeds-1 of each scenario (scripted controllers)"""
    agent_seeds: int = 5
    """episodes 0..agent_seeds-1 for each RL checkpoint (an agent of 5 training seeds
    then gives 25 episodes per scenario)"""
    scenarios: list[str] = field(default_factory=lambda: list(DEFAULT_SCENARIOS))
    """scenarios to run (any of baselines.common.scenarios.SCENARIOS)"""
    controllers: list[str] | None = None
    """controllers to run (default: every scripted controller and every agent)"""
    agent: UseAppendAction[list[str]] = field(default_factory=list)
    """extra checkpoint (path to a best_model.zip) to evaluate; repeatable"""
    models_dir: str = "models"
    """folder of the checkpoints (every */best_model.zip and */seed*/best_model.zip is
    an agent); the default is the repository's models/, from any working folder"""
    backend: Literal["serial", "process", "ray"] = "process"
    """where jobs run: serial (this process), process (a local process pool) or ray
    (a Ray cluster, docs/CLUSTER.md); the rows are the same on every backend"""
    address: str | None = None
    """Ray cluster address for --backend ray, e.g. auto or HOST:6379 (default: a local
    Ray cluster for this run)"""
    workers: int | None = None
    """most jobs at once: process pool size, or cap on Ray tasks (default: all cores,
    or all the Ray cluster's CPUs)"""
    resume: bool = False
    """keep the rows already in OUT/results.jsonl and run only the missing jobs"""
    quick: bool = False
    """smoke run: 1 seed, the paper scenario only"""
    faults: bool = False
    """add the 6 fault scenarios of baselines.common.scenarios.FAULT_SCENARIOS"""
    no_figures: bool = False
    """skip the figures (and the re-runs of resumed episodes that feed them)"""
    no_progress: bool = False
    """no progress bar on stderr"""
    publish: bool = False
    """write the published results: --out docs/benchmark and the README's headline
    table (between its markers); needs the defaults otherwise"""


def parse_args(argv: list[str] | None = None) -> Args:
    """The checked arguments (SystemExit naming a bad value)."""
    p = cli.Parser(Args, prog="benchmark.py", description=__doc__)
    args = p.parse(argv)
    p.check_at_least(args, 1, "seeds", "agent_seeds", "workers")
    if not args.scenarios:
        from baselines.common.scenarios import SCENARIOS

        p.error(f"--scenarios names nothing; expected some of {sorted(SCENARIOS)}")
    if args.controllers == []:
        p.error("--controllers names nothing; name some, or leave it out for all")
    from baselines.common.backends import check_backend

    try:  # before any work: a bad choice, or Ray asked for without the extra
        check_backend(args.backend, args.workers, args.address)
    except (ValueError, ImportError) as e:
        p.error(f"--backend {args.backend}: {e}")
    if args.publish:  # the defaults only, into docs/benchmark
        kept = {
            k: getattr(args, k)
            for k in ("backend", "workers", "address", "no_progress")
        }
        if args != Args(publish=True, **kept):
            p.error("--publish writes the published tables: give it with the defaults")
        args.out = str(ROOT / "docs" / "benchmark")
    if args.quick:
        args.scenarios, args.seeds, args.agent_seeds = ["paper"], 1, 1
    if args.models_dir == "models" and not Path("models").is_dir():
        args.models_dir = str(ROOT / "models")  # run from another folder
    return args


def build_jobs(args: Args) -> tuple[list[Any], list[str], list[str]]:
    """The jobs, scenarios and controllers of a run (SystemExit on a bad name)."""
    from baselines.benchmark import jobs as bj

    try:
        scenarios = bj.resolve_scenarios(args.scenarios, faults=args.faults)
        agents = bj.discover_agents(args.models_dir)
        if not agents and not args.agent and args.controllers is None:
            print(f"note: no checkpoints under {args.models_dir!r}", file=sys.stderr)
        for path in args.agent:
            if not Path(path).is_file():
                raise ValueError(f"checkpoint {path!r} does not exist")
            agents[bj.agent_name(path)] = path
        controllers = bj.resolve_controllers(args.controllers, agents)
        for c in controllers:  # fail early, here, on a broken checkpoint
            if c in agents and any(bj.agent_fits(agents[c], s) for s in scenarios):
                bj.check_agent(c, agents[c])
    except (ValueError, ImportError) as e:
        raise SystemExit(f"error: {e}") from e
    jobs = bj.plan_jobs(
        scenarios, controllers, args.seeds, agents, agent_seeds=args.agent_seeds
    )
    if not jobs:
        raise SystemExit(
            f"error: no jobs: none of the controllers {controllers} runs on the "
            f"scenarios {scenarios}"
        )
    ran = [c for c in controllers if any(j.controller == c for j in jobs)]
    # The tables show an agent's training seeds together (ppo_eha_v0_seed0..4 as
    # ppo_eha_v0).
    return jobs, scenarios, list(dict.fromkeys(bj.agent_group(c) for c in ran))


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; 0, or 1 when a job failed, 130 when interrupted."""
    args = parse_args(argv)
    from baselines.benchmark import jobs as bj
    from baselines.benchmark.aggregate import publish_headline, write_results
    from baselines.benchmark.runner import load_rows, run_benchmark

    out = cli.require_writable_dir(args.out)
    jobs, scenarios, controllers = build_jobs(args)
    log = out / "results.jsonl"

    def announce(n: int, n_done: int) -> None:
        print(
            f"{n} jobs ({n_done} already done), backend {args.backend}", file=sys.stderr
        )

    try:
        run = run_benchmark(
            jobs, log, resume=args.resume, trajectories=not args.no_figures,
            backend=args.backend, workers=args.workers, address=args.address,
            show_progress=not args.no_progress, announce=announce,
        )  # fmt: skip
    except KeyboardInterrupt:
        kept = len(load_rows(log))
        print(
            f"\ninterrupted: {kept} rows kept in {log}; finish with --resume",
            file=sys.stderr,
        )
        return 130
    prov = {**cli.provenance(), "wall_time_s": run.wall_time_s}
    table = write_results(out, run.rows, asdict(args), prov, scenarios, controllers)
    figs: list[str] = []
    if not args.no_figures:
        from baselines.benchmark.figures import make_figures

        by_group = {bj.agent_group(c): t for c, t in run.trajectories.items()}
        trajectories = {c: by_group[c] for c in controllers if c in by_group}
        figs = make_figures(out, trajectories, run.rows, scenarios, controllers)
    if args.publish:
        publish_headline(ROOT / "README.md", run.rows)
    print(table)
    n_err = sum(1 for r in run.rows if r.get("error"))
    files = ["results.jsonl", "results.json", "results.csv", "summary.md",
             "headline.md", *figs]  # fmt: skip
    done = f"\n{len(run.rows)} rows in {run.wall_time_s:.1f} s -> {out}/"
    print(
        done
        + f" ({', '.join(files)})"
        + (f"; {n_err} failed jobs (see summary.md)" if n_err else "")
    )
    return 1 if n_err else 0
