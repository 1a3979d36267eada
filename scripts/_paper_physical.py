"""Table 1, Figure 5 and the residual analysis, on data from EHA-Physical-v0."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def physical_identification(out: Path, seed: int, plt: Any) -> list[str]:
    """Run the identification experiment twice (estimation, validation) and report."""
    import gymnasium as gym

    import eha_gym  # noqa: F401
    from baselines.identification import (
        plot_residual_analysis,
        residual_analysis,
        run_identification_experiment,
        select_order,
    )

    env = gym.make("EHA-Physical-v0", change_time=None)
    u_est, y_est = run_identification_experiment(env, seed=seed)
    u_val, y_val = run_identification_experiment(env, seed=seed + 1)
    t = np.arange(u_est.size) * env.unwrapped.dt

    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    axes[0].step(t, u_est, "C1", where="post", lw=0.8)
    axes[0].set_ylabel("valve [V]")
    axes[1].plot(t, 1e3 * y_est, "C0", lw=1)
    axes[1].set_ylabel("position [mm]")
    axes[1].set_xlabel("time [s]")
    axes[0].set_title("Figure 5: identification experiment on EHA-Physical-v0 (PRBS + weak P feedback)")
    fig.tight_layout()
    fig.savefig(out / "figure5.png", dpi=110)
    plt.close(fig)

    table = select_order(y_est, u_est, orders=(2, 3, 4, 5), y_val=y_val, u_val=u_val)
    by = {c: table.best_by(c).order for c in ("fpe", "aic", "mdl", "fit_percent")}
    third = next(r for r in table if r.order == 3)
    # Residual k belongs to y(k); align the input on the same samples.
    ra = residual_analysis(third.fit.residuals, u_est[-third.fit.residuals.size :])
    loss = {r.order: r.loss for r in table}
    fig = plot_residual_analysis(ra)
    fig.savefig(out / "residuals.png", dpi=110)
    poles = np.sort(np.abs(third.fit.poles()))[::-1]
    lines = [
        "",
        "## Table 1: model order analysis on EHA-Physical-v0",
        "",
        "Estimation data: one 50 s experiment (seed "
        f"{seed}); validation data: another (seed {seed + 1}); measurement noise 50 um.",
        "",
        table.to_markdown(),
        "",
        f"Orders picked: FPE {by['fpe']}, AIC {by['aic']}, MDL {by['mdl']}, validation fit "
        f"{by['fit_percent']}; the paper picks 3. The loss falls by a factor "
        f"{loss[2] / loss[3]:.1f} from order 2 to 3 and by only {loss[3] / loss[5]:.2f} "
        "from 3 to 5: the sensor noise enters an ARX fit as equation error coloured by "
        "A, and the extra orders go into modelling that noise (and the valve's "
        "nonlinearity), which is also why the order-3 residuals are not white.",
        "",
        f"Order-3 model: poles {', '.join(f'{p:.4f}' for p in poles)} (H: 0.9976, 0.7185, "
        "0.1249); residual whiteness test "
        f"{'passed' if ra.whiteness_passed else 'failed'}, independence from the input "
        f"{'passed' if ra.independence_passed else 'failed'} (99 % bands, lags -25..25; "
        "figure residuals.png). Figure 5: figure5.png.",
    ]
    return lines
