"""Context sets (CARL's protocol): agents and adaptation off the training range.

    python scripts/contexts.py                         # 100 seeds of every set
    python scripts/contexts.py --seeds 3 --sets interpolation gain_low --out /tmp/c
    python scripts/contexts.py --resume                # finish an interrupted run
    python scripts/contexts.py --doc docs/CONTEXTS.md  # also write the page

One episode per seed of each context set (baselines.benchmark.contexts), controller
and agent seed: the stress suite's jobs and rows, to OUT/results.jsonl as they finish
(--resume keeps them); the page to stdout and OUT/summary.md. --doc PAGE also writes
PAGE's generated sections (the rest is hand-written) and, in PAGE's folder/contexts/,
its rows (results.jsonl.gz) and run.json.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from baselines import cli  # noqa: E402
from baselines.benchmark import contexts, stress, stress_summary  # noqa: E402


@dataclass
class Args(cli.BackendOptions):
    """Command-line arguments of the context-set run."""

    out: str = "contexts_results"
    """Output folder."""
    seeds: int = 100
    """Episodes of each set (its first seeds; 1-1000)."""
    sets: list[str] = field(default_factory=lambda: list(contexts.EVALUATED_SETS))
    """Context sets (baselines.benchmark.contexts.CONTEXT_SETS; default all but
    train)."""
    controllers: list[str] | None = None
    """Controllers (baselines.benchmark.stress.CONTROLLERS; the ratio needs oracle)
    and agents of MODELS_DIR by group or seed (default: DEFAULT_CONTROLLERS and every
    EHA-Random-v0 group without notification)."""
    models_dir: str = str(Path(__file__).resolve().parents[1] / "models")
    """Where the agents' checkpoints are (<group>/seed<k>/best_model.zip)."""
    doc: str | None = None
    """Also write the generated sections of this page (e.g. docs/CONTEXTS.md), with
    its rows and run record in its folder's contexts/."""
    no_progress: bool = False
    """No progress bar."""


def parse_args(argv: list[str] | None = None) -> Args:
    """Parse and check the command line (bad values exit with a message)."""
    parser = cli.Parser(Args, description=__doc__)
    args = parser.parse(argv)
    parser.check_at_least(args, 1, "workers")
    if args.controllers is None:
        groups = contexts.agent_groups(args.models_dir)
        args.controllers = [*contexts.DEFAULT_CONTROLLERS, *groups]
    parser.check_names("sets", args.sets, list(contexts.CONTEXT_SETS))
    known = stress.known_controllers(args.models_dir)
    parser.check_names("controllers", args.controllers, known)
    most = min(len(contexts.CONTEXT_SETS[s].seeds) for s in args.sets)
    if not 1 <= args.seeds <= most:
        parser.error(f"--seeds must lie in [1, {most}], got {args.seeds}")
    parser.check_backend(args)
    return args


def main(argv: list[str] | None = None) -> int:
    """Run the missing jobs, then write and print the page."""
    args = parse_args(argv)
    out = cli.require_writable_dir(args.out)
    jobs = []
    for s in args.sets:  # each set its own seeds
        seeds = contexts.CONTEXT_SETS[s].seeds[: args.seeds]
        jobs += stress.build_jobs(args.controllers or [], [s], seeds, args.models_dir)
    prov = cli.provenance()  # before the run: the code that produced the rows
    t0, cpu0 = time.perf_counter(), sum(os.times()[:4])  # this process and its pool
    chosen, n_run = stress.run_logged(jobs, out / "results.jsonl", args,
                                      not args.no_progress, contexts.run_context_batch)  # fmt: skip
    ok = [r for r in chosen if not r.get("error")]
    run = {
        **{k: prov[k] for k in ("command", "commit", "created", "machine", "versions")},
        "seeds": args.seeds,
        "cpu_s": sum(os.times()[:4]) - cpu0,
        "wall_s": time.perf_counter() - t0,
        "workers": 1 if args.backend == "serial" else args.workers or os.cpu_count(),
        "backend": args.backend,
        "resumed_rows": len(jobs) - n_run,
    }
    sections = contexts.render_sections(ok, run)
    page = "\n".join(sections.values())
    cli.atomic_write_text(out / "summary.md", page)
    if args.doc:  # the page's generated sections, its rows and run record
        data = Path(args.doc).parent / "contexts"
        data.mkdir(parents=True, exist_ok=True)
        contexts.write_rows(data / "results.jsonl.gz", ok)
        cli.atomic_write_json(data / "run.json", run, indent=1)
        for name, text in sections.items():
            stress_summary.write_doc_section(args.doc, name, text)
    print(page)
    return 1 if any(r.get("error") for r in chosen) else 0


if __name__ == "__main__":
    raise SystemExit(main())
