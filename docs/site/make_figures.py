"""Draw the figure of every registered env id into a folder (run at build time).

``conf.py`` calls :func:`main` on ``builder-inited``, so ``sphinx-build`` draws the
figures of the pages itself and no image is committed. Every id in
:data:`eha_gym.ENV_IDS` gets ``<id>.png``: the paper's fixed and self-tuning
pole-placement controllers on episode ``seed=0`` (reference, position, valve voltage,
plant changes as dash-dot lines). On a plant that is not the ARX model (``plant`` is
not ``"arx"``) both controllers start from the model identified offline, as in the
benchmark. A new env id therefore gets its figure without a change here.

Run by hand::

    python docs/site/make_figures.py docs/site/_generated
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

#: Figure size [in] and resolution [dpi]: about 40 kB per PNG.
FIGSIZE = (8.0, 4.6)
DPI = 80


def _design_model(env_id: str, spec_kwargs: dict[str, Any]) -> Any:
    """H for the ARX envs; the offline-identified model for any other plant."""
    if spec_kwargs.get("plant", "arx") == "arx":
        return None
    from baselines.identification import identify_offline_model

    return identify_offline_model(env_id, seed=0, **spec_kwargs)


def draw(env_id: str, path: Path) -> Path:
    """Draw the fixed and self-tuning controllers on one episode of ``env_id``."""
    import gymnasium as gym
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import eha_gym  # noqa: F401
    from baselines import FixedPolePlacementController, SelfTuningController, rollout

    env = gym.make(env_id)
    assert env.spec is not None
    model = _design_model(env_id, dict(env.spec.kwargs))
    fig, (ax_y, ax_u) = plt.subplots(2, 1, figsize=FIGSIZE, sharex=True)
    for i, cls in enumerate((FixedPolePlacementController, SelfTuningController)):
        traj = rollout(env, cls(model, env=env), seed=0)
        if i == 0:
            ax_y.plot(traj.time, 1e3 * traj.reference, "k--", lw=0.8, label="reference")
        label = "fixed" if i == 0 else "self-tuning"
        ax_y.plot(traj.time, 1e3 * traj.position, lw=0.9, color=f"C{i}", label=label)
        ax_u.step(traj.time[:-1], traj.voltage, lw=0.7, color=f"C{i}", where="post")
    for tc in traj.change_times:
        for ax in (ax_y, ax_u):
            ax.axvline(tc, color="C3", ls="-.", lw=1)
    ax_y.set_ylabel("position [mm]")
    ax_u.set_ylabel("valve [V]")
    ax_u.set_xlabel("time [s]")
    handles, labels = ax_y.get_legend_handles_labels()
    ax_u.legend(handles, labels, fontsize=8, ncol=3, loc="upper right")
    ax_y.set_title(f"{env_id}, seed 0: plant change(s) dash-dot", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    env.close()
    return path


def main(out: str | Path) -> list[Path]:
    """Draw ``<out>/<id>.png`` for every id of :data:`eha_gym.ENV_IDS`."""
    import eha_gym

    out = Path(out)
    return [draw(env_id, out / f"{env_id}.png") for env_id in eha_gym.ENV_IDS]


if __name__ == "__main__":
    for p in main(sys.argv[1] if len(sys.argv) > 1 else "docs/site/_generated"):
        print(p, p.stat().st_size, "bytes")
