"""The benchmark's figures: tracking, parameter estimates, cost ratios.

Each function takes what the benchmark computed (rows of
:mod:`baselines.benchmark.aggregate`, the arrays of the episodes that keep their
trajectory) and writes one PNG. matplotlib is imported only when a figure is drawn;
without it :class:`gymnasium.error.DependencyNotInstalled` names the ``plot`` extra.

- ``tracking.png``: every controller on the paper scenario (seed 0) around the plant
  change, one row per controller family (position left, valve voltage right), the
  reference dashed over the curves.
- ``estimates.png``: the six parameter estimates of the estimating controllers
  against the true parameters, the change H -> H' marked and named.
- ``profiles.png``: performance profiles (rliable's): per scenario with a bound, the
  fraction of episodes (training seeds x episodes for an agent) whose cost over the
  optimum is at most tau, with the 95 % stratified-bootstrap band, for the agents
  and the scripted references.
- ``cost_ratio.png``: per scenario, each controller's cost over the clairvoyant
  optimum of the same episode (log axis, one dot per seed, the mean as a bar), the
  controllers ranked; scenarios without a bound are named on the figure.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "controller_family",
    "cost_ratio_figure",
    "estimates_figure",
    "families",
    "make_figures",
    "profile_figure",
    "tracking_figure",
]

#: Agent name prefix -> family title (longest prefix first).
_AGENT_FAMILIES = (
    ("recurrent_ppo", "RecurrentPPO agents"),
    ("ppo", "PPO agents"),
    ("sac", "SAC agents"),
    ("td3", "TD3 agents"),
)
_POLE_PLACEMENT = ("fixed", "self_tuning", "oracle")
_SCRIPTED_FAMILIES = {
    **dict.fromkeys(_POLE_PLACEMENT, "pole placement, paper's T"),
    **dict.fromkeys((f"{c}_tuned" for c in _POLE_PLACEMENT), "pole placement, tuned T"),
    **dict.fromkeys(("oracle_mpc", "oracle_mpc_preview"), "oracle MPC"),
}

#: Seconds shown before and after the (first) change in ``tracking.png``.
TRACKING_WINDOW = (5.0, 10.0)


def controller_family(name: str) -> str:
    """The family a controller is drawn with (a panel of ``tracking.png``).

    >>> controller_family("self_tuning_tuned"), controller_family("recurrent_ppo_x")
    ('pole placement, tuned T', 'RecurrentPPO agents')
    """
    if name in _SCRIPTED_FAMILIES:
        return _SCRIPTED_FAMILIES[name]
    for prefix, title in _AGENT_FAMILIES:
        if name.startswith(prefix):
            return title
    return "other agents"


def families(controllers: Sequence[str]) -> dict[str, list[str]]:
    """Family title -> its controllers, families in order of first appearance."""
    out: dict[str, list[str]] = {}
    for c in controllers:
        out.setdefault(controller_family(c), []).append(c)
    return out


def _plt() -> Any:
    from eha_gym.rendering import require_matplotlib

    return require_matplotlib()  # DependencyNotInstalled names the plot extra


def _bounded(rows: list[dict[str, Any]], scenarios: Sequence[str]) -> list[str]:
    """The scenarios with a cost ratio (a clairvoyant bound) in ``rows``."""
    return [
        s
        for s in scenarios
        if any(r["scenario"] == s and r.get("cost_ratio") for r in rows)
    ]


def _change_time(trajectories: dict[str, dict[str, Any]]) -> float:
    first = next(iter(trajectories.values()))
    return float(first["change_times"][0]) if first["change_times"] else 25.0


_WIDTHS = (2.4, 1.5, 0.9)


def _tracking_row(
    axes: Any, names: list[str], trajectories: dict[str, Any], t0: float, t1: float
) -> None:
    """One family: positions (left) and valve voltages (right) in the window."""
    ref = trajectories[names[0]]
    w = (ref["time"] >= t0) & (ref["time"] <= t1)
    # The reference on top, thin and dashed: a controller that follows it exactly
    # (oracle_mpc_preview) shows as its colour under the dashes.
    axes[0].plot(
        ref["time"][w],
        1e3 * ref["reference"][w],
        "k--",
        lw=0.9,
        zorder=10,
        label="reference",
    )
    for i, name in enumerate(names):
        tr = trajectories[name]
        tt = tr["time"]
        w = (tt >= t0) & (tt <= t1)
        # Wide to thin in drawing order: a curve that coincides with an earlier
        # one (the paper's controllers before the change) still shows both.
        style = {"color": f"C{i}", "lw": _WIDTHS[min(i, 2)], "zorder": 3 + i}
        axes[0].plot(tt[w], 1e3 * tr["position"][w], label=name, **style)
        wu = w[:-1]
        axes[1].step(tt[:-1][wu], tr["voltage"][wu], where="post", **style)
    # The reference's range and a margin: a curve that swings far off (an agent on
    # a plant it was not trained on) leaves the panel instead of squeezing the rest.
    r = 1e3 * ref["reference"][(ref["time"] >= t0) & (ref["time"] <= t1)]
    span = float(r.max() - r.min()) or 1.0
    axes[0].set_ylim(float(r.min()) - 0.4 * span, float(r.max()) + 0.4 * span)


def tracking_figure(
    trajectories: dict[str, dict[str, Any]], controllers: Sequence[str]
) -> Any:
    """``tracking.png``: every controller, one family per row, around the change.

    Parameters
    ----------
    trajectories : dict
        Controller -> arrays of its episode (``time``, ``reference``, ``position``
        [m], ``voltage`` [V], ``change_times`` [s]).
    controllers : sequence of str
        Order of the controllers (those without arrays are left out).

    Returns
    -------
    matplotlib.figure.Figure
        Rows: families (:func:`families`); columns: position [mm], valve [V].
    """
    plt = _plt()
    fams = families([c for c in controllers if c in trajectories])
    tc = _change_time(trajectories)
    t0, t1 = tc - TRACKING_WINDOW[0], tc + TRACKING_WINDOW[1]
    fig, axes = plt.subplots(
        len(fams),
        2,
        figsize=(13, 1.0 + 1.9 * len(fams)),
        sharex=True,
        squeeze=False,
        gridspec_kw={"width_ratios": (1.25, 1)},
    )
    for row, (title, names) in zip(axes, fams.items(), strict=True):
        _tracking_row(row, names, trajectories, t0, t1)
        for ax in row:
            ax.axvline(tc, color="C3", ls="-.", lw=1, zorder=2)
            ax.grid(alpha=0.3)
        row[0].set_ylabel("position [mm]")
        row[1].set_ylabel("valve [V]")
        row[0].set_title(title, loc="left", fontsize=10)
        handles, labels = row[0].get_legend_handles_labels()
        row[1].legend(
            handles, labels, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0)
        )
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.suptitle(
        f"Paper scenario, seed 0, {t0:g}-{t1:g} s: position (left) and valve voltage "
        f"(right); plant change H -> H' at {tc:g} s (red dash-dot)"
    )
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.3 / fig.get_figheight()))
    return fig


_THETA_LABELS = ("a1 [-]", "a2 [-]", "a3 [-]", "b1 [m/V]", "b2 [m/V]", "b3 [m/V]")


def estimates_figure(trajectories: dict[str, dict[str, Any]]) -> Any:
    """``estimates.png``: the estimating controllers' parameters against the truth.

    Returns a matplotlib figure (3 x 2 panels: a1..a3, b1..b3 against time [s]), or
    None when no trajectory has an estimate.
    """
    est = {
        k: v
        for k, v in trajectories.items()
        if v.get("theta_hat") is not None and np.isfinite(v["theta_hat"]).any()
    }
    if not est:
        return None
    plt = _plt()
    fig, axes = plt.subplots(3, 2, figsize=(10, 7.5), sharex=True)
    ref = next(iter(est.values()))
    for j, ax in enumerate(axes.T.reshape(-1)):
        ax.plot(ref["time"], ref["theta_true"][:, j], "k--", lw=1, label="true")
        for i, (name, tr) in enumerate(est.items()):
            ax.plot(tr["time"], tr["theta_hat"][:, j], lw=1, color=f"C{i}", label=name)
        for k, tc in enumerate(ref["change_times"]):
            label = f"plant change H -> H' ({tc:g} s)" if k == 0 else None
            ax.axvline(tc, color="C3", ls="-.", lw=1, label=label)
        ax.set_ylabel(_THETA_LABELS[j])
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(
        handles,
        labels,
        loc="upper center",
        ncol=len(labels),
        fontsize=9,
        bbox_to_anchor=(0.5, 0.955),
    )
    fig.suptitle("Parameter estimates on the paper scenario (seed 0)")
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    return fig


def _ratios(
    rows: list[dict[str, Any]], scenario: str, controller: str
) -> tuple[list[float], list[float]]:
    """Cost ratios of kept and of lost (terminated) episodes."""
    kept: list[float] = []
    lost: list[float] = []
    from baselines.benchmark.aggregate import episodes

    for r in episodes(rows, scenario, controller):  # an agent group: all its seeds
        if r.get("cost_ratio"):
            (lost if r.get("terminated") else kept).append(float(r["cost_ratio"]))
    return kept, lost


def _rank(
    rows: list[dict[str, Any]], scenarios: Sequence[str], controllers: Sequence[str]
) -> list[str]:
    """Controllers by the geometric mean over scenarios of their mean ratio."""

    def score(c: str) -> float:
        means = []
        for s in scenarios:
            kept, lost = _ratios(rows, s, c)
            if kept or lost:
                means.append(math.log(float(np.mean(kept + lost))))
        return float(np.mean(means)) if means else math.inf

    return sorted(controllers, key=score)


def _ratio_panel(
    ax: Any,
    rows: list[dict[str, Any]],
    scenario: str,
    ranked: list[str],
    colours: dict[str, str],
) -> None:
    """One scenario: a row per controller, dots per seed, the mean as a bar + value."""
    values: list[float] = []
    for y, c in enumerate(ranked):
        kept, lost = _ratios(rows, scenario, c)
        colour = colours[controller_family(c)]
        ax.plot(kept, [y] * len(kept), "o", ms=4, color=colour, alpha=0.6, mew=0)
        ax.plot(lost, [y] * len(lost), "x", ms=7, color="k", mew=1.5)
        if not (kept or lost):
            continue
        mean = float(np.mean(kept + lost))
        ax.plot([mean, mean], [y - 0.38, y + 0.38], color=colour, lw=2.5)
        # The mean's value beside the row's rightmost point: neighbours a few
        # percent apart on the log axis stay readable.
        ax.text(max(kept + lost) * 2.2, y, f"{mean:.3g}", va="center", fontsize=7)
        values += kept + lost
    if values:
        ax.set_xlim(min(values) / 2.5, max(values) * 60)
    ax.axvline(1.0, color="k", lw=0.8)
    ax.set_xscale("log")
    ax.grid(axis="x", which="major", alpha=0.5)
    ax.grid(axis="x", which="minor", alpha=0.15)
    ax.grid(axis="y", alpha=0.2)
    ax.set_title(scenario)
    ax.set_xlabel("cost / clairvoyant optimum")


def cost_ratio_figure(
    rows: list[dict[str, Any]], scenarios: Sequence[str], controllers: Sequence[str]
) -> Any:
    """``cost_ratio.png``: a ranked dot plot per scenario (log x axis).

    One panel per scenario with a bound; one row per controller, ranked by the
    geometric mean over scenarios of its mean ratio (best on top), coloured by
    family; dots: seeds, bar: mean over seeds, black x: an episode lost at the
    safety bound. Scenarios without any ratio (the nonlinear plant) are named, with
    the reason, under the panels.
    """
    plt = _plt()
    shown = _bounded(rows, scenarios)
    absent = [s for s in scenarios if s not in shown]
    ranked = _rank(rows, shown, controllers)
    ncol = min(len(shown), 5) or 1
    nrow = max(1, math.ceil(len(shown) / ncol))
    fig, axes = plt.subplots(
        nrow,
        ncol,
        figsize=(3.2 * ncol + 2.2, 0.28 * len(ranked) * nrow + 2.2),
        sharey=True,
        squeeze=False,
    )
    colours = {f: f"C{i}" for i, f in enumerate(families(controllers))}
    for ax, s in zip(axes.reshape(-1), shown, strict=False):
        _ratio_panel(ax, rows, s, ranked, colours)
    for ax in axes.reshape(-1)[len(shown) :]:
        ax.set_visible(False)
    axes[0, 0].set_yticks(range(len(ranked)), ranked, fontsize=8)
    axes[0, 0].invert_yaxis()
    proxies = [
        plt.Line2D([], [], color=colour, lw=2.5, label=family)
        for family, colour in colours.items()
    ]
    fig.legend(
        handles=proxies,
        loc="upper center",
        ncol=min(len(proxies), 4),
        fontsize=8,
        bbox_to_anchor=(0.5, 1 - 0.3 / fig.get_figheight()),
    )
    note = (
        "1 = the clairvoyant optimum of the same episode; dots: seeds; bar and "
        "number: mean; rows ranked by the geometric mean over the panels."
    )
    note += " x: episode lost at the safety bound." if _any_lost(rows) else ""
    if absent:
        note += (
            f"\nNot shown: {', '.join(absent)} (nonlinear plant: no clairvoyant "
            "bound; its costs are in summary.md)."
        )
    fig.suptitle("Episode cost over the clairvoyant optimum, per scenario", y=0.995)
    fig.text(0.5, 0.01, note, ha="center", va="bottom", fontsize=9)
    top = 1 - (0.3 + 0.2 * math.ceil(len(proxies) / 4)) / fig.get_figheight()
    fig.tight_layout(rect=(0, 0.07 if absent else 0.04, 1, top))
    return fig


#: Colours of the algorithms and line styles of the training scenarios in
#: ``profiles.png`` (references: greys, dashed).
_ALGO_COLOURS = {"recurrent_ppo": "C1", "ppo": "C0", "sac": "C2", "td3": "C3"}
_TRAIN_STYLES = {"eha_random_v0_parameters": "-.", "eha_random_v0": ":",
                 "eha_physical_v1": (0, (5, 1, 1, 1)), "eha_v0": "-"}  # fmt: skip
_REFERENCE_GREYS = {"fixed": "0.65", "self_tuning": "0.35", "oracle_mpc": "0.0"}


def _profile_style(name: str) -> tuple[Any, str]:
    """(line style, colour) of a curve: colour by algorithm, style by training env."""
    if name in _REFERENCE_GREYS:
        return "--", _REFERENCE_GREYS[name]
    algo = next((a for a in _ALGO_COLOURS if name.startswith(a + "_")), None)
    env = next((e for e in _TRAIN_STYLES if name.endswith(e)), None)
    return _TRAIN_STYLES.get(env or "", "-"), _ALGO_COLOURS.get(algo or "", "C4")


def profile_figure(
    rows: list[dict[str, Any]], scenarios: Sequence[str], controllers: Sequence[str]
) -> Any:
    """``profiles.png``: performance profiles of the agents and references.

    Returns None when no agent group or no scenario with a bound is in ``rows``.
    """
    from baselines.benchmark.aggregate import RL_REFERENCES, score_matrix
    from baselines.benchmark.jobs import agent_group, agent_train_seed
    from baselines.common.intervals import performance_profile

    trained = {
        agent_group(r["controller"])
        for r in rows
        if r["kind"] == "episode" and agent_train_seed(r["controller"]) is not None
    }
    agents = trained & set(controllers)
    shown = _bounded(rows, scenarios)
    curves = [c for c in controllers if c in RL_REFERENCES or c in agents]
    if not agents or not shown:
        return None
    plt = _plt()
    fig, axes = plt.subplots(
        1, len(shown), figsize=(3.6 * len(shown) + 2.6, 4.2), sharey=True, squeeze=False
    )
    for ax, s in zip(axes[0], shown, strict=True):
        data = {c: score_matrix(rows, s, c, key="cost_ratio")[0] for c in curves}
        values = [v for m in data.values() for row in m for v in row]
        taus = np.geomspace(min(values) / 1.05, max(values) * 1.05, 200)
        for c, m in data.items():
            if not m:
                continue
            x = np.asarray(m, dtype=float)
            p = performance_profile(x.T if c in RL_REFERENCES else x, taus, reps=500)
            style, colour = _profile_style(c)
            ax.plot(taus, p.fraction, linestyle=style, color=colour, lw=1.4, label=c)
            ax.fill_between(taus, p.low, p.high, color=colour, alpha=0.15, lw=0)
        ax.set_xscale("log")
        ax.set_title(s)
        ax.set_xlabel("tau: cost / clairvoyant optimum")
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("fraction of episodes with cost / optimum <= tau")
    # Every curve of every panel in the legend (an agent may run on one scenario
    # only, as the learned oracle on random_parameters).
    handles: dict[str, Any] = {}
    for ax in axes[0]:
        for h, label in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(label, h)
    axes[0, -1].legend(
        list(handles.values()), list(handles), fontsize=7, loc="upper left",
        bbox_to_anchor=(1.02, 1.0),
    )  # fmt: skip
    fig.suptitle(
        "Performance profiles (higher and further left is better; bands: 95 % "
        "stratified bootstrap over training seeds)"
    )
    fig.tight_layout()
    return fig


def _any_lost(rows: list[dict[str, Any]]) -> bool:
    return any(r.get("terminated") and r.get("cost_ratio") for r in rows)


def _save(fig: Any, path: Path) -> None:
    fig.savefig(path, dpi=100)
    _plt().close(fig)


def make_figures(
    out: Path,
    trajectories: dict[str, dict[str, Any]],
    rows: list[dict[str, Any]],
    scenarios: Sequence[str],
    controllers: Sequence[str],
) -> list[str]:
    """Write every figure the results allow into ``out``; return their file names.

    ``rows`` must carry their cost ratios
    (:func:`baselines.benchmark.aggregate.attach_ratios`).

    Raises
    ------
    gymnasium.error.DependencyNotInstalled
        Without matplotlib (the message names the ``plot`` extra).
    """
    written = []
    if trajectories:
        _save(tracking_figure(trajectories, controllers), out / "tracking.png")
        written.append("tracking.png")
        fig = estimates_figure(trajectories)
        if fig is not None:
            _save(fig, out / "estimates.png")
            written.append("estimates.png")
    _save(cost_ratio_figure(rows, scenarios, controllers), out / "cost_ratio.png")
    written.append("cost_ratio.png")
    fig = profile_figure(rows, scenarios, controllers)
    if fig is not None:
        _save(fig, out / "profiles.png")
        written.append("profiles.png")
    return written
