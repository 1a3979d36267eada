"""False alarms and detection delay of change detectors on EHA-v0 (docs/DETECTORS.md).

Fixed pole-placement controller on EHA-v0 with white sensor noise (and SensorSpikes);
every detector sees the same innovations of a RecursiveLeastSquares run on the data.
"""

from __future__ import annotations

import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import scipy

import eha_gym  # noqa: F401  (registers the envs)
from baselines import cli
from baselines.control.fixed import FixedPolePlacementController
from baselines.estimation.change_detection import InnovationDetector
from baselines.estimation.rls import RecursiveLeastSquares
from baselines.estimation.robust_detection import RobustCusumDetector
from baselines.evaluation import rollout
from eha_gym.core.models import paper_models
from eha_gym.faults import SensorSpikes

DETECTORS = {"innovation": InnovationDetector, "robust-cusum": RobustCusumDetector}


def innovations(
    seed: int,
    noise: float,
    spikes: float,
    args: Args,
    stationary: bool = False,
):
    """Closed-loop run, then RLS innovations ``(k, eps, phi, P)`` per sample."""
    kw = (
        {"change_time": None, "duration": args.stationary_seconds} if stationary else {}
    )
    env = gym.make("EHA-v0", measurement_noise_std=noise, **kw)
    if spikes > 0:
        env = SensorSpikes(env, probability=spikes, amplitude=args.spike_amplitude)
    traj = rollout(env, FixedPolePlacementController(env=env), seed=seed)
    y, u = traj.measured_position, traj.voltage
    H = paper_models()[0]
    rls = RecursiveLeastSquares(
        np.concatenate((H.A[1:], H.B[1:])),
        args.p0,
        forgetting=args.forgetting,
        error_clip=args.error_clip * noise if args.error_clip > 0 else None,
    )
    out = []
    for k in range(3, min(y.size, u.size + 1)):
        phi = np.concatenate((-y[k - 3 : k][::-1], u[k - 3 : k][::-1]))
        P = rls.covariance
        out.append((k, rls.update(phi, y[k]), phi, P))
    change = round(traj.change_times[0] / traj.dt) if traj.change_times else None
    return out, change, traj.dt


def score(samples, change, dt, name):
    """(false alarms, exposure seconds, delay in samples or None, has a change)."""
    det = DETECTORS[name](dt=dt)
    alarms = [k for k, e, phi, P in samples if det.update(k, e, phi, P)]
    end = change if change is not None else samples[-1][0] + 1
    false = sum(k < end for k in alarms)
    after = [k - change for k in alarms if change is not None and k >= change]
    return (
        false,
        (end - samples[0][0]) * dt,
        (after[0] if after else None),
        change is not None,
    )


def summarise(rows):
    false = sum(r[0] for r in rows)
    hours = sum(r[1] for r in rows) / 3600.0
    delays = np.array([r[2] for r in rows if r[2] is not None], dtype=float)
    missed = sum(r[2] is None and r[3] for r in rows)
    if delays.size:
        d = f"{np.median(delays):.0f} / {np.percentile(delays, 90):.0f} / {delays.max():.0f}"
    else:
        d = "-"
    return false, hours, false / hours, d, missed


@dataclass
class Args:
    """Command-line arguments of the detector report."""

    seeds: int = 100
    """number of seeds (0..N-1)"""
    noise: float = 5e-5
    """sensor noise std [m] (50 um)"""
    spike_probability: float = 0.01
    """per-sample spike probability of the spikes scenario"""
    spike_amplitude: float = 0.01
    """spike size [m] (SensorSpikes' default)"""
    p0: float = 1.0
    """RLS initial covariance (scalar)"""
    forgetting: float = 0.99
    """RLS forgetting factor"""
    error_clip: float = 3.0
    """RLS error_clip in units of --noise (0: off)"""
    stationary_seconds: float = 120.0
    """length [s] of the extra no-change run per seed (false alarms only)"""
    out: str = "detector_results/DETECTORS.md"
    """markdown file to write; the published one: --out docs/DETECTORS.md"""


def main(argv: list[str] | None = None) -> None:
    args = cli.Parser(Args, prog="detector_report.py", description=__doc__).parse(argv)
    t0 = time.time()
    lines = [
        "| scenario | detector | false alarms | exposure [h] | false alarms / h | delay median / p90 / max [samples] | missed |",
        "|---|---|---|---|---|---|---|",
    ]
    for scen, spikes in (
        ("noise 50 um", 0.0),
        ("noise + spikes", args.spike_probability),
    ):
        runs = [innovations(s, args.noise, spikes, args) for s in range(args.seeds)]
        runs += [
            innovations(s, args.noise, spikes, args, True) for s in range(args.seeds)
        ]
        for name in DETECTORS:
            rows = [score(smp, ch, dt, name) for smp, ch, dt in runs]
            f, h, rate, d, miss = summarise(rows)
            lines.append(
                f"| {scen} | {name} | {f} | {h:.2f} | {rate:.2f} | {d} | {miss} |"
            )
    cmd = "python scripts/detector_report.py " + " ".join(
        sys.argv[1:] if argv is None else argv
    )
    head = [
        "# Change detectors: false alarms and detection delay",
        "",
        "Generated by `scripts/detector_report.py`; do not edit by hand.",
        "",
        f"- command: `{cmd.strip()}`",
        f"- seeds: 0..{args.seeds - 1}; EHA-v0 (H, then H' at 25 s), 50 ms samples; fixed pole-placement controller",
        f"- innovations: RecursiveLeastSquares from H, P0 = {args.p0:g} I, forgetting {args.forgetting:g}, error_clip {args.error_clip:g} x noise, on measured position and applied voltage",
        f"- spikes: SensorSpikes(probability={args.spike_probability:g}, amplitude={args.spike_amplitude:g} m)",
        f"- false alarms: alarms before the change, plus all alarms of a {args.stationary_seconds:g} s no-change run (change_time=None) per seed; exposure: that time over all seeds; delay: first alarm at or after the change (EHA-v0 runs), in 50 ms samples",
        f"- commit {cli.git_commit()}; python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, gymnasium {gym.__version__}; {time.time() - t0:.0f} s",
        "",
    ]
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    cli.atomic_write_text(args.out, "\n".join(head + lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
