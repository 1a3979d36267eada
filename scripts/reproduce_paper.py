"""Reproduce the paper's Figures 7, 8, 9 and Table 2 (and Table 1, Figure 5 when the
physical plant is available).

    python scripts/reproduce_paper.py                 # writes paper_results/
    python scripts/reproduce_paper.py --out DIR --seed 0

Figures 7/8: the self-tuning controller's estimates of a_i and b_i against time on
EHA-v0 (true values dashed, the change marked). Figure 9: tracking of the fixed and the
self-tuning controller. Table 2: the converged estimates (RMS over the last 5 s before
and after the change) next to the true values. A summary goes to stdout and
``summary.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from scripts._common import provenance, require_writable_dir  # noqa: E402


@dataclass
class Args:
    """Command-line arguments."""

    out: str = "paper_results"
    """Output folder (created; files in it are overwritten)."""
    seed: int = 0
    """Seed of the episode (matters only with noise)."""
    model_set: str = "sign-consistent"
    """Reading of the paper's models: sign-consistent or printed."""
    noise: float = 0.0
    """Measurement noise std [m] (the paper's simulation: 0)."""


def parse_args(argv: list[str] | None = None) -> Args:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    for name, default in vars(Args()).items():
        p.add_argument(
            f"--{name.replace('_', '-')}", type=type(default), default=default
        )
    ns = p.parse_args(argv)
    return Args(**vars(ns))


def table2(traj, names) -> list[dict]:
    rows = []
    t = traj.time
    tc = traj.change_times[0] if traj.change_times else t[-1]
    windows = {"H": (t >= tc - 5.0) & (t < tc), "H'": t >= t[-1] - 5.0}
    for label, mask in windows.items():
        est = np.sqrt(np.mean(traj.theta_hat[mask] ** 2, axis=0)) * np.sign(
            traj.theta_hat[mask].mean(0)
        )
        true = traj.theta_true[mask][-1]
        for i, n in enumerate(names):
            rows.append(
                {
                    "model": label,
                    "parameter": n,
                    "true": float(true[i]),
                    "estimate": float(est[i]),
                    "rel_error": float(abs(est[i] - true[i]) / abs(true[i])),
                }
            )
    return rows


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    import gymnasium as gym

    import eha_gym  # noqa: F401
    from baselines import FixedPolePlacementController, SelfTuningController, rollout
    from baselines.evaluation import reconvergence_time, window_metrics
    from eha_gym.rendering import require_matplotlib

    out = require_writable_dir(args.out)
    plt = require_matplotlib()
    env = gym.make("EHA-v0", model_set=args.model_set, measurement_noise_std=args.noise)
    t0 = time.perf_counter()
    fixed = rollout(env, FixedPolePlacementController(env=env), seed=args.seed)
    stc_ctrl = SelfTuningController(env=env)
    stc = rollout(env, stc_ctrl, seed=args.seed)
    names = ["a1", "a2", "a3", "b1", "b2", "b3"]
    tc = stc.change_times[0]

    # Figures 7 and 8: estimates.
    for fig_no, idx in ((7, range(3)), (8, range(3, 6))):
        fig, axes = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
        for ax, i in zip(axes, idx, strict=True):
            ax.plot(stc.time, stc.theta_hat[:, i], "C0", lw=1.2, label="estimate")
            ax.plot(stc.time, stc.theta_true[:, i], "k--", lw=1, label="true")
            ax.axvline(tc, color="C3", ls="-.", lw=1)
            for tr in stc.reset_times:
                ax.axvline(tr, color="C2", ls=":", lw=1)
            ax.set_ylabel(names[i])
        axes[0].legend(loc="best", fontsize=8)
        axes[0].set_title(
            f"Figure {fig_no}: estimated parameters {'a' if fig_no == 7 else 'b'}_i "
            "(change dash-dot, covariance resets dotted)"
        )
        axes[-1].set_xlabel("time [s]")
        fig.tight_layout()
        fig.savefig(out / f"figure{fig_no}.png", dpi=110)
        plt.close(fig)

    # Figure 9: tracking.
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    axes[0].plot(stc.time, 1e3 * stc.reference, "k--", lw=1, label="reference")
    axes[0].plot(fixed.time, 1e3 * fixed.position, "C1", lw=1.1, label="fixed")
    axes[0].plot(stc.time, 1e3 * stc.position, "C0", lw=1.1, label="self-tuning")
    axes[0].set_ylabel("position [mm]")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[1].plot(
        fixed.time, 1e3 * (fixed.y_m - fixed.position), "C1", lw=1, label="fixed"
    )
    axes[1].plot(
        stc.time, 1e3 * (stc.y_m - stc.position), "C0", lw=1, label="self-tuning"
    )
    axes[1].set_ylabel("y_m - y [mm]")
    axes[1].set_xlabel("time [s]")
    axes[1].legend(loc="upper left", fontsize=8)
    for ax in axes:
        ax.axvline(tc, color="C3", ls="-.", lw=1)
    axes[0].set_title(
        "Figure 9: tracking with the fixed and the self-tuning controller (H -> H' at 25 s)"
    )
    fig.tight_layout()
    fig.savefig(out / "figure9.png", dpi=110)
    plt.close(fig)

    rows = table2(stc, names)
    summary = {
        "reconvergence_time_s": reconvergence_time(stc)[0],
        "covariance_resets_s": list(stc.reset_times),
    }
    for label, traj in (("fixed", fixed), ("self_tuning", stc)):
        summary[label] = {
            "mf_rmse_before_m": window_metrics(traj, 0.0, tc)["mf_rmse"],
            "mf_rmse_after_m": window_metrics(traj, tc)["mf_rmse"],
            "mf_rmse_last15_m": window_metrics(traj, traj.time[-1] - 15.0 + 1e-9)[
                "mf_rmse"
            ],
            "rmse_before_m": window_metrics(traj, 0.0, tc)["rmse"],
            "rmse_after_m": window_metrics(traj, tc)["rmse"],
            "cost": traj.cost,
        }
    lines = [
        "# Paper reproduction",
        "",
        f"Command: `{provenance()['command']}`",
        "",
        "## Table 2: converged estimates (RMS over the last 5 s under each model)",
        "",
        "| model | parameter | true | estimate | rel. error |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['model']} | {r['parameter']} | {r['true']:.5g} | {r['estimate']:.5g} | {r['rel_error']:.2e} |"
        )
    rec = summary["reconvergence_time_s"]
    lines += [
        "",
        "## Adaptation",
        "",
        f"- Covariance resets (detected, not told): {', '.join(f'{t:.2f} s' for t in stc.reset_times) or 'none'}",
        f"- Re-convergence after the change (param error < 5 %): {'never' if rec is None else f'{rec:.2f} s'}",
        "",
        "| controller | RMSE before [mm] | RMSE after [mm] | MF RMSE before [mm] | MF RMSE after [mm] | MF RMSE last 15 s [mm] | cost |",
        "|---|---|---|---|---|---|---|",
    ]
    for label in ("fixed", "self_tuning"):
        s = summary[label]
        lines.append(
            f"| {label} | {1e3 * s['rmse_before_m']:.3f} | {1e3 * s['rmse_after_m']:.3f} | {1e3 * s['mf_rmse_before_m']:.2e} | "
            f"{1e3 * s['mf_rmse_after_m']:.2e} | {1e3 * s['mf_rmse_last15_m']:.2e} | {s['cost']:.1f} |"
        )

    extra = _physical_section(out, args, plt)
    lines += extra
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


def _physical_section(out: Path, args: Args, plt) -> list[str]:
    """Table 1, Figure 5 and residual analysis from EHA-Physical-v0, when available."""
    try:
        from scripts._paper_physical import physical_identification
    except ImportError:
        return []
    return physical_identification(out, args.seed, plt)


if __name__ == "__main__":
    raise SystemExit(main())
