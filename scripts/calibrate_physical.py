"""EHA-Physical-v1 against the paper's model H: Table 1, poles, changes, faults.

    python scripts/calibrate_physical.py             # ~1 min, rewrites docs/PHYSICAL.md
    python scripts/calibrate_physical.py --quick     # Table 1 and the poles only
    python scripts/calibrate_physical.py --doc ''    # print only

The tables of :mod:`baselines.identification.rig_tables`, each written into
``--doc`` between ``<!-- calibrate_physical: NAME -->`` and
``<!-- /calibrate_physical: NAME -->``:

- ``table1``: loss, simulation fit on the validation run (seed + 1) and FPE of
  orders 1-5, fitted by IV (the offline model's default) and least squares;
- ``poles``: the order-3 poles of seeds 0-9 against H's and the rig's elements;
- ``sweep``: the validation fit of orders 2-5 against load, supply and seed pair;
- ``sensor``: the true against the measured position under the paper's fixed
  pole-placement controller (designed on the offline model) on the env's episode;
- ``families``: the identified model's change under each ``SCENARIO_FAMILIES``
  entry (``model_change``: its 1 s step response), noise-free;
- ``severities``: the same at both ends of each ``FAULT_SEVERITIES`` range.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from baselines import cli  # noqa: E402
from baselines.identification import rig_tables as tables  # noqa: E402


@dataclass
class Args:
    """Command-line arguments."""

    seed: int = 0
    """seed of the estimation run of Table 1 (validation: seed + 1)"""
    amplitude: float = 2.0
    """excitation amplitude, V"""
    noise: float = 5e-5
    """position noise std, m (EHA-Physical-v1's registered 50 um)"""
    masses: list[float] = field(default_factory=lambda: [70.0, 100.0, 150.0])
    """load masses of the sweep, kg"""
    supplies: list[float] = field(default_factory=lambda: [25.0, 32.5, 40.0])
    """supply pressures of the sweep, bar"""
    pairs: list[int] = field(default_factory=lambda: [0, 2])
    """estimation seeds of the sweep (validation: seed + 1)"""
    quick: bool = False
    """Table 1 and the poles only"""
    doc: str = "docs/PHYSICAL.md"
    """the document whose marked sections are rewritten ('' : print only)"""


def main(argv: list[str] | None = None) -> int:
    parser = cli.Parser(Args, prog="calibrate_physical.py", description=__doc__)
    args = parser.parse(argv)
    if args.noise < 0 or args.amplitude <= 0 or not args.pairs:
        parser.error(
            f"--noise must be >= 0, --amplitude > 0 and --pairs non-empty, got "
            f"{args.noise}, {args.amplitude}, {args.pairs}"
        )
    a, n = args.amplitude, args.noise
    sections = {"table1": tables.table1_lines(a, n, args.seed)}
    sections["poles"] = tables.poles_lines(a, n)
    if not args.quick:
        sections["sweep"] = tables.sweep_lines(
            a, n, args.masses, args.supplies, args.pairs
        )
        sections["sensor"] = tables.sensor_lines()
        sections["families"] = tables.family_lines()
        sections["severities"] = tables.severity_lines()
    for name, lines in sections.items():
        print(f"## {name}\n", *lines, "", sep="\n")
    if args.doc:
        path = Path(args.doc)
        text = path.read_text()
        for name, lines in sections.items():
            start, end = (f"<!-- {s}calibrate_physical: {name} -->" for s in ("", "/"))
            text = cli.replace_between(text, start, end, "\n".join(lines))
        cli.atomic_write_text(path, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
