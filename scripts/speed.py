"""Throughput of the envs and of training, side by side.

    python scripts/speed.py            # everything, 5 repeats (a few minutes)
    python scripts/speed.py --quick    # ~10 s: 3 repeats, N <= 1024, no PPO/benchmark

In one process, each figure repeated (median and min/max over the repeats):

- single-env steps/s of EHA-v0 and CartPole-v1 with random actions drawn ahead from a
  seeded generator, reset on terminated or truncated;
- vector env-steps/s of the native ``EHAVectorEnv`` (float64 and float32
  observations) at N = 8192 with random actions (autoresets), next to Gymnasium's
  ``CartPoleVectorEnv`` and the step with its observation unwritten (the floor);
- EHA-Physical-v1 with random actions: the single env, the native vector env
  (``HydraulicVectorEnv``) at N = 1024 and its kernel (``core.hydraulics.step_batch``)
  alone, per env-step (the physics compiled by numba where it is installed);
- PPO training steps/s through SB3's ``make_vec_env`` (torch threads 1);
- the wall time of ``python scripts/benchmark.py --quick --no-figures`` (subprocess).

Prints a table with ratios measured in the same run and writes ``speed.json`` (with
versions, commit, command and machine). Parts whose dependencies are missing print
``skipped: why``. The machine may be shared: compare ratios, not absolute figures.
The cases live in benchmarks/speed.py.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from baselines import cli  # noqa: E402
from benchmarks.speed import SpeedConfig, ratios, run_all, table  # noqa: E402

#: The measurement groups --doc lists beside the ratios.
DOC_GROUPS = ("physical", "ppo", "benchmark")
#: The lines between which --doc writes the table.
DOC_MARKERS = ("<!-- speed-table:start (written by scripts/speed.py --doc) -->",
               "<!-- speed-table:end -->")  # fmt: skip


@dataclass
class Args(SpeedConfig):
    """Command-line arguments of the speed benchmark (the sizes of SpeedConfig)."""

    quick: bool = False
    """~10 s: 3 repeats, N up to 1024, fewer steps, no PPO and no benchmark"""
    out: str = "speed.json"
    """where to write the results (JSON)"""
    doc: str | None = None
    """also write the table, with the command and the machine's load, between the
    markers of this page (the published one: docs/SPEED.md)"""


def parse_args(argv: list[str] | None = None) -> Args:
    p = cli.Parser(Args, prog="speed.py", description=__doc__)
    args = p.parse(argv)
    p.check_at_least(args, 1, "repeats", "n_envs", "single_steps", "vector_steps",
                     "ppo_timesteps", "ppo_n_envs", "physical_n_envs", "physical_steps")  # fmt: skip
    if args.quick:
        args.repeats = min(args.repeats, 3)
        args.n_envs = min(args.n_envs, 1024)
        args.single_steps = min(args.single_steps, 3000)
        args.physical_steps = min(args.physical_steps, 100)
        args.no_ppo = args.no_benchmark = True
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    cfg = SpeedConfig(
        **{f.name: getattr(args, f.name) for f in dataclasses.fields(SpeedConfig)}
    )
    t0 = time.perf_counter()
    print(
        f"speed: {args.repeats} repeats{' (quick)' if args.quick else ''}", flush=True
    )
    res = run_all(cfg)
    rat = ratios(res, cfg)
    text = table(res, rat)
    print()
    print(text)
    record = {
        **cli.provenance(),
        "args": asdict(args),
        "wall_time_s": time.perf_counter() - t0,
        "cpu_count": os.cpu_count(),
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "results": res.rows,
        "skipped": res.skipped,
        "ratios": dict(rat),
    }
    cli.atomic_write_json(Path(args.out), record, indent=2)
    if args.doc:
        load = ", ".join(f"{x:.1f}" for x in record["load_average"] or [])
        head = (f"`{record['command']}` on {record['machine']} (load average "
                f"{load}), {record['wall_time_s']:.0f} s:")  # fmt: skip
        page = Path(args.doc)
        # The page: every ratio, and the figures no ratio holds (all in the JSON).
        block = head + "\n\n" + table(res, rat, groups=DOC_GROUPS)
        cli.atomic_write_text(
            page, cli.replace_between(page.read_text(), *DOC_MARKERS, block)
        )
    print(f"\n{len(res.rows)} figures in {record['wall_time_s']:.0f} s -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
