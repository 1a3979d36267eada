"""Learning curves of many training runs: IQM and 95 % intervals against env steps.

Every run of :func:`baselines.rl.training.train` records its periodic validation in
its ``metadata.json`` (``evaluations``: env steps, mean validation cost). This module
reads the runs under some folders (a sweep's ``runs/``, the committed ``models/``),
groups them by (algorithm, training env), and aggregates over training seeds the
way the benchmark does (:mod:`baselines.common.intervals`): the IQM of the
validation cost at each evaluation step, with its 95 % stratified-bootstrap
interval. :func:`sample_efficiency_figure` draws them (cost against env steps, one
panel per training env, one band per algorithm: every algorithm on the one env-step
axis); :func:`final_table` compares the algorithms of a training env at their
common budget (:func:`common_budget`); ``scripts/rl_report.py`` is the command line.
No torch is imported.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from baselines.common.intervals import Interval, iqm_interval
from baselines.rl.hyperparameters import ALGO_LABELS

__all__ = [
    "Curve",
    "RunRecord",
    "common_budget",
    "curves",
    "find_runs",
    "final_table",
    "sample_efficiency_figure",
]


@dataclass(frozen=True)
class RunRecord:
    """One training run, from its ``metadata.json``."""

    algo: str
    env_id: str
    """The training env id, with its env keywords where it has any."""
    seed: int
    timesteps: tuple[int, ...]
    """Env steps of each validation."""
    cost: tuple[float, ...]
    """Mean validation cost at each of them."""
    wall_time_s: float
    variant: str = ""
    """Short hash of the run's hyperparameters (runs of one group share it)."""

    @classmethod
    def read(cls, metadata: Path, parsed: dict[str, Any] | None = None) -> RunRecord:
        """Read a run's ``metadata.json`` (or its ``parsed`` content).

        ValueError names a file without a curve.
        """
        m = json.loads(metadata.read_text()) if parsed is None else parsed
        ev = m.get("evaluations") or []
        if not ev:
            raise ValueError(f"{str(metadata)!r} has no 'evaluations' (not a run?)")
        # Runs on one env id with other observations (the learned oracle's
        # notification="parameters") are another training scenario.
        kwargs = m.get("env_kwargs") or {}
        env = m["env_id"] + (
            " (" + ", ".join(f"{k}={v}" for k, v in sorted(kwargs.items())) + ")"
            if kwargs
            else ""
        )
        return cls(
            m["algo"],
            env,
            int(m["seed"]),
            tuple(int(e["timesteps"]) for e in ev),
            tuple(float(e["mean_cost"]) for e in ev),
            float(m.get("wall_time_s") or np.nan),
            _variant(m.get("hyperparameters") or {}),
        )


def _variant(hyperparameters: dict[str, Any]) -> str:
    text = json.dumps(hyperparameters, sort_keys=True)
    return hashlib.sha1(text.encode()).hexdigest()[:6]


def _groups(runs: Iterable[RunRecord]) -> dict[tuple[str, str, str], list[RunRecord]]:
    """Runs by (env, algorithm, hyperparameters), in order of the sorted keys."""
    out: dict[tuple[str, str, str], list[RunRecord]] = {}
    for r in runs:
        out.setdefault((r.env_id, r.algo, r.variant), []).append(r)
    return dict(sorted(out.items()))


def _label(algo: str, variant: str, keys: Iterable[tuple[str, str, str]]) -> str:
    """The algorithm's name, with its variant where one env has several."""
    name = ALGO_LABELS.get(algo, algo)
    n = sum(1 for _, a, _ in keys if a == algo)
    return f"{name} [{variant}]" if n > 1 else name


def find_runs(folders: Iterable[str | Path]) -> list[RunRecord]:
    """Every finished run below ``folders`` (any depth), sorted by group and seed.

    Raises
    ------
    FileNotFoundError
        Naming a folder that does not exist.
    """
    runs = []
    for folder in folders:
        root = Path(folder)
        if not root.is_dir():
            raise FileNotFoundError(f"no folder {str(root)!r}")
        for meta in sorted(root.rglob("metadata.json")):
            m = json.loads(meta.read_text())
            if m.get("checkpoint") == "final":  # a run's final/ checkpoint: the run
                continue  # is read from its own folder
            if m.get("status", "done") == "done" and m.get("evaluations"):
                runs.append(RunRecord.read(meta, m))
    return sorted(runs, key=lambda r: (r.env_id, r.algo, r.seed))


@dataclass(frozen=True)
class Curve:
    """The aggregate learning curve of one (algorithm, training env)."""

    env_id: str
    label: str
    seeds: tuple[int, ...]
    timesteps: np.ndarray
    points: tuple[Interval, ...]
    """IQM [95 % CI] over the seeds at each step."""


def curves(runs: Sequence[RunRecord], *, reps: int = 2000) -> list[Curve]:
    """One :class:`Curve` per (algorithm, env), on the steps every seed evaluated at.

    A group's runs share their budget and evaluation period when they come from one
    sweep; the steps not common to all of them (the final extra evaluation of a run
    that overshot its budget by a rollout) are left out.
    """
    groups = _groups(runs)
    out = []
    for (env_id, algo, variant), members in groups.items():
        steps = sorted(set.intersection(*(set(r.timesteps) for r in members)))
        mat = np.array(
            [[dict(zip(r.timesteps, r.cost, strict=True))[t] for t in steps]
             for r in members]
        )  # fmt: skip
        points = tuple(iqm_interval(mat[:, j], reps=reps) for j in range(len(steps)))
        seeds = tuple(r.seed for r in members)
        label = _label(algo, variant, [k for k in groups if k[0] == env_id])
        out.append(Curve(env_id, label, seeds, np.asarray(steps), points))
    return out


def common_budget(runs: Sequence[RunRecord], env_id: str) -> int:
    """The env steps every run trained on ``env_id`` reached.

    The smallest last evaluation step among them (runs of a matched budget: that
    budget).
    """
    return min(r.timesteps[-1] for r in runs if r.env_id == env_id)


def _best_by(run: RunRecord, budget: int) -> float:
    """The lowest validation cost of the evaluations at or before ``budget``.

    The model the run would have kept had it stopped there.
    """
    return min(c for t, c in zip(run.timesteps, run.cost, strict=True) if t <= budget)


def final_table(runs: Sequence[RunRecord], *, reps: int = 2000) -> str:
    """Markdown: per (algorithm, env), the selected models' validation cost.

    The algorithms of one training env are compared at their common budget
    (:func:`common_budget`): IQM [95 % CI] over seeds of each run's best validation
    cost among its evaluations up to that step (the model it keeps when every run
    has the matched budget), the median, the seeds and the mean training wall time.
    """
    groups = _groups(runs)
    lines = [
        "| trained on | algorithm | seeds | at [env steps] "
        "| best validation cost, IQM [95 % CI] | median | train time [s] |",
        "|---|---|---|---|---|---|---|",
    ]
    for (env_id, algo, variant), members in groups.items():
        budget = common_budget(runs, env_id)
        best = np.array([_best_by(r, budget) for r in members])
        ci = iqm_interval(best, reps=reps)
        wall = float(np.nanmean([r.wall_time_s for r in members]))
        label = _label(algo, variant, [k for k in groups if k[0] == env_id])
        lines.append(
            f"| {env_id} | {label} | {len(members)} | {budget} | {ci} "
            f"| {np.median(best):.4g} | {wall:.0f} |"
        )
    return "\n".join(lines)


def sample_efficiency_figure(found: Sequence[Curve]) -> Any:
    """Validation cost (IQM, 95 % band) against env steps; a panel per training env.

    Every algorithm of a panel is drawn on its one env-step axis; a dotted line
    marks the common budget (the last step every curve of the panel reached).

    Raises
    ------
    gymnasium.error.DependencyNotInstalled
        Without matplotlib (naming the ``plot`` extra).
    """
    from eha_gym.rendering import require_matplotlib

    plt = require_matplotlib()
    envs = list(dict.fromkeys(c.env_id for c in found))
    fig, axes = plt.subplots(
        1, len(envs), figsize=(6.0 * len(envs), 4.4), squeeze=False, sharey=True
    )
    for ax, env_id in zip(axes[0], envs, strict=True):
        for i, c in enumerate(x for x in found if x.env_id == env_id):
            value = [p.value for p in c.points]
            low = [p.low for p in c.points]
            high = [p.high for p in c.points]
            label = f"{c.label} ({len(c.seeds)} seeds)"
            ax.plot(c.timesteps, value, color=f"C{i}", lw=1.6, marker="o", ms=3,
                    label=label)  # fmt: skip
            ax.fill_between(c.timesteps, low, high, color=f"C{i}", alpha=0.2, lw=0)
        common = min(int(c.timesteps[-1]) for c in found if c.env_id == env_id)
        ax.axvline(common, color="0.4", ls=":", lw=1.0, label=f"common budget {common}")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(f"trained and validated on {env_id}")
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    axes[0, 0].set_ylabel("validation episode cost (IQM over seeds)")
    fig.suptitle(
        "Sample efficiency: validation cost of the policy at each evaluation "
        "(bands: 95 % stratified-bootstrap intervals over training seeds)"
    )
    fig.tight_layout()
    return fig
