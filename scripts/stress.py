"""Stress suite: every scripted controller on seeded families of plant changes.

    python scripts/stress.py                          # 100 seeds, the ARX families
    python scripts/stress.py --seeds 2 --families gain_b --out /tmp/s   # smoke run
    python scripts/stress.py --first-seed 100 --controllers self_tuning_mm oracle  # unseen seeds
    python scripts/stress.py --resume                 # finish an interrupted run
    python scripts/stress.py --doc docs/STRESS.md     # also write the committed table
    python scripts/stress.py --families rig rig_seal_wear --doc docs/STRESS.md
                                                      # the rig's section (EHA-Physical-v1)

For each (family, controller, seed) of baselines.benchmark.stress one episode: its
post-change cost (from the first change to the end), its ratio to the oracle with the
same desired polynomial, and whether it was lost at the safety bound. Rows go to
OUT/results.jsonl as they finish (--resume keeps them); the table per (family,
controller) goes to stdout, OUT/summary.md and OUT/summary.json (and --doc).

The page of --doc has one section for the ARX families and one for the rig
families (EHA-Physical-v1, baselines.benchmark.stress.RIG_FAMILIES), each between
its markers; a run replaces its own section and keeps the other. A run with --doc
takes families of one kind only.
"""

from __future__ import annotations

import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from baselines import cli  # noqa: E402
from baselines.benchmark import stress  # noqa: E402
from baselines.benchmark import stress_summary as report  # noqa: E402


@dataclass
class Args(cli.BackendOptions):
    """Command-line arguments of the stress suite."""

    out: str = "stress_results"
    """Output folder."""
    seeds: int = 100
    """Number of seeds (episodes first_seed..first_seed+seeds-1 of each family)."""
    first_seed: int = 0
    """First seed (e.g. 100 for unseen instances of families tuned on 0-99)."""
    families: list[str] = field(default_factory=lambda: list(stress.ARX_FAMILIES))
    """Families to run (see baselines.benchmark.stress.FAMILIES; default the ARX
    ones, the rig's are RIG_FAMILIES)."""
    controllers: list[str] = field(
        default_factory=lambda: list(stress.DEFAULT_CONTROLLERS)
    )
    """Controllers (any of baselines.benchmark.stress.CONTROLLERS), or RL agents of
    MODELS_DIR by group (ppo_eha_v0: all its training seeds) or seed
    (ppo_eha_v0_seed0); an agent plays the families of its training plant."""
    models_dir: str = str(Path(__file__).resolve().parents[1] / "models")
    """Where the agents' checkpoints are (<group>/seed<k>/best_model.zip)."""
    doc: str | None = None
    """Also write the Markdown summary to this file (e.g. docs/STRESS.md)."""
    no_progress: bool = False
    """No progress bar."""


def parse_args(argv: list[str] | None = None) -> Args:
    """Parse and check the command line (bad values exit with a message)."""
    parser = cli.Parser(Args, description=__doc__)
    args = parser.parse(argv)
    if args.seeds < 1:
        parser.error(f"--seeds must be >= 1, got {args.seeds}")
    if args.workers is not None and args.workers < 1:
        parser.error(f"--workers must be >= 1, got {args.workers}")
    if args.first_seed < 0:
        parser.error(f"--first-seed must be >= 0, got {args.first_seed}")
    from baselines.benchmark.jobs import agent_group, discover_agents

    agents = discover_agents(args.models_dir)
    groups = sorted({agent_group(n) for n in agents} | set(agents))
    for name, given, known in (
        ("families", args.families, list(stress.FAMILIES)),
        ("controllers", args.controllers, [*stress.CONTROLLERS, *groups]),
    ):
        bad = [x for x in given if x not in known]
        if bad or not given:
            what = f"unknown {bad}" if bad else "names nothing"
            parser.error(f"--{name}: {what}; expected some of {known}")
    if args.doc and report.doc_section(args.families) is None:
        parser.error(
            "--doc: run the ARX families and the rig families (RIG_FAMILIES) "
            f"separately, one section each; got {args.families}"
        )
    parser.check_backend(args)
    return args


def _key(row: dict[str, Any]) -> tuple[str, str, int]:
    return (row["family"], row["controller"], int(row["seed"]))


def _common_notes() -> str:
    """NOTES without its sentences on the ARX families' reference steps."""
    return report.NOTES.split(" The default reference")[0] + "\n"


def render_doc(summary: list[dict[str, Any]], prov: dict[str, Any], args: Args,
               wall: float, n_rows: int, n_run: int) -> str:  # fmt: skip
    """The Markdown section: families, definitions, provenance and the table."""
    rig = report.doc_section(args.families) == "rig"
    fams = "\n".join(
        f"| `{n}` | {stress.FAMILIES[n].description} |" for n in args.families
    )
    vers = ", ".join(f"{k} {v}" for k, v in prov["versions"].items() if v)
    head = (
        "## Rig families (EHA-Physical-v1)\n\n"
        if rig
        else "# Stress suite\n\nGenerated by `scripts/stress.py`; do not edit by "
        "hand.\n\n"
    )
    return (
        head
        + f"| family | episode drawn from the seed |\n|---|---|\n{fams}\n\n"
        + (f"{_common_notes()}\n{report.RIG_NOTES}\n" if rig else f"{report.NOTES}\n")
        + f"Command: `{prov['command']}`  \n"
        f"Seeds {args.first_seed}-{args.first_seed + args.seeds - 1} of every "
        "family; controllers "
        f"{', '.join(args.controllers)}; {n_rows} episodes, {n_run} of them run by "
        f"this command in {wall:.0f} s on {prov['machine']} (backend "
        f"{args.backend}; the others were already in the log, --resume).  \n"
        f"{prov['created']}.  \nVersions: {vers}.\n\n"
        + report.render_table(summary)
        + "\n"
        + (report.render_gap_table if rig else report.render_transient_table)(summary)
    )


def main(argv: list[str] | None = None) -> int:
    """Run the missing jobs, then write and print the summary."""
    args = parse_args(argv)
    out = cli.require_writable_dir(args.out)
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    jobs = stress.build_jobs(args.controllers, args.families, seeds, args.models_dir)
    log = out / "results.jsonl"
    done, todo = cli.pending(log, jobs, _key, args.resume)
    prov = cli.provenance()  # before the run: the code that produced the rows
    t0 = time.perf_counter()
    rows = dict(done)
    with (
        log.open("a") as f,
        cli.progress(len(todo), enabled=not args.no_progress) as bar,
    ):
        for row in stress.run_stress_jobs(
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
    summary = report.summarize(chosen)
    doc = render_doc(summary, prov, args, wall, len(chosen), len(todo))
    cli.atomic_write_text(out / "summary.md", doc)
    cli.atomic_write_json(
        out / "summary.json",
        {"args": asdict(args), "provenance": prov, "wall_s": wall, "summary": summary},
        indent=2,
    )
    if args.doc:
        report.write_doc_section(
            args.doc, report.doc_section(args.families) or "arx", doc
        )
    print(doc)
    return 1 if errors else 0


if __name__ == "__main__":
    raise SystemExit(main())
