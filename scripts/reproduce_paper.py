"""Reproduce the paper's Figures 7, 8, 9 and Table 2 (Table 1 on the rig model:
``scripts/calibrate_physical.py``).

    python scripts/reproduce_paper.py                 # writes paper_results/
    python scripts/reproduce_paper.py --out DIR --seed 0

Figures 7/8: the self-tuning controller's estimates of a_i and b_i against time on
EHA-v0 (true values dashed, the change marked). Figure 9: tracking of the fixed and the
self-tuning controller. Table 2: the converged estimates (RMS over the last 5 s before
and after the change) next to the true values. A summary goes to stdout and
``summary.md``.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from baselines.cli import provenance, require_writable_dir  # noqa: E402


@dataclass
class Args:
    """Command-line arguments."""

    out: str = "paper_results"
    """Output folder (created; files in it are overwritten)."""
    seed: int = 0
    """Seed of the episode (matters only with noise)."""
    model_set: Literal["sign-consistent", "printed"] = "sign-consistent"
    """Reading of the paper's models: sign-consistent or printed."""
    noise: float = 0.0
    """Measurement noise std [m] (the paper's simulation: 0)."""


def parse_args(argv: list[str] | None = None) -> Args:
    import tyro

    return tyro.cli(Args, args=argv, description=__doc__)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    import gymnasium as gym

    import eha_gym  # noqa: F401
    from baselines import FixedPolePlacementController, SelfTuningController, rollout
    from eha_gym.rendering import require_matplotlib
    from scripts import _paper_figures as pf

    out = require_writable_dir(args.out)
    plt = require_matplotlib()
    env = gym.make("EHA-v0", model_set=args.model_set, measurement_noise_std=args.noise)
    t0 = time.perf_counter()
    fixed = rollout(env, FixedPolePlacementController(env=env), seed=args.seed)
    stc = rollout(env, SelfTuningController.paper(env=env), seed=args.seed)
    pf.figures_estimates(stc, out, plt)
    pf.figure_tracking(fixed, stc, out, plt)
    rows = pf.table2(stc)
    summary = pf.adaptation_summary(fixed, stc)
    lines = pf.summary_lines(provenance()["command"], rows, summary)
    lines += ["", "## Provenance", "", "```", json.dumps(provenance(), indent=1), "```"]
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    (out / "table2.md").write_text("\n".join(lines[4 : 4 + 4 + len(rows)]) + "\n")
    (out / "summary.json").write_text(
        json.dumps({"table2": rows, **summary, "provenance": provenance()}, indent=1)
    )
    print("\n".join(lines[:-5]))
    files = ", ".join(
        sorted(p.name for p in out.iterdir() if p.suffix in (".png", ".md"))
    )
    print(f"\nwrote {out}/ ({files}) in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
