"""EHA-Physical-v1 against the paper's model H: Table 1, poles, changes, faults.

    python scripts/calibrate_physical.py             # ~1 min, rewrites docs/PHYSICAL.md
    python scripts/calibrate_physical.py --quick     # Table 1 and the poles only
    python scripts/calibrate_physical.py --doc ''    # print only

The paper's identification experiment (``run_identification_experiment``: a random
binary input of ``--amplitude`` V held 2 samples, 30 V/m position feedback, 50 s at
50 ms) on ``gym.make("EHA-Physical-v1", measurement_noise_std=--noise)``. The
position is taken as its deviation from the start, ``y - y(0)`` (an ARX model
without an intercept cannot carry the 75 mm offset). Each table is written into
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

import math
import re
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from baselines import cli  # noqa: E402

H_POLES = (0.9976, 0.7185, 0.1249)  # the paper's H (Table 2, a3 = -0.08952)
H_GAIN = 0.245  # m/s per V: B(1) / ((1 - 0.7185)(1 - 0.1249)) / 50 ms
PAPER_FIT = {2: 79.36, 3: 84.63, 4: 84.15, 5: 83.90}  # Table 1, % of fit
ORDERS = (1, 2, 3, 4, 5)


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


def experiment(params: Any, amplitude: float, noise: float, seed: int) -> Any:
    """(u, y - y(0)) of the identification experiment on EHA-Physical-v1."""
    import gymnasium as gym

    import eha_gym  # noqa: F401
    from baselines.identification import run_identification_experiment

    env = gym.make("EHA-Physical-v1", schedule=params, measurement_noise_std=noise)
    u, y = run_identification_experiment(env, seed=seed, amplitude=amplitude)
    return u, y - y[0]


def fits(params: Any, args: Args, seed: int, method: str) -> list[Any]:
    """``(order, fit, validation fit %)`` of orders 1-5 on seeds ``seed, seed + 1``."""
    from baselines.identification import fit_model

    u, y = experiment(params, args.amplitude, args.noise, seed)
    uv, yv = experiment(params, args.amplitude, args.noise, seed + 1)
    k0 = max(ORDERS)  # every order on the same rows (as select_order)
    out = []
    for n in ORDERS:
        f = fit_model(y, u, n, n, 1, method=method, start=k0)
        out.append((n, f, f.fit_percent(yv, uv)))
    return out


def poles_and_gain(theta: Any) -> tuple[np.ndarray, float]:
    """Poles (largest real part first) and velocity gain (m/s per V) of an ARX3."""
    th = np.asarray(theta, dtype=np.float64)
    poles = np.roots(np.r_[1.0, th[:3]])
    poles = poles[np.argsort(-poles.real)]
    lag = np.prod(1.0 - poles[1:]).real
    return poles, float(th[3:6].sum() / lag / 0.05)


def fmt_poles(poles: np.ndarray) -> str:
    return ", ".join(
        f"{p.real:.3f}" if abs(p.imag) < 1e-9 else f"{p.real:.3f}{p.imag:+.3f}j"
        for p in poles
    )


def fmt_fit(value: float) -> str:
    """A fit in %; a diverging simulation and fits below -999 % by name."""
    if not math.isfinite(value):
        return "diverges"
    return "< -999" if value < -999.0 else f"{value:.1f}"


def table1_lines(args: Args) -> list[str]:
    from eha_gym.core.hydraulics import HydraulicParams

    nominal = HydraulicParams()
    iv = fits(nominal, args, args.seed, "iv")
    ls = fits(nominal, args, args.seed, "arx")
    lines = [
        f"Seeds {args.seed}/{args.seed + 1}, {args.amplitude:g} V, "
        f"{args.noise * 1e6:g} um noise.",
        "",
        "| Model order | " + " | ".join(str(n) for n in ORDERS) + " |",
        "|---" + "|---:" * len(ORDERS) + "|",
    ]
    for name, rows in (("IV", iv), ("least squares", ls)):
        for label, cell in (
            ("loss", lambda f, _: f"{f.loss:.3g}"),
            ("% of fit (validation)", lambda _, v: fmt_fit(v)),
            ("FPE", lambda f, _: f"{f.fpe:.3g}"),
        ):
            cells = " | ".join(cell(f, v) for _, f, v in rows)
            lines.append(f"| {name}: {label} | {cells} |")
    paper = " | ".join(str(PAPER_FIT.get(n, "")) for n in ORDERS)
    lines.append(f"| paper: % of fit | {paper} |")
    return lines


def poles_lines(args: Args) -> list[str]:
    from baselines.identification import fit_model
    from eha_gym.core.hydraulics import HydraulicParams, reference_arx

    p = HydraulicParams()
    by_hand = (
        1.0,
        math.exp(-0.05 / p.valve_time_constant),
        math.exp(-0.05 / p.sensor_time_constant),
    )
    lines = [
        "| model | poles | velocity gain (m/s per V) |",
        "|---|---|---:|",
        f"| H (paper) | {fmt_poles(np.array(H_POLES))} | {H_GAIN:.3f} |",
        f"| the rig's elements: integrator, exp(-dt/tau_v), exp(-dt/tau_f) | "
        f"{fmt_poles(np.array(by_hand))} | |",
    ]
    ref_poles, ref_gain = poles_and_gain(reference_arx(p))
    lines.append(
        f"| `reference_arx` (noise-free, least squares) | {fmt_poles(ref_poles)} | "
        f"{ref_gain:.4f} |"
    )
    for method, name in (("iv", "IV"), ("arx", "least squares")):
        found = []
        for seed in range(10):
            u, y = experiment(p, args.amplitude, args.noise, seed)
            found.append(poles_and_gain(fit_model(y, u, 3, 3, 1, method=method).theta))
        P = np.array([f[0] for f in found])
        real = np.all(np.abs(P.imag) < 1e-9, axis=1)
        spans = [
            f"{P[:, i].real.min():.3f} to {P[:, i].real.max():.3f}" for i in range(3)
        ]
        gains = [f[1] for f in found]
        lines.append(
            f"| {name}, seeds 0-9 ({int(real.sum())}/10 real) | "
            f"{'; '.join(spans)} | {min(gains):.4f}-{max(gains):.4f} |"
        )
    return lines


def speed_ratio(params: Any, u: float) -> float:
    """Steady extension over retraction speed at ``+-u`` volts (0.8 s from rest)."""
    from eha_gym.core.hydraulics import HydraulicPlant

    speeds = []
    for sign in (1.0, -1.0):
        plant = HydraulicPlant(params, initial_position=0.075 - 0.05 * sign)
        plant.reset()
        for _ in range(16):
            plant.step(sign * u)
        speeds.append(plant.state_info()["velocity"])
    return -speeds[0] / speeds[1]


def sweep_lines(args: Args) -> list[str]:
    from eha_gym.core.hydraulics import HydraulicParams

    pairs = [f"{s}/{s + 1}" for s in args.pairs]
    lines = [
        f"| load (kg) | supply (bar) | extension / retraction speed at "
        f"{args.amplitude:g} V | "
        + " | ".join(f"IV, seeds {p}" for p in pairs)
        + " | least squares, seeds "
        + pairs[0]
        + " |",
        "|---:|---:|---:|" + "---|" * (len(pairs) + 1),
    ]
    for m in args.masses:
        for ps in args.supplies:
            params = replace(HydraulicParams(), mass=m, supply_pressure=ps * 1e5)
            cells = []
            for seed, method in [(s, "iv") for s in args.pairs] + [
                (args.pairs[0], "arx")
            ]:
                rows = fits(params, args, seed, method)
                cells.append(" / ".join(fmt_fit(v) for n, _, v in rows if n >= 2))
            ratio = speed_ratio(params, args.amplitude)
            lines.append(
                f"| {m:g} | {ps:g} | {ratio:.3f} | " + " | ".join(cells) + " |"
            )
    return lines


def sensor_lines() -> list[str]:
    """The true and the measured position under the paper's fixed controller."""
    import gymnasium as gym

    import eha_gym  # noqa: F401
    from baselines.control.fixed import FixedPolePlacementController

    lines = [
        "| seed | max abs(y - y_m) (mm) | rms (y - y_m) (mm) | rms (r - y) (mm) "
        "| rms (r - y_m) (mm) | end |",
        "|---:|---:|---:|---:|---:|---|",
    ]
    for seed in range(3):
        env = gym.make("EHA-Physical-v1")
        ctrl = FixedPolePlacementController(env=env)
        obs, info = env.reset(seed=seed)
        ctrl.reset()
        y, ym, r, end = [], [], [], "truncated at 50 s"
        while True:
            action, _ = ctrl.predict(obs)
            obs, _, terminated, truncated, info = env.step(action)
            y.append(info["position"])
            ym.append(info["measured_position"])
            r.append(info["reference"])
            if terminated:
                end = f"terminated: {info.get('termination_reason')}"
            if terminated or truncated:
                break
        Y, YM, R = (1e3 * np.array(a) for a in (y, ym, r))

        def rms(a: np.ndarray) -> float:
            return float(np.sqrt(np.mean(a**2)))

        lines.append(
            f"| {seed} | {np.max(np.abs(Y - YM)):.3f} | {rms(Y - YM):.3f} | "
            f"{rms(R - Y):.2f} | {rms(R - YM):.2f} | {end} |"
        )
    return lines


def family_lines() -> list[str]:
    from eha_gym.core.hydraulics import (
        SCENARIO_FAMILIES,
        HydraulicParams,
        model_change,
        reference_arx,
    )

    nominal = HydraulicParams()
    th0 = reference_arx(nominal)
    lines = ["| family | change | step response | identified poles |"]
    lines += [
        "|---|---|---:|---|",
        f"| (nominal) | | | {fmt_poles(poles_and_gain(th0)[0])} |",
    ]
    for name, (what, make) in SCENARIO_FAMILIES.items():
        th = reference_arx(make(nominal))
        change = 100 * model_change(th0, th)
        lines.append(
            f"| `{name}` | {what} | {change:.1f} % | "
            f"{fmt_poles(poles_and_gain(th)[0])} |"
        )
    return lines


def severity_lines() -> list[str]:
    from eha_gym.core.hydraulics import (
        FAULT_SEVERITIES,
        HydraulicParams,
        model_change,
        reference_arx,
    )

    nominal = HydraulicParams()
    th0 = reference_arx(nominal)
    lines = ["| family | range | severity | model change at its two ends |"]
    lines.append("|---|---|---|---:|")
    for name, ranges in FAULT_SEVERITIES.items():
        for sev in ranges:
            ends = [
                100 * model_change(th0, reference_arx(replace(nominal, **end)))
                for end in (sev.mild, sev.severe)
            ]
            lines.append(
                f"| `{name}` | {sev.label} | {sev.what} | "
                f"{ends[0]:.1f} - {ends[1]:.1f} % |"
            )
    return lines


def write_sections(text: str, sections: dict[str, list[str]]) -> str:
    """``text`` with each marked section replaced by its new lines.

    Raises
    ------
    ValueError
        If a section's markers are missing from ``text``.
    """
    for name, lines in sections.items():
        pattern = re.compile(
            rf"(<!-- calibrate_physical: {name} -->\n).*?"
            rf"(<!-- /calibrate_physical: {name} -->)",
            re.S,
        )
        if not pattern.search(text):
            raise ValueError(f"the document has no section {name!r} markers")
        body = "\n".join(lines) + "\n"
        text = pattern.sub(lambda m, b=body: m.group(1) + b + m.group(2), text)
    return text


def main(argv: list[str] | None = None) -> int:
    parser = cli.build_parser(Args, prog="calibrate_physical.py", description=__doc__)
    args = cli.parse(Args, argv, parser)
    if args.noise < 0 or args.amplitude <= 0 or not args.pairs:
        parser.error(
            f"--noise must be >= 0, --amplitude > 0 and --pairs non-empty, got "
            f"{args.noise}, {args.amplitude}, {args.pairs}"
        )
    sections = {"table1": table1_lines(args), "poles": poles_lines(args)}
    if not args.quick:
        sections["sweep"] = sweep_lines(args)
        sections["sensor"] = sensor_lines()
        sections["families"] = family_lines()
        sections["severities"] = severity_lines()
    for name, lines in sections.items():
        print(f"## {name}\n", *lines, "", sep="\n")
    if args.doc:
        path = Path(args.doc)
        cli.atomic_write_text(path, write_sections(path.read_text(), sections))
    return 0


if __name__ == "__main__":
    sys.exit(main())
