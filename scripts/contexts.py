"""Context sets (CARL's protocol): agents and adaptation off the training range.

    python scripts/contexts.py                         # 100 seeds of every set
    python scripts/contexts.py --seeds 3 --sets interpolation gain_low --out /tmp/c
    python scripts/contexts.py --resume                # finish an interrupted run
    python scripts/contexts.py --doc docs/CONTEXTS.md  # also write the page

For each context set of baselines.benchmark.contexts (interpolation and the
extrapolation sets over the change's A size, its B gain and its time), each scripted
controller and every training seed of every EHA-Random-v0 agent group of MODELS_DIR,
one episode per seed: its post-change cost, its ratio to the oracle's on the same
episode and whether it was lost. Rows go to OUT/results.jsonl as they finish
(--resume keeps them); the tables go to stdout and OUT/summary.md.

--doc PAGE writes the whole page PAGE from the run's rows, and the rows it is made
of (PAGE's folder/contexts/results.csv.gz) with the run's record (run.json) beside
them: tests/test_contexts.py checks that the page is what they give.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from baselines import cli  # noqa: E402
from baselines.benchmark import contexts  # noqa: E402


@dataclass
class Args:
    """Command-line arguments of the context-set run."""

    out: str = "contexts_results"
    """Output folder."""
    seeds: int = 100
    """Episodes of each set (its first seeds; 1-1000)."""
    sets: list[str] = field(default_factory=lambda: list(contexts.EVALUATED_SETS))
    """Context sets to run (baselines.benchmark.contexts.CONTEXT_SETS; default all
    but train)."""
    controllers: list[str] = field(
        default_factory=lambda: list(contexts.DEFAULT_CONTROLLERS)
    )
    """Scripted controllers (baselines.benchmark.contexts.CONTROLLERS; the ratio
    needs oracle)."""
    agents: list[str] | None = None
    """Agent groups of MODELS_DIR to run (default: every EHA-Random-v0 group
    without notification; 'none' for none)."""
    models_dir: str = str(Path(__file__).resolve().parents[1] / "models")
    """Where the agents' checkpoints are (<group>/seed<k>/best_model.zip)."""
    backend: Literal["serial", "process", "ray"] = "process"
    """Where jobs run: serial, process (a local pool) or ray."""
    workers: int | None = None
    """Jobs at once for process/ray (default: all cores)."""
    address: str | None = None
    """Ray cluster address for --backend ray (default: a local cluster)."""
    resume: bool = False
    """Keep the finished rows of OUT/results.jsonl and run only the missing jobs."""
    doc: str | None = None
    """Also write the whole page to this file (e.g. docs/CONTEXTS.md), with its rows
    and run record in its folder's contexts/."""
    no_progress: bool = False
    """No progress bar."""


def parse_args(argv: list[str] | None = None) -> Args:
    """Parse and check the command line (bad values exit with a message)."""
    parser = cli.build_parser(Args, description=__doc__)
    args = cli.parse(Args, argv, parser)
    if args.workers is not None and args.workers < 1:
        parser.error(f"--workers must be >= 1, got {args.workers}")
    groups = contexts.agent_groups(args.models_dir)
    if args.agents is None:
        args.agents = list(groups)
    elif args.agents == ["none"]:
        args.agents = []
    for name, given, known in (
        ("sets", args.sets, list(contexts.CONTEXT_SETS)),
        ("controllers", args.controllers, list(contexts.CONTROLLERS)),
        ("agents", args.agents, list(groups)),
    ):
        bad = [x for x in given if x not in known]
        if bad or (not given and name == "sets"):
            what = f"unknown {bad}" if bad else "names nothing"
            parser.error(f"--{name}: {what}; expected some of {known}")
    for s in args.sets:
        try:
            contexts.set_seeds(s, args.seeds)
        except ValueError as e:
            parser.error(f"--seeds: {e}")
    if args.address is not None and args.backend != "ray":
        parser.error(f"--address needs --backend ray, got --backend {args.backend}")
    from baselines.common.backends import check_backend

    try:  # before any work: Ray asked for without the extra
        check_backend(args.backend, args.workers, args.address)
    except (ValueError, ImportError) as e:
        parser.error(f"--backend {args.backend}: {e}")
    return args


def _key(row: dict[str, Any]) -> tuple[str, str, int]:
    return (row["context"], row["controller"], int(row["seed"]))


def main(argv: list[str] | None = None) -> int:
    """Run the missing jobs, then write and print the tables (and the page)."""
    import os

    args = parse_args(argv)
    out = cli.require_writable_dir(args.out)
    groups = contexts.agent_groups(args.models_dir)
    agents = {n: p for g in args.agents for n, p in groups[g].items()}
    jobs = contexts.build_jobs(args.controllers, args.sets, args.seeds, agents)
    log = out / "results.jsonl"
    done = cli.load_done(log, _key) if args.resume else {}
    cli.rewrite_jsonl(log, done.values())
    todo = [j for j in jobs if j.key not in done]
    print(f"{len(jobs)} jobs ({len(jobs) - len(todo)} already done)", file=sys.stderr)
    prov = cli.provenance()  # before the run: the code that produced the rows
    t0 = time.perf_counter()
    rows = dict(done)
    with (
        log.open("a") as f,
        cli.progress(len(todo), enabled=not args.no_progress) as bar,
    ):
        for row in contexts.run_context_jobs(
            todo, args.backend, args.workers, args.address
        ):
            cli.append_jsonl(f, row)
            rows[_key(row)] = row
            bar.update(1)
    wall = time.perf_counter() - t0
    chosen = [rows[j.key] for j in jobs if j.key in rows]
    errors = [r for r in chosen if r.get("error")]
    for r in errors:
        print(f"error in {_key(r)}: {r['error']}", file=sys.stderr)
    ok = [r for r in chosen if not r.get("error")]
    run = {
        **{k: prov[k] for k in ("command", "commit", "created", "machine", "versions")},
        "seeds": args.seeds,
        "cpu_s": sum(float(r.get("cpu_time") or 0.0) for r in ok),
        "wall_s": wall,
        "workers": 1 if args.backend == "serial" else args.workers or os.cpu_count(),
        "backend": args.backend,
        "resumed_rows": len(jobs) - len(todo),
    }
    page = contexts.render_page(ok, run)
    cli.atomic_write_text(out / "summary.md", page)
    if args.doc:
        data = Path(args.doc).parent / "contexts"
        data.mkdir(parents=True, exist_ok=True)
        contexts.write_rows(data / "results.csv.gz", ok)
        cli.atomic_write_json(data / "run.json", run, indent=1)
        # The page from the rows as written (what the test reads back).
        rows_back = contexts.read_rows(data / "results.csv.gz")
        cli.atomic_write_text(args.doc, contexts.render_page(rows_back, run))
    print(page)
    return 1 if errors else 0


if __name__ == "__main__":
    raise SystemExit(main())
