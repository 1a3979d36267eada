"""From rows to tables: cost ratios, mean ± std per controller and scenario, summary.

Rows are the dicts of :func:`baselines.benchmark.jobs.row_as_dict` (one per job).
:func:`attach_ratios` adds each episode's clairvoyant optimum and cost ratio;
:func:`cost_table` and :func:`metrics_table` are the two Markdown tables of
``summary.md`` (and of the benchmark's stdout); :func:`write_results` writes
``results.json``, ``results.csv`` and ``summary.md``.

Conventions of the tables: mean +- std over seeds (``ddof=0``); a spread below
round-off (:data:`ROUNDOFF` times the mean: identical episodes summed in another
order) prints as ``0``; ``(k lost)`` counts the episodes that ended at the safety
bound, in both tables; a metric column that is 0 in every row is left out and named
under the table.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from baselines.benchmark.jobs import SCRIPTED_CONTROLLERS, agent_group, agent_train_seed
from baselines.cli import atomic_open, atomic_write_text, replace_between
from baselines.common.intervals import iqm_interval, probability_of_improvement
from baselines.evaluation import summarize

__all__ = [
    "METRIC_COLUMNS",
    "ROUNDOFF",
    "attach_ratios",
    "cost_table",
    "episodes",
    "format_mean_std",
    "headline_markdown",
    "verdict_lines",
    "publish_headline",
    "replace_block",
    "metrics_table",
    "read_csv",
    "rl_tables",
    "score_matrix",
    "summary_markdown",
    "write_csv",
    "write_results",
]

#: Relative spread below which a std is round-off (prints as 0): identical costs
#: summed in another order give a numpy std of a few ulp of the mean.
ROUNDOFF = 1e-12

#: Columns of the metrics table: (row key, header, scale to the header's unit).
METRIC_COLUMNS: tuple[tuple[str, str, float], ...] = (
    ("rmse_before", "RMSE before [mm]", 1e3),
    ("rmse_after", "RMSE after [mm]", 1e3),
    ("mf_rmse_after", "MF RMSE after [mm]", 1e3),
    ("reconvergence_time", "reconv. [s]", 1.0),
    ("u_rms", "u rms [V]", 1.0),
    ("saturation_fraction", "sat. [%]", 100.0),
    ("cost_ratio", "cost / optimum", 1.0),
    ("regret_after_change", "regret after change", 1.0),
    ("detection_delay", "detect. [s]", 1.0),
    ("time_to_recover", "recover [s]", 1.0),
)
#: The controller whose post-change cost is the regret's zero: the oracle MPC where
#: it runs (it knows the plant), else the oracle pole placement (the rig).
REGRET_REFERENCES = ("oracle_mpc", "oracle")


def attach_ratios(rows: list[dict[str, Any]]) -> None:
    """Add ``optimum_cost``, ``cost_ratio`` and ``regret_after_change``, in place.

    The optimum is the ``"optimum"`` row of the same (scenario, seed); without one
    (the nonlinear plant) both are None. ``regret_after_change`` is the episode's
    cost after the plant change (``cost_after``) minus that of the first of
    :data:`REGRET_REFERENCES` that ran on the same (scenario, seed).
    """
    after: dict[tuple[Any, Any, str], float] = {
        (r["scenario"], r["seed"], r["controller"]): r["cost_after"]
        for r in rows
        if r["kind"] == "episode" and r.get("cost_after") is not None
    }
    for r in rows:
        if r["kind"] != "episode" or r.get("cost_after") is None:
            continue
        refs = [after.get((r["scenario"], r["seed"], c)) for c in REGRET_REFERENCES]
        ref = next((v for v in refs if v is not None), None)
        r["regret_after_change"] = None if ref is None else r["cost_after"] - ref
    opt = {
        (r["scenario"], r["seed"]): r["cost"]
        for r in rows
        if r["kind"] == "optimum" and r.get("cost")
    }
    for r in rows:
        if r["kind"] != "episode":
            continue
        o = opt.get((r["scenario"], r["seed"]))
        r["optimum_cost"] = o
        r["cost_ratio"] = (r["cost"] / o) if (o and r.get("cost") is not None) else None


def episodes(
    rows: Iterable[dict[str, Any]], scenario: str, controller: str
) -> list[dict[str, Any]]:
    """The episode rows of one (scenario, controller) that did not fail.

    ``controller`` may name an agent group (``ppo_eha_v0`` for the rows of
    ``ppo_eha_v0_seed0``, ``..._seed1``, ...): all its training seeds' rows.
    """
    return [
        r
        for r in rows
        if r["kind"] == "episode"
        and r["scenario"] == scenario
        and (
            r["controller"] == controller or agent_group(r["controller"]) == controller
        )
        and not r.get("error")
    ]


def score_matrix(
    rows: Iterable[dict[str, Any]], scenario: str, controller: str, key: str = "cost"
) -> tuple[list[list[float]], list[int]]:
    """``key`` (the cost) of a controller or agent group: training seeds x episodes.

    Returns the matrix (one row per training seed, a scripted controller's single
    row otherwise; one column per evaluation seed that every row has) and those
    seeds. Failed episodes are left out; lost ones count with their cost.
    """
    table: dict[int, dict[int, float]] = {}
    for r in episodes(list(rows), scenario, controller):
        if r.get(key) is None:
            continue
        run = agent_train_seed(r["controller"])
        table.setdefault(-1 if run is None else run, {})[int(r["seed"])] = r[key]
    if not table:
        return [], []
    common = sorted(set.intersection(*(set(v) for v in table.values())))
    return [[table[k][e] for e in common] for k in sorted(table)], common


def _lost(sel: Sequence[dict[str, Any]]) -> str:
    n = sum(1 for r in sel if r.get("terminated"))
    return f" ({n} lost)" if n else ""


def format_mean_std(
    mean: float, std: float, fmt: str = ".3g", *, sci_from: float | None = 1000.0
) -> str:
    """``"mean ± std"``; a std below round-off of the mean (:data:`ROUNDOFF`) is 0.

    ``fmt`` formats the mean and ``.2g`` the std, except from ``|mean| >=
    sci_from`` on, where they are ``.3e`` and ``.1e`` (None: never).

    >>> format_mean_std(0.806, 1.1e-16)
    '0.806 ± 0'
    >>> format_mean_std(711.8, 2.07, ".4g", sci_from=None)
    '711.8 ± 2.1'
    >>> format_mean_std(94390.0, 150000.0)
    '9.439e+04 ± 1.5e+05'
    """
    if sci_from is not None and abs(mean) >= sci_from:
        fmt, sd_fmt = ".3e", ".1e"
    else:
        sd_fmt = ".2g"
    sd = "0" if std <= ROUNDOFF * abs(mean) else f"{std:{sd_fmt}}"
    return f"{mean:{fmt}} ± {sd}"


def _head(scenarios: Sequence[str]) -> list[str]:
    """The header and rule of a controllers x scenarios table."""
    return [
        "| controller | " + " | ".join(scenarios) + " |",
        "|---|" + "---|" * len(scenarios),
    ]


def cost_table(
    rows: list[dict[str, Any]], scenarios: Sequence[str], controllers: Sequence[str]
) -> str:
    """Markdown table controllers x scenarios: episode cost mean ± std, ``(k lost)``.

    The last line is the clairvoyant optimum (mean over seeds; ``-`` where there is
    no bound).
    """
    lines = _head(scenarios)
    for c in controllers:
        cells = []
        for s in scenarios:
            sel = [r for r in episodes(rows, s, c) if r.get("cost") is not None]
            if not sel:
                cells.append("-")
                continue
            m, sd, _ = summarize(sel, ("cost",))["cost"]
            cells.append(format_mean_std(m, sd, ".4g", sci_from=None) + _lost(sel))
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    opt = []
    for s in scenarios:
        sel = [
            r
            for r in rows
            if r["kind"] == "optimum" and r["scenario"] == s and r.get("cost")
        ]
        m, _, n = summarize(sel, ("cost",))["cost"]
        opt.append(f"{m:.3g}" if n else "-")
    lines.append("| *clairvoyant optimum* | " + " | ".join(opt) + " |")
    return "\n".join(lines)


def _metric_cells(
    sel: list[dict[str, Any]], columns: Sequence[tuple[str, str, float]]
) -> list[str]:
    stats = summarize(sel, tuple(key for key, _, _ in columns))
    cells = []
    for key, _, scale in columns:
        m, sd, n = stats[key]
        if n == 0:
            cells.append("-")
            continue
        cell = format_mean_std(m * scale, sd * scale)
        cells.append(cell + ("" if n == len(sel) else f" ({n} of {len(sel)})"))
    return cells


def _all_zero(rows: list[dict[str, Any]], key: str) -> bool:
    vals = [r.get(key) for r in rows if r["kind"] == "episode" and not r.get("error")]
    present = [v for v in vals if v is not None]
    return bool(present) and all(v == 0 for v in present)


def metrics_table(
    rows: list[dict[str, Any]],
    scenarios: Sequence[str],
    controllers: Sequence[str],
) -> tuple[str, list[str]]:
    """Markdown table (scenario, controller) x metrics, mean ± std over seeds.

    Returns
    -------
    table : str
        One line per (scenario, controller) with rows; ``-`` for a metric no row
        has, ``(m of n)`` when only m of the n episodes have it; the last column
        is the number of episodes and ``(k lost)``.
    dropped : list of str
        Headers of the columns left out because they are 0 in every row.
    """
    dropped = [head for key, head, _ in METRIC_COLUMNS if _all_zero(rows, key)]
    kept = [c for c in METRIC_COLUMNS if c[1] not in dropped]
    lines = [
        "| scenario | controller | " + " | ".join(c[1] for c in kept) + " | n |",
        "|" + "---|" * (len(kept) + 3),
    ]
    for s in scenarios:
        for c in controllers:
            sel = episodes(rows, s, c)
            if sel:
                cells = _metric_cells(sel, kept)
                n = f"{len(sel)}{_lost(sel)}"
                lines.append(f"| {s} | {c} | " + " | ".join(cells) + f" | {n} |")
    return "\n".join(lines), dropped


#: Scripted controllers shown beside the agents in the RL tables.
RL_REFERENCES = ("fixed", "self_tuning", "oracle_mpc")


def one_task(rows: Sequence[dict[str, Any]], scenario: str) -> bool:
    """Whether a scenario's evaluation seeds all give the same episode.

    True when every scripted controller's cost is the same (to :data:`ROUNDOFF`) on
    every seed: a deterministic scenario is one task, and its seeds are not
    independent episodes (an interval over them would be too narrow).
    """
    costs: dict[str, list[float]] = {}
    for r in rows:
        if (
            r["kind"] == "episode"
            and r["scenario"] == scenario
            and agent_train_seed(r["controller"]) is None
            and r.get("cost") is not None
        ):
            costs.setdefault(r["controller"], []).append(float(r["cost"]))
    return bool(costs) and all(
        len(c) > 1 and max(c) - min(c) <= ROUNDOFF * abs(max(c)) for c in costs.values()
    )


def task_matrix(
    rows: list[dict[str, Any]], scenario: str, controller: str
) -> tuple[list[list[float]], list[int]]:
    """:func:`score_matrix`, a deterministic scenario as one task (runs x 1).

    On a scenario of :func:`one_task` only the first evaluation seed is kept.
    """
    m, seeds = score_matrix(rows, scenario, controller)
    if m and one_task(rows, scenario):
        return [row[:1] for row in m], seeds[:1]
    return m, seeds


def _interval_cell(matrix: list[list[float]], scripted: bool) -> str:
    import numpy as np

    if not matrix:
        return "-"
    x = np.asarray(matrix, dtype=float)
    # A scripted controller has one run per episode: its episodes are the runs.
    ci = iqm_interval(x.T if scripted else x)
    return f"{ci.value:.4g} [{ci.low:.4g}, {ci.high:.4g}]"


#: The scenarios of the verdict, with what each tests.
VERDICT_SCENARIOS = {
    "paper": "the paper's change, one episode",
    "random": "random changes",
    "physical_v1": "the rig, supply drop",
}


def _iqm(rows: list[dict[str, Any]], scenario: str, controller: str) -> Any:
    import numpy as np

    m, _ = task_matrix(rows, scenario, controller)
    x = np.asarray(m, dtype=float)
    scripted = agent_train_seed(episodes(rows, scenario, controller)[0]["controller"])
    return iqm_interval(x.T if scripted is None else x)


def _poi(rows: list[dict[str, Any]], scenario: str, x: str, y: str) -> float:
    """P(x costs less than y on the same episode), over x's runs x y's runs."""
    mx, sx = task_matrix(rows, scenario, x)
    my, sy = task_matrix(rows, scenario, y)
    both = sorted(set(sx) & set(sy))
    pick = lambda m, s: [[row[s.index(e)] for e in both] for row in m]  # noqa: E731
    return probability_of_improvement(pick(mx, sx), pick(my, sy))


def _median(rows: list[dict[str, Any]], scenario: str, c: str, key: str) -> float:
    import numpy as np

    vals = [r[key] for r in episodes(rows, scenario, c) if r.get(key) is not None]
    return float(np.median(vals)) if vals else math.nan


#: Marks an agent group whose runs do not follow the RL protocol (models/README.md).
LEGACY_MARK = "§"
_ROOT = Path(__file__).resolve().parents[2]
_LEGACY_NOTE = (
    "trained before the RL protocol: selected on its test episode or its final "
    "checkpoint untested (models/README.md)."
)


def follows_protocol(rows: Iterable[dict[str, Any]], group: str) -> bool:
    """Whether every checkpoint of an agent group follows the RL protocol.

    Read from each row's ``agent_path``'s ``metadata.json`` (relative paths from the
    working folder, else from the repository); True for a scripted controller and
    where no metadata is found.
    """
    from baselines.rl.episodes import protocol_status

    paths = {
        Path(r["agent_path"]).parent
        for r in rows
        if r.get("agent_path") and agent_group(r["controller"]) == group
    }
    for d in paths:
        found = [m for m in (d, _ROOT / d) if (m / "metadata.json").is_file()]
        meta = json.loads((found[0] / "metadata.json").read_text()) if found else {}
        if meta and protocol_status(meta) != "yes":
            return False
    return True


def _name(rows: list[dict[str, Any]], c: str) -> str:
    return f"`{c}`" + ("" if follows_protocol(rows, c) else LEGACY_MARK)


def _recovery(rows: list[dict[str, Any]], scenario: str, c: str) -> str:
    """The median time to recover, an episode that never recovers counting as last."""
    import numpy as np

    sel = [r for r in episodes(rows, scenario, c) if "time_to_recover" in r]
    if not sel:
        return ""
    vals = [math.inf if r["time_to_recover"] is None else r["time_to_recover"]
            for r in sel]  # fmt: skip
    med = float(np.median(vals))
    return "never" if math.isinf(med) else f"after {med:.2f} s"


def verdict_lines(rows: list[dict[str, Any]]) -> list[str]:
    """Where adaptation beats learning, by how much, and how fast each adapts.

    A bullet per scenario of :data:`VERDICT_SCENARIOS` present in ``rows``: the best
    (lowest IQM cost) self-tuning controller against the best agent group, with
    their IQMs [95 % CI], the ratio and the probability that the winner costs less on
    the same episode; under it, a second-level bullet with the median regret after
    the change (against the reference of :data:`REGRET_REFERENCES`), the self-tuning
    controller's median detection delay and both median times to recover
    (:func:`baselines.evaluation.time_to_recover`).
    """
    lines = []
    for s, what in VERDICT_SCENARIOS.items():
        have = {agent_group(r["controller"]) for r in rows
                if r["kind"] == "episode" and r["scenario"] == s}  # fmt: skip
        adaptive = [c for c in have if c.startswith("self_tuning")]
        agents = sorted(have - set(SCRIPTED_CONTROLLERS))
        if not adaptive or not agents:
            continue
        a = min(adaptive, key=lambda c: _iqm(rows, s, c).value)
        g = min(agents, key=lambda c: _iqm(rows, s, c).value)
        ia, ig = _iqm(rows, s, a), _iqm(rows, s, g)
        win, lose = (a, g) if ia.value <= ig.value else (g, a)
        kind = "adaptation" if win == a else "learning"
        iw, il = (ia, ig) if win == a else (ig, ia)
        ref = next((c for c in REGRET_REFERENCES if c in have), "the oracle")
        ra, rg = (_median(rows, s, c, "regret_after_change") for c in (a, g))
        delay = _median(rows, s, a, "detection_delay")
        line = (
            f"- **{s}** ({what}): {kind} wins, {_name(rows, win)} {iw.value:.4g} "
            f"[{iw.low:.4g}, {iw.high:.4g}] against {_name(rows, lose)} {il.value:.4g} "
            f"[{il.low:.4g}, {il.high:.4g}] ({il.value / iw.value:.2f}x; it costs less "
            f"on the same episode with probability {_poi(rows, s, win, lose):.2f})"
        )
        how = []  # how each adapts: a second-level bullet
        if math.isfinite(ra) and math.isfinite(rg):
            how.append(
                f"regret after the change against `{ref}`, median: `{a}` {ra:.4g}, "
                f"{_name(rows, g)} {rg:.4g}"
            )
        if math.isfinite(delay):
            how.append(f"`{a}` detects the change in {delay:.2f} s")
        ta, tg = (_recovery(rows, s, c) for c in (a, g))
        if ta or tg:
            how.append(
                f"back in the oracle's band, median: `{a}` {ta or '-'}, "
                f"{_name(rows, g)} {tg or '-'}"
            )
        lines.append(line + ".")
        if how:
            lines.append("  - " + "; ".join(how) + ".")
    return lines


def rl_tables(
    rows: list[dict[str, Any]], scenarios: Sequence[str], controllers: Sequence[str]
) -> str:
    """The RL section of ``summary.md``: IQM [95 % CI] and P(agent < self_tuning).

    ``controllers`` are the display names (agent groups); the agents are those
    whose rows carry a training seed. Empty when no agent ran.
    """
    groups = [
        c
        for c in controllers
        if any(
            agent_group(r["controller"]) == c
            and agent_train_seed(r["controller"]) is not None
            for r in rows
        )
    ]
    if not groups:
        return ""
    refs = [c for c in RL_REFERENCES if c in controllers]
    head = "| controller | runs | " + " | ".join(scenarios) + " |"
    rule = "|---|---|" + "---|" * len(scenarios)
    iqm_lines, poi_lines = [head, rule], [head, rule]
    baseline = {s: task_matrix(rows, s, "self_tuning") for s in scenarios}
    for c in refs + groups:
        cells, pois, runs = [], [], 0
        for s in scenarios:
            m, seeds = task_matrix(rows, s, c)
            runs = max(runs, len(m))
            cells.append(_interval_cell(m, c in refs))
            base, base_seeds = baseline[s]
            both = sorted(set(seeds) & set(base_seeds))
            if c in refs or not both or not m:
                pois.append("-")
                continue
            x = [[row[seeds.index(e)] for e in both] for row in m]
            y = [[base[0][base_seeds.index(e)] for e in both]]
            pois.append(f"{probability_of_improvement(x, y):.2f}")
        label = "1 (episodes as runs)" if c in refs else str(runs)
        iqm_lines.append(f"| {c} | {label} | " + " | ".join(cells) + " |")
        if c not in refs:
            poi_lines.append(f"| {c} | {runs} | " + " | ".join(pois) + " |")
    return "\n".join(
        [
            "## RL agents: IQM with 95 % intervals (the transfer matrix)",
            "",
            _RL_INTRO,
            "",
            *iqm_lines,
            "",
            "Probability of improvement over the self-tuning controller, P(agent "
            "episode costs less than self_tuning's on the same episode seed), "
            "averaged over the episodes (0.5: a tie; rliable's definition):",
            "",
            *poi_lines,
            "",
        ]
    )


_RL_INTRO = (
    "Each agent group is several training seeds (`<group>/seed<k>/` in models/), "
    "trained on the scenario its name gives (`eha_v0`: paper, `eha_random_v0`: "
    "random, `eha_random_v0_parameters`: random_parameters, `eha_physical_v1`: "
    "physical_v1) and evaluated on every scenario whose observations it was "
    "trained with: rows are trained-on, columns evaluated-on. Cells: the "
    "interquartile mean of the episode cost over training "
    "seeds x evaluation episodes, and its 95 % stratified-bootstrap interval (2000 "
    "resamples; training seeds resampled within each episode, as rliable's "
    "`get_interval_estimates`); for the scripted references, whose runs are "
    "deterministic, the episodes are resampled. A deterministic scenario (every "
    "seed the same episode: paper, printed) is one task: training seeds x 1. "
    "Lower is better."
)


#: Rows and columns of the README's headline table (those present in a run).
HEADLINE_SCRIPTED = (
    "fixed",
    "self_tuning",
    "oracle",
    "self_tuning_tuned",
    "oracle_mpc",
)
HEADLINE_SCENARIOS = ("paper", "random", "noise", "physical_v1")
#: Most agent groups shown (the best per scenario first).
HEADLINE_AGENTS = 3
#: A cell is marked sensitive (its figures may move between machines: a loop far
#: from regulation amplifies the last bits of the arithmetic) when an episode of it
#: was lost or cost more than this times the oracle's median on the scenario (the
#: cell's own median where no oracle ran).
SENSITIVE_SPREAD = 10.0
README_START = "<!-- benchmark-headline:start (written by scripts/benchmark.py) -->"
README_END = "<!-- benchmark-headline:end -->"


def _sensitive(rows: list[dict[str, Any]], scenario: str, controller: str) -> bool:
    def costs(c: str) -> list[float]:
        sel = episodes(rows, scenario, c)
        return sorted(float(r["cost"]) for r in sel if r.get("cost") is not None)

    own = costs(controller)
    if not own:
        return False
    ref = costs("oracle") or own  # the plant's own regulated cost, where known
    lost = any(r.get("terminated") for r in episodes(rows, scenario, controller))
    return lost or own[-1] > SENSITIVE_SPREAD * ref[len(ref) // 2]


def headline_markdown(rows: list[dict[str, Any]]) -> str:
    """The README's headline: IQM [95 % CI] of the episode cost and a verdict line.

    Rows: :data:`HEADLINE_SCRIPTED` and at most :data:`HEADLINE_AGENTS` agent groups:
    the best on each scenario of :data:`HEADLINE_SCENARIOS`, then the next best on
    the first stochastic one;
    columns: those scenarios present in ``rows``. Cells as in :func:`rl_tables`,
    ``‡`` where the cell is sensitive (:data:`SENSITIVE_SPREAD`), :data:`LEGACY_MARK`
    after an agent trained before the RL protocol; then :func:`verdict_lines`.
    """
    import numpy as np

    scen = [s for s in HEADLINE_SCENARIOS if any(r["scenario"] == s for r in rows)]
    have = {agent_group(r["controller"]) for r in rows if r["kind"] == "episode"}
    scripted = [c for c in HEADLINE_SCRIPTED if c in have]
    groups = sorted(have - set(SCRIPTED_CONTROLLERS))  # agents, one seed or several
    stochastic = [s for s in scen if not one_task(rows, s)]

    def value(c: str, s: str) -> float:
        m, _ = task_matrix(rows, s, c)
        x = np.asarray(m, dtype=float)
        return iqm_interval(x if c in groups else x.T).value if m else math.inf

    picked = [min(groups, key=lambda c: value(c, s)) for s in scen if groups]
    if stochastic:
        picked += sorted(groups, key=lambda c: value(c, stochastic[0]))
    shown = scripted + list(dict.fromkeys(picked))[:HEADLINE_AGENTS]
    lines = _head(scen)
    for c in shown:
        cells = []
        for s in scen:
            cell = _interval_cell(task_matrix(rows, s, c)[0], c not in groups)
            cells.append(cell + (" ‡" if _sensitive(rows, s, c) else ""))
        name = c if follows_protocol(rows, c) else c + LEGACY_MARK
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    verdict = verdict_lines(rows)
    if verdict:
        lines += ["", "Where adaptation beats learning (IQM [95 % CI]):", "", *verdict]
    if any(LEGACY_MARK in x for x in lines):
        lines += ["", f"{LEGACY_MARK} " + _LEGACY_NOTE]
    return "\n".join(lines)


def replace_block(text: str, block: str) -> str:
    """``text`` with ``block`` between :data:`README_START` and :data:`README_END`.

    Raises ValueError when the markers are missing or out of order.
    """
    return replace_between(text, README_START, README_END, block)


def publish_headline(readme: str | Path, rows: list[dict[str, Any]]) -> None:
    """Write :func:`headline_markdown` of ``rows`` between the markers of ``readme``."""
    path = Path(readme)
    atomic_write_text(path, replace_block(path.read_text(), headline_markdown(rows)))


_INTRO = (
    "Mean ± std over seeds of evaluation episodes (not training returns); a spread "
    "below round-off (identical episodes) prints as ± 0. 'before'/'after': windows "
    "before and after the plant change; MF: model-following error y_m - y (y_m = "
    "K_f B / T r on the true B, with the controller's T; pole-placement controllers "
    "only); reconv.: time after the change until the parameter error stays below 5 % "
    "(estimating controllers); recover: time after the change until the tracking "
    "error stays within 1.1 x the oracle's plus 1 mm (every controller and agent); "
    "cost / optimum: the episode cost over the clairvoyant "
    "optimum of the same episode (1.0 is the physical limit; none for the nonlinear "
    "`physical_v1` plant). '(k lost)', in both tables: k of the episodes ended early "
    "at the safety bound (their cost includes the termination cost)."
)

_COST_INTRO = (
    "Mean ± std over seeds of the env's cost (summed info['cost']). The clairvoyant "
    "optimum knows the whole reference in advance; `oracle_mpc` (knows the plant, "
    "sees no reference preview) is the practical floor for a causal controller that "
    "sees what the others see; `oracle_mpc_preview` also sees r(k+1..k+10)."
)


def summary_markdown(
    rows: list[dict[str, Any]],
    scenarios: Sequence[str],
    controllers: Sequence[str],
    prov: dict[str, Any],
) -> str:
    """The text of ``summary.md``: both tables, failed jobs, provenance."""
    table, dropped = metrics_table(rows, scenarios, controllers)
    wall = prov.get("wall_time_s", math.nan)
    md = [
        "# Benchmark results",
        "",
        f"Command: `{prov['command']}` ({prov['machine']}, {wall:.0f} s wall).",
        "",
        *(
            [
                "## Where adaptation beats learning",
                "",
                *v,
                "",
                f"{LEGACY_MARK} " + _LEGACY_NOTE,
                "",
            ]
            if (v := verdict_lines(rows))
            else []
        ),  # fmt: skip
        _INTRO,
        "",
        "## Episode cost per controller and scenario",
        "",
        _COST_INTRO,
        "",
        cost_table(rows, scenarios, controllers),
        "",
        *([rl] if (rl := rl_tables(rows, scenarios, controllers)) else []),
        "## All metrics",
        "",
        table,
        "",
    ]
    if dropped:
        md += [f"Left out (0 in every row): {', '.join(dropped)}.", ""]
    errors = [r for r in rows if r.get("error")]
    if errors:
        md += ["## Failed jobs", ""]
        md += [
            f"- {r['controller']} / {r['scenario']} / seed {r['seed']}: "
            f"{str(r['error']).splitlines()[0]}"
            for r in errors
        ]
        md += [""]
    prov = {k: v for k, v in prov.items() if k != "commit"}
    md += ["## Provenance", "", "```", json.dumps(prov, indent=1), "```", ""]
    return "\n".join(md)


def write_csv(path: str | Path, rows: list[dict[str, Any]]) -> None:
    """Rows as CSV (columns in first-seen order, None as empty), atomically."""
    fields: list[str] = list(dict.fromkeys(k for r in rows for k in r))
    with atomic_open(path) as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in fields})


def _cell(text: str) -> Any:
    if text == "":
        return None
    if text in ("True", "False"):
        return text == "True"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def read_csv(path: str | Path) -> list[dict[str, Any]]:
    """The rows :func:`write_csv` wrote: empty cells None, numbers and bools parsed."""
    with Path(path).open(newline="") as f:
        return [{k: _cell(v) for k, v in r.items()} for r in csv.DictReader(f)]


def write_results(
    out: Path,
    rows: list[dict[str, Any]],
    args: dict[str, Any],
    prov: dict[str, Any],
    scenarios: Sequence[str],
    controllers: Sequence[str],
) -> str:
    """Write ``results.json``, ``results.csv``, ``summary.md`` and ``headline.md``.

    Ratios are attached to ``rows`` first (:func:`attach_ratios`). Returns the two
    tables, for stdout.
    """
    attach_ratios(rows)
    atomic_write_text(
        out / "results.json",
        json.dumps(
            {"provenance": prov, "args": args, "rows": rows}, indent=1, default=str
        ),
    )
    write_csv(out / "results.csv", rows)
    atomic_write_text(out / "headline.md", headline_markdown(rows) + "\n")
    atomic_write_text(
        out / "summary.md", summary_markdown(rows, scenarios, controllers, prov)
    )
    table, _ = metrics_table(rows, scenarios, controllers)
    return cost_table(rows, scenarios, controllers) + "\n\n" + table
