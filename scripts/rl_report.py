"""RL report: learning curves and selected models of many training runs.

    python scripts/rl_report.py                                    # the committed agents (models/)
    python scripts/rl_report.py --folders sweep_results --out rl_report  # a sweep's runs

Reads every run's metadata.json below the given folders (its periodic validation:
env steps, mean validation cost), groups the runs by (algorithm, training env), and
writes to OUT/: sample_efficiency.png (validation cost against env steps, IQM over
training seeds with 95 % stratified-bootstrap bands, one panel per training env),
report.md (the table of each group's selected models at the common budget of its
training env: IQM [95 % CI] over seeds of the best validation cost up to that step,
median, seeds, training time; the command, commit and versions). The library is baselines.rl.curves.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from baselines import cli  # noqa: E402


@dataclass
class Args:
    """Arguments of the report."""

    folders: list[str] = field(default_factory=lambda: ["models"])
    """folders holding runs (any depth): models/, a sweep's output folder"""
    out: str = "rl_report"
    """output folder"""
    reps: int = 2000
    """bootstrap resamples per interval"""
    readme: str | None = None
    """also write the table of the agent folders (their protocol and test costs) between
    the markers of this page (the published one: models/README.md)"""


def main(argv: list[str] | None = None) -> int:
    p = cli.Parser(Args, prog="rl_report.py", description=__doc__)
    args = p.parse(argv)
    p.check_at_least(args, 1, "reps")
    from baselines.rl.curves import (
        curves,
        final_table,
        find_runs,
        sample_efficiency_figure,
    )

    try:
        runs = find_runs(args.folders or ["models"])
    except (FileNotFoundError, ValueError) as e:
        p.error(str(e))
    if not runs:
        p.error(f"no training runs (metadata.json with evaluations) in {args.folders}")
    out = cli.require_writable_dir(args.out)
    fig = sample_efficiency_figure(curves(runs, reps=args.reps))
    fig.savefig(out / "sample_efficiency.png", dpi=100)
    table = final_table(runs, reps=args.reps)
    prov = cli.provenance()
    prov.pop("commit", None)
    text = "\n".join(
        [
            "# RL training report",
            "",
            f"Command: `{prov['command']}`; {len(runs)} runs.",
            "",
            "Best validation cost of each run at the common budget of its "
            "training env (the model it keeps). Which runs were validated on "
            "episodes that are no test episode "
            "(baselines.rl.episodes.validation_episodes): the protocol column of "
            "models/README.md.",
            "",
            table,
            "",
            "![sample efficiency](sample_efficiency.png)",
            "",
            "```",
            json.dumps(prov, indent=1),
            "```",
            "",
        ]
    )
    cli.atomic_write_text(out / "report.md", text)
    if args.readme:
        from baselines.rl.checkpoints import AGENTS_TABLE_MARKERS, agents_table

        page = Path(args.readme)
        block = agents_table(args.folders[0])
        cli.atomic_write_text(
            page, cli.replace_between(page.read_text(), *AGENTS_TABLE_MARKERS, block)
        )
    print(table)
    print(f"\n{len(runs)} runs -> {out}/ (report.md, sample_efficiency.png)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
