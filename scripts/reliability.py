"""Reliability figures: change detection, long runs, faults, input validation.

    python scripts/reliability.py              # defaults: a few minutes on 2 cores
    python scripts/reliability.py --quick      # smoke run (seconds)
    python scripts/reliability.py --out my_dir --seeds 20

Measures

(a) the change detector of the SelfTuningController (its default, "innovation", and
    "cusum"): false alarms on a stationary noisy plant (EHA-v0 with change_time=None
    and 50 um sensor noise), per hour and per 50 s episode, and the detection delay
    after the paper's change at 25 s (noisy and noise-free), median and max over seeds;
(b) long runs: random actions across resets on EHA-v0 and EHA-Random-v0, and
    self-tuning episodes on EHA-Random-v0 (steps, episodes, resets, non-finite values,
    terminations, wall time);
(c) each default fault of eha_gym.faults against the fixed, self-tuning and oracle
    controllers: terminated or not, cost, and cost over the clean episode's
    clairvoyant optimum (baselines.optimal.clairvoyant_optimum);
(d) every bad input of a table, and the exception and message it gets;
(e) the self-tuning presets (paper default, robust, rig, spikes) under the spikes
    fault with 50 um sensor noise, --spike-seeds seeds (default 100): episodes lost,
    false alarms per hour with their exposure, delay to the paper's change.

--parts picks some of them (e.g. --parts spikes); --doc docs/RELIABILITY.md also
writes the tables into that page's sections between their markers (spikes; the rest).

Writes reliability.json and reliability.md into --out and prints the tables. The
measurements live in baselines.benchmark.reliability.
"""

from __future__ import annotations

import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal, get_args

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from baselines import cli  # noqa: E402

Part = Literal["detectors", "long_run", "faults", "validation", "spikes"]
PARTS = get_args(Part)
SPIKES_BEGIN = "<!-- BEGIN reliability section: spikes -->"
SPIKES_END = "<!-- END reliability section: spikes -->"
RUN_MARKERS = ("<!-- BEGIN reliability section: run -->",
               "<!-- END reliability section: run -->")  # fmt: skip


@dataclass
class Args:
    """Command-line arguments of the reliability run."""

    out: str = "reliability_results"
    """output folder"""
    seeds: int = 20
    """seeds (episodes) of the detector and fault measurements"""
    stationary_duration: float = 500.0
    """length of each stationary (no-change) episode of the false-alarm rate [s]"""
    long_steps: int = 200_000
    """random-action steps of the long run (half on EHA-v0, half on EHA-Random-v0)"""
    long_episodes: int = 100
    """self-tuning episodes of the long run on EHA-Random-v0"""
    spike_seeds: int = 100
    """seeds of the spikes measurement (e)"""
    spike_first_seed: int = 1000
    """first seed of the spikes measurement (1000: report seeds; chosen on 0-99)"""
    spike_stationary_duration: float = 120.0
    """length of each no-change episode of the spikes measurement [s]"""
    parts: list[Part] = field(default_factory=lambda: list(PARTS))
    """parts to run"""
    doc: str | None = None
    """also write the tables into this page's sections (spikes; the other parts)"""
    quick: bool = False
    """smoke run (seconds): 2 seeds, 20 s stationary episodes, 10,000 steps, 3
    episodes"""


def parse_args(argv: list[str] | None = None) -> Args:
    p = cli.Parser(Args, prog="reliability.py", description=__doc__)
    args = p.parse(argv)
    if args.quick:
        args.seeds, args.stationary_duration = 2, 20.0
        args.long_steps, args.long_episodes = 10_000, 3
        args.spike_seeds, args.spike_stationary_duration = 2, 20.0
    p.check_at_least(args, 1, "seeds", "long_episodes")
    p.check_at_least(args, 2, "long_steps")
    p.check_at_least(args, 1, "spike_seeds")
    for name in ("stationary_duration", "spike_stationary_duration"):
        if not getattr(args, name) > 0:
            flag = "--" + name.replace("_", "-")
            p.error(f"{flag} must be > 0, got {getattr(args, name)}")
    return args


def main(argv: list[str] | None = None) -> dict[str, Any]:
    args = parse_args(argv)
    from baselines.benchmark import reliability as rel

    out = cli.require_writable_dir(args.out)
    t0 = time.perf_counter()
    results: dict[str, Any] = {"args": asdict(args), "provenance": cli.provenance()}
    runs = {
        "detectors": lambda: rel.detector_figures(args.seeds, args.stationary_duration),
        "long_run": lambda: rel.long_run_figures(args.long_steps, args.long_episodes),
        "faults": lambda: rel.fault_figures(args.seeds),
        "validation": rel.validation_table,
        "spikes": lambda: rel.spike_figures(
            args.spike_seeds,
            args.spike_stationary_duration,
            first_seed=args.spike_first_seed,
        ),
    }
    for part in args.parts:
        results[part] = runs[part]()
    results["wall_s"] = time.perf_counter() - t0
    prov = results["provenance"]
    header = (
        f"Command: `{prov['command']}`  \n{prov['machine']}, "
        f"{results['wall_s']:.0f} s\n\n"
    )
    md = header + rel.render(results)
    if args.doc:  # the spikes part into its section, the others into theirs
        page = Path(args.doc)
        text = page.read_text()
        if "spikes" in results:
            block = (header + rel.render_spikes(results["spikes"])).rstrip("\n")
            text = cli.replace_between(text, SPIKES_BEGIN, SPIKES_END, block)
        others = {k: v for k, v in results.items() if k != "spikes"}
        if any(p in others for p in ("detectors", "long_run", "faults", "validation")):
            block = (header + rel.render(others)).rstrip("\n")
            text = cli.replace_between(text, *RUN_MARKERS, block)
        cli.atomic_write_text(page, text)
    cli.atomic_write_json(out / "reliability.json", results, indent=2, default=str)
    cli.atomic_write_text(out / "reliability.md", md)
    print(md)
    return results


if __name__ == "__main__":
    main()
