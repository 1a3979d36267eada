"""Training sweeps: seeds x algorithms x scenarios, each run trained and evaluated.

    python scripts/sweep.py                          # PPO on paper + random, 10 seeds x 300k steps (the protocol)
    python scripts/sweep.py --quick                  # smoke run: 1 tiny PPO run on the paper scenario
    python scripts/sweep.py --algos ppo sac --backend ray --address auto   # 10 PPO and 5 SAC seeds each
    python scripts/sweep.py --algos sac --resume --export models   # ship the runs

Defaults: 300k env steps for every algorithm (MATCHED_TIMESTEPS), 10 seeds for PPO
and RecurrentPPO, 5 for SAC and TD3. Each job trains a run (selection on validation
episodes that are no test episode) into OUT/runs/<algo>_<scenario>_seed<k>_<id>/ and
tests its selected and final checkpoints on the scenario's held-out episodes
(baselines.rl.sweeps.scenario_test_episodes). Rows go to OUT/sweep.jsonl as jobs
finish (--resume skips the finished ones); the lowest-validation-cost run per
(algorithm, scenario) goes to OUT/best/<algo>_<scenario>/; the table (test-cost IQM
[95 % CI] over seeds x distinct episodes) to stdout and OUT/sweep.md. The library is
baselines.rl.sweeps.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from baselines import cli  # noqa: E402
from baselines.common.backends import Backend  # noqa: E402
from baselines.rl.hyperparameters import MATCHED_TIMESTEPS  # noqa: E402
from baselines.rl.sweeps import SweepSpec  # noqa: E402

#: Hyperparameter overrides of --quick (a PPO update every 128 samples).
QUICK_HPARAMS: dict[str, Any] = {
    "n_envs": 2,
    "n_steps": 64,
    "batch_size": 64,
    "n_epochs": 2,
}
#: Budget of --quick [env steps].
QUICK_TIMESTEPS = 2048


@dataclass
class Args:
    """Arguments of the sweep (one docstring per field, as cleanrl)."""

    out: str = "sweep_results"
    """output folder"""
    algos: list[str] = field(default_factory=lambda: ["ppo"])
    """algorithms (baselines.rl.ALGOS: ppo, sac, td3, recurrent_ppo)"""
    scenarios: list[str] = field(default_factory=lambda: ["paper", "random"])
    """training scenarios (baselines.common.scenarios.SCENARIOS); evaluation on the same"""
    seeds: int | None = None
    """training seeds 0..seeds-1 per (algorithm, scenario) (default baselines.rl.SWEEP_SEEDS)"""
    timesteps: int = MATCHED_TIMESTEPS
    """training budget per job [env steps] (default: the matched budget of every algorithm)"""
    hparams: str | None = None
    """hyperparameter overrides for every algorithm: a JSON object or a JSON file"""
    test_episodes: int | None = None
    """held-out test episodes per job: the first N of the scenario's (default all)"""
    val_episodes: int = 3
    """validation episodes per periodic evaluation during training (model selection)"""
    eval_freq: int | None = None
    """validation every this many env steps (default: timesteps / 15, at least 1000)"""
    backend: Backend = "process"
    """serial, process (local pool over all cores) or ray (see docs/CLUSTER.md)"""
    workers: int | None = None
    """jobs at once (default: all cores, or all the Ray cluster's CPUs)"""
    address: str | None = None
    """Ray cluster address for --backend ray (default: a local Ray cluster)"""
    resume: bool = False
    """keep the rows in OUT/sweep.jsonl and run only the missing jobs (an interrupted
    run continues from its last evaluation)"""
    quick: bool = False
    """smoke run: PPO, paper scenario, 1 seed, 2048 steps, 2 test episodes"""
    export: str | None = None
    """copy every finished run to EXPORT/<algo>_<env>/seed<k>/ (the models/ layout the
    benchmark reads as one agent of several training seeds)"""


def parse_args(argv: list[str] | None = None) -> tuple[Args, SweepSpec]:
    """Parse and check the command line (errors exit with a message, before any work)."""
    p = cli.Parser(Args, prog="sweep.py", description=__doc__)
    args = p.parse(argv)
    if args.quick:
        args.algos, args.scenarios, args.seeds = ["ppo"], ["paper"], 1
        args.timesteps, args.test_episodes, args.val_episodes = QUICK_TIMESTEPS, 2, 2
    try:
        overrides = cli.json_object_arg(args.hparams, "hparams")
        spec = SweepSpec(
            algos=args.algos,
            scenarios=args.scenarios,
            seeds=args.seeds,
            timesteps=args.timesteps,
            hparams=({**QUICK_HPARAMS, **overrides} if args.quick else overrides),
            test_episodes=args.test_episodes,
            val_episodes=args.val_episodes,
            eval_freq=args.eval_freq,
        )
        spec.check()
    except ValueError as e:
        p.error(str(e))
    p.check_backend(args)
    return args, spec


def _sweep(args: Args, spec: SweepSpec, out: Path) -> list[dict[str, Any]] | None:
    """The sweep; None when interrupted."""
    from baselines.rl.sweeps import build_jobs, run_sweep

    def echo(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    jobs = build_jobs(spec, out)
    try:
        return run_sweep(jobs, out, backend=args.backend, workers=args.workers,
                         address=args.address, resume=args.resume, echo=echo)  # fmt: skip
    except KeyboardInterrupt:
        echo(f"\ninterrupted: finished rows kept in {out / 'sweep.jsonl'}; "
             "finish with --resume")  # fmt: skip
        return None


def main(argv: list[str] | None = None) -> int:
    """Run the sweep; 0 if every job succeeded, 1 otherwise, 130 if interrupted."""
    args, spec = parse_args(argv)
    from baselines.common.backends import init_ray
    from baselines.rl.sweeps import select_best, write_report

    out = cli.require_writable_dir(args.out)
    t0 = time.perf_counter()
    # One Ray cluster for the search and the sweep.
    started_ray = init_ray(args.address) if args.backend == "ray" else False
    try:
        rows = _sweep(args, spec, out)
    finally:
        if started_ray:
            import ray

            ray.shutdown()
    if rows is None:
        return 130
    best = select_best(rows, out)
    if args.export:  # ValueError (two configurations in one folder) stops here
        from baselines.rl.sweeps import export_runs

        argv_ = ["scripts/sweep.py", *(sys.argv[1:] if argv is None else argv)]
        n = len(export_runs(rows, Path(args.export), cli.provenance(argv_)["command"]))
        print(f"exported {n} runs to {args.export}/", file=sys.stderr)
    wall = time.perf_counter() - t0
    print(write_report(out, rows, best, spec, wall))
    n_err = sum(1 for r in rows if r.get("error"))
    print(
        f"\n{len(rows)} runs in {wall:.1f} s -> {out}/ (sweep.jsonl, sweep.md, best/)"
        + (f"; {n_err} failed jobs (see sweep.md)" if n_err else "")
    )
    return 1 if n_err else 0


if __name__ == "__main__":
    # Run through the importable module, so that what the workers get pickles by
    # reference (not as __main__ objects).
    from scripts import sweep as _sweep_module

    raise SystemExit(_sweep_module.main())
