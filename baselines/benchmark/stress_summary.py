"""The stress suite's summary: ratios to the oracle, the targets' figures, the tables.

:func:`summarize` turns the rows of :mod:`baselines.benchmark.stress` into one entry
per (family, controller); the ``render_*`` functions write docs/STRESS.md's tables
(``scripts/stress.py --doc``), :func:`write_doc_section` puts a section in its place.
"""

from __future__ import annotations

import statistics
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, cast

from baselines.benchmark.stress import RIG_FAMILIES

__all__ = [
    "AGENT_NOTES",
    "AGENT_OPPONENT",
    "NOTES",
    "RIG_NOTES",
    "TRANSIENT_REFERENCE",
    "doc_section",
    "ratios",
    "render_agent_table",
    "render_gap_table",
    "render_table",
    "render_transient_table",
    "summarize",
    "write_doc_section",
]


def _partner(controller: str, base: str) -> str:
    """The ``base`` controller ("oracle", "fixed") of the same desired polynomial."""
    return f"{base}_tuned" if controller.endswith("_tuned") else base


def ratios(
    rows: Sequence[dict[str, Any]],
    key: str = "post_change_cost",
    reference: str = "oracle",
) -> list[float | None]:
    """Each row's ``key`` cost over that of the ``reference`` controller.

    The partner is ``reference`` (``oracle_tuned`` for ``*_tuned`` controllers when
    it is ``oracle``) on the same family and seed; None where it is missing or
    either cost is undefined.
    """
    cost = {(r["family"], r["controller"], r["seed"]): r.get(key) for r in rows}
    out: list[float | None] = []
    for r in rows:
        mine = r.get(key)
        ref_name = (
            _partner(r["controller"], "oracle") if reference == "oracle" else reference
        )
        ref = cost.get((r["family"], ref_name, r["seed"]))
        out.append(mine / ref if mine is not None and ref else None)
    return out


def summarize(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One entry per (family, controller), in the order first seen.

    Keys: ``family``, ``controller``, ``seeds``, ``within_1_1`` and ``within_1_2``
    (shares of seeds with a ratio at most 1.1 and 1.2), ``median_ratio``,
    ``worst_ratio`` and ``worst_seed``, ``lost``, ``lost_oracle_survives``,
    ``lost_fixed_survives`` (against the partner of the same T); against the
    fixed controller of the same T on the same seeds: ``mean_ratio`` (mean ratio to
    the oracle), ``gap_closed`` (``(m_fixed - m) / (m_fixed - 1)`` with ``m`` the
    mean ratio to the oracle over the seeds both have; 1: the oracle's cost, 0:
    the fixed controller's; None if ``m_fixed <= 1``: the oracle is no better than
    the fixed controller, no gap to close), ``mean_vs_fixed`` (mean of
    the per-seed post-change cost over the fixed controller's), ``worst_vs_fixed``
    and ``worst_vs_fixed_seed``, ``worse_than_fixed`` (seeds above
    :data:`TARGET_VS_FIXED` times the larger of the fixed and the oracle cost),
    ``fixed_gap`` (``1 - 1 / m_fixed``: the fixed-oracle gap as a share of the
    fixed cost).
    """
    rows = [r for r in rows if not r.get("error")]
    groups: dict[tuple[str, str], list[tuple[dict[str, Any], float | None]]] = {}
    from baselines.benchmark.jobs import agent_group

    settled = ratios(rows, "settled_cost")
    late = ratios(rows, reference=TRANSIENT_REFERENCE)
    extra: dict[tuple[str, str], list[tuple[float | None, float | None]]] = {}
    for r, q, qs_, ql in zip(rows, ratios(rows), settled, late, strict=True):
        key = (r["family"], agent_group(r["controller"]))  # an agent's seeds pooled
        groups.setdefault(key, []).append((r, q))
        extra.setdefault(key, []).append((qs_, ql))
    out = []
    for (family, ctrl), members in groups.items():
        qs = [(q, r["seed"]) for r, q in members if q is not None]
        worst = max(qs, key=lambda x: x[0], default=(None, None))  # first worst seed
        survivors = {
            base: {
                r["seed"]
                for r in rows
                if (r["family"], r["controller"]) == (family, _partner(ctrl, base))
                and not r["lost"]
            }
            for base in ("oracle", "fixed")
        }

        out.append(
            {
                "family": family,
                "controller": ctrl,
                "seeds": len(members),
                "within_1_1": _share([q for q, _ in qs], 1.1),
                "within_1_2": _share([q for q, _ in qs], 1.2),
                "median_ratio": statistics.median(q for q, _ in qs) if qs else None,
                "worst_ratio": worst[0],
                "worst_seed": worst[1],
                "lost": sum(bool(r["lost"]) for r, _ in members),
                "lost_oracle_survives": _lost_in(members, survivors["oracle"]),
                "lost_fixed_survives": _lost_in(members, survivors["fixed"]),
                **_against_fixed(family, ctrl, members, rows, qs),
                **_transient(extra[(family, ctrl)], members),
            }
        )
    return out


#: The reference of the transient target: the oracle six samples late (the samples
#: an exact re-identification of the six parameters takes).
TRANSIENT_REFERENCE = "oracle_delay6"


def _transient(
    pairs: list[tuple[float | None, float | None]],
    members: list[tuple[dict[str, Any], float | None]],
) -> dict[str, Any]:
    """Settled ratio to the oracle, whole post-change ratio to the late oracle."""
    seeds = [r["seed"] for r, _ in members]
    st = [(q, s) for (q, _), s in zip(pairs, seeds, strict=True) if q is not None]
    lt = [(q, s) for (_, q), s in zip(pairs, seeds, strict=True) if q is not None]
    worst_st = max(st, key=lambda x: x[0], default=(None, None))
    worst_lt = max(lt, key=lambda x: x[0], default=(None, None))
    return {
        "worst_settled_ratio": worst_st[0],
        "worst_settled_seed": worst_st[1],
        "late_within_1_2": _share([q for q, _ in lt], 1.2),
        "worst_late_ratio": worst_lt[0],
        "worst_late_seed": worst_lt[1],
    }


#: The target of the rig families: at least this share of the gap between the
#: fixed controller and the oracle closed ...
TARGET_GAP_CLOSED = 0.5
#: ... on every family whose gap is at least this share of the fixed cost ...
TARGET_MIN_GAP = 0.02
#: ... and per seed never above this factor of the larger of the fixed and the
#: oracle's post-change cost.
TARGET_VS_FIXED = 1.01


def _against_fixed(
    family: str,
    ctrl: str,
    members: list[tuple[dict[str, Any], float | None]],
    rows: Sequence[dict[str, Any]],
    qs: list[tuple[float, int]],
) -> dict[str, Any]:
    """Mean ratio, share of the fixed-oracle gap closed, cost against fixed's."""
    fixed_name = _partner(ctrl, "fixed")

    def cost(name: str) -> dict[int, float | None]:  # seed -> post-change cost
        return {
            r["seed"]: r.get("post_change_cost")
            for r in rows
            if (r["family"], r["controller"]) == (family, name)
        }

    fixed, oracle = cost(fixed_name), cost(_partner(ctrl, "oracle"))
    fixed_q = {
        r["seed"]: q
        for r, q in zip(rows, ratios(rows), strict=True)
        if (r["family"], r["controller"]) == (family, fixed_name) and q is not None
    }
    paired = [(q, fixed_q[seed], seed) for q, seed in qs if seed in fixed_q]
    vs = [
        (r["post_change_cost"] / fixed[r["seed"]], r["seed"])
        for r, _ in members
        if r.get("post_change_cost") is not None and fixed.get(r["seed"])
    ]
    # (the cast: the rows kept have a fixed cost, not None)
    worse = sum(
        r["post_change_cost"]
        > TARGET_VS_FIXED
        * max(cast(float, fixed[r["seed"]]), oracle.get(r["seed"]) or 0.0)
        for r, _ in members
        if r.get("post_change_cost") is not None and fixed.get(r["seed"])
    )
    mean_q = statistics.fmean(q for q, _, _ in paired) if paired else None
    mean_fixed = statistics.fmean(f for _, f, _ in paired) if paired else None
    gap = None
    if mean_q is not None and mean_fixed is not None and mean_fixed > 1.0:
        gap = (mean_fixed - mean_q) / (mean_fixed - 1.0)
    worst = max(vs, key=lambda x: x[0], default=(None, None))
    return {
        "mean_ratio": statistics.fmean(q for q, _ in qs) if qs else None,
        "gap_closed": gap,
        "mean_vs_fixed": statistics.fmean(v for v, _ in vs) if vs else None,
        "worst_vs_fixed": worst[0],
        "worst_vs_fixed_seed": worst[1],
        "worse_than_fixed": worse,
        "fixed_gap": None if mean_fixed is None else 1.0 - 1.0 / mean_fixed,
    }


def _lost_in(members: list[tuple[dict[str, Any], Any]], seeds: set[int]) -> int:
    return sum(bool(r["lost"]) and r["seed"] in seeds for r, _ in members)


def _share(qs: list[float], level: float) -> float | None:
    return sum(q <= level for q in qs) / len(qs) if qs else None


def _fmt(v: Any, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def render_table(summary: Sequence[dict[str, Any]]) -> str:
    """The summary as a Markdown table (ratios to the oracle of the same T)."""
    head = (
        "| family | controller | seeds | <= 1.1x | <= 1.2x | median | worst (seed) "
        "| lost | lost, oracle survives | lost, fixed survives |\n"
        "|---|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = [
        f"| {s['family']} | {s['controller']} | {s['seeds']} "
        f"| {_fmt(s['within_1_1'], '.0%')} | {_fmt(s['within_1_2'], '.0%')} "
        f"| {_fmt(s['median_ratio'], '.4g')} "
        f"| {_fmt(s['worst_ratio'], '.4g')} ({_fmt(s['worst_seed'], 'd')}) "
        f"| {s['lost']} | {s['lost_oracle_survives']} | {s['lost_fixed_survives']} |"
        for s in summary
    ]
    return head + "\n".join(lines) + "\n"


def render_transient_table(summary: Sequence[dict[str, Any]]) -> str:
    """Settled cost against the oracle, the transient against the late oracle.

    Targets: the settled cost at most 1.2x the oracle's on every episode; the whole
    post-change cost at most 1.2x :data:`TRANSIENT_REFERENCE`'s on at least 95 % of
    a family's episodes and at most 2x on every one. Rows without a late-oracle
    partner (the oracles, or a run without ``oracle_delay6``) show "-".
    """
    head = (
        "| family | controller | settled: worst (seed) | <= 1.2x late oracle "
        "| worst vs late oracle (seed) | target: settled | target: transient |\n"
        "|---|---|---|---|---|---|---|\n"
    )
    lines = []
    for s in summary:
        if s["controller"].startswith("oracle") or s["worst_late_ratio"] is None:
            continue
        st, lt, wl = (
            s["worst_settled_ratio"],
            s["late_within_1_2"],
            s["worst_late_ratio"],
        )
        v_st = "-" if st is None else ("met" if st <= 1.2 else "missed")
        v_lt = "met" if lt >= 0.95 and wl <= 2.0 else "missed"
        lines.append(
            f"| {s['family']} | {s['controller']} "
            f"| {_fmt(st, '.4g')} ({_fmt(s['worst_settled_seed'], 'd')}) "
            f"| {_fmt(lt, '.0%')} "
            f"| {_fmt(wl, '.4g')} ({_fmt(s['worst_late_seed'], 'd')}) "
            f"| {v_st} | {v_lt} |"
        )
    return head + "\n".join(lines) + "\n"


#: The controller the agents are set against in :func:`render_agent_table`.
AGENT_OPPONENT = "self_tuning"
#: What :func:`render_agent_table`'s columns are (docs/STRESS.md).
AGENT_NOTES = (
    f"each row sets `{AGENT_OPPONENT}` against an agent on the same episodes of a "
    "family: the post-change cost over the oracle's as an IQM with its 95 % "
    "stratified-bootstrap interval (an agent's training seeds pooled), the episodes "
    "lost (an agent's: over its training seeds), and the probability that the agent "
    "costs less on the same episode. The "
    "IQM leaves out the worst quarter of the episodes: read the lost counts beside it."
)


def _by_seed(by: dict[str, dict[int, float]], seeds: list[int]) -> Any:
    """The ratios of each controller name (a row) on ``seeds`` (the columns)."""
    import numpy as np

    return np.array([[one[s] for s in seeds] for one in by.values()])


def render_agent_table(rows: Sequence[dict[str, Any]]) -> str:
    """Per family, :data:`AGENT_OPPONENT` against each agent on the same episodes.

    The post-change cost over the oracle's: IQM with its 95 % stratified-bootstrap
    interval (:func:`baselines.common.intervals.iqm_interval`; the episodes are the
    runs of one task, and an agent with several training seeds has the seeds as the
    runs of each episode), the episodes lost, and the probability that the agent
    costs less than :data:`AGENT_OPPONENT` on the same episode
    (:func:`~baselines.common.intervals.probability_of_improvement`, the episodes as
    tasks). The episodes are those both have a ratio for (a pair with none in
    common has no row). "" when ``rows`` has no agent or no :data:`AGENT_OPPONENT`.
    """
    from baselines.benchmark.jobs import agent_group, agent_train_seed
    from baselines.common.intervals import iqm_interval, probability_of_improvement

    rows = [r for r in rows if not r.get("error")]
    ratio: dict[tuple[str, str], dict[str, dict[int, float]]] = {}
    for r, q in zip(rows, ratios(rows), strict=True):
        if q is not None:
            group = ratio.setdefault((r["family"], agent_group(r["controller"])), {})
            group.setdefault(r["controller"], {})[r["seed"]] = q
    lost = {(r["family"], r["controller"], r["seed"]): bool(r["lost"]) for r in rows}
    agents = sorted(
        {
            group
            for (_, group), by in ratio.items()
            if agent_train_seed(next(iter(by))) is not None
        }
    )
    lines = []
    for family in dict.fromkeys(f for f, _ in ratio):
        mine = ratio.get((family, AGENT_OPPONENT))
        for agent in agents:
            theirs = ratio.get((family, agent))
            if not mine or not theirs:
                continue
            every = [set(one) for one in [*mine.values(), *theirs.values()]]
            seeds = sorted(set.intersection(*every))
            if not seeds:  # no episode in common: nothing to compare
                continue
            a, g = _by_seed(mine, seeds), _by_seed(theirs, seeds)
            ia = iqm_interval(a.T)  # one task, the episodes its runs
            ig = iqm_interval(g.T if len(g) == 1 else g)
            p = probability_of_improvement(g, a)
            n_lost = [
                sum(lost[(family, c, s)] for c in by for s in seeds)
                for by in (mine, theirs)
            ]
            lines.append(
                f"| {family} | {agent} | {len(seeds)} | {ia} | {n_lost[0]} | {ig} "
                f"| {n_lost[1]} | {p:.2f} |"
            )
    if not lines:
        return ""
    return (
        f"| family | agent | episodes | `{AGENT_OPPONENT}`: IQM ratio [95 % CI] "
        f"| `{AGENT_OPPONENT}`: lost | agent: IQM ratio [95 % CI] | agent: lost "
        "| P(agent costs less) |\n|---|---|---|---|---|---|---|---|\n"
        + "\n".join(lines)
        + "\n"
    )


def render_gap_table(summary: Sequence[dict[str, Any]]) -> str:
    """The summary against the fixed controller, with the target's verdict.

    Target, per family: ``gap_closed >= TARGET_GAP_CLOSED`` where the gap is at
    least ``TARGET_MIN_GAP`` of the fixed cost (a smaller gap, or none, passes);
    per seed: the cost never above ``TARGET_VS_FIXED`` times the larger of the
    fixed and the oracle's (``worse_than_fixed == 0``). The fixed and oracle rows
    have no verdict.
    """
    head = (
        "| family | controller | mean ratio | gap closed | mean vs fixed "
        "| seeds > 1.01x max(fixed, oracle) | worst vs fixed (seed) | target: family | "
        "target: every seed |\n|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = []
    for s in summary:
        if (
            _partner(s["controller"], "oracle") == s["controller"]
            or _partner(s["controller"], "fixed") == s["controller"]
        ):
            verdict = ("", "")
        else:
            small = s["fixed_gap"] is None or s["fixed_gap"] < TARGET_MIN_GAP
            ok = small or (s["gap_closed"] or 0.0) >= TARGET_GAP_CLOSED
            verdict = (
                "met" if ok else "missed",
                "met" if s["worse_than_fixed"] == 0 else "missed",
            )
        lines.append(
            f"| {s['family']} | {s['controller']} "
            f"| {_fmt(s['mean_ratio'], '.4g')} | {_fmt(s['gap_closed'], '.0%')} "
            f"| {_fmt(s['mean_vs_fixed'], '.4g')} | {s['worse_than_fixed']} "
            f"| {_fmt(s['worst_vs_fixed'], '.4g')} "
            f"({_fmt(s['worst_vs_fixed_seed'], 'd')}) | {verdict[0]} | {verdict[1]} |"
        )
    return head + "\n".join(lines) + "\n"


#: The definitions under the stress tables (scripts/stress.py's --doc sections).
NOTES = """\
Post-change cost: the env's per-step costs (info["cost"]) summed over the steps
whose sample lies at or after the first change, the termination charge included.
Ratio: post-change cost over that of the oracle with the same desired polynomial
(`oracle`; `oracle_tuned` for `*_tuned`), same family and seed. Lost: terminated at
the safety bound; "lost, oracle survives" and "lost, fixed survives" count the lost
episodes whose partner of the same T (`oracle`/`fixed`, or their `_tuned` variants)
was not lost. The default reference steps at every 2.5 s (samples 50 m): "at a step"
puts the first sample of the new plant on a step sample, "between steps" at least 10
samples (0.5 s) from every step. The families in full are in the docstring of
`baselines/benchmark/stress.py`. `oracle_delay<d>`: the oracle that uses each new
plant's design only d samples after the change (`OracleController(delay=d)`): the
oracle's pole placement when it learns of each change d samples late and then knows
the new plant exactly. Settled: the post-change cost without the 20 samples (1 s)
from each change on, over the oracle's. Late oracle: `oracle_delay6`, the reference
of the transient (six samples: what an exact re-identification of six parameters
takes); targets: settled at most 1.2x on every episode, the whole post-change cost
at most 1.2x the late oracle's on 95 % of a family's episodes and at most 2x on
every one. An RL agent's row (`ppo_eha_v0`: models/ppo_eha_v0/) pools its training
seeds: its "seeds" are episodes x training seeds, its lost counts are episodes.
"""

#: The rig section's notes of ``docs/STRESS.md`` (``scripts/stress.py --doc``).
RIG_NOTES = """\
The rig families run on `EHA-Physical-v1` (the nonlinear rig of
`eha_gym.core.hydraulics`, 50 um sensor noise, the 55-95 mm square wave). The
fixed and self-tuning controllers start from the rig's offline identification (the
commissioned rig, seed 0); the oracle uses the reference ARX model of the
parameters in force (`info["theta"]`), so it is the certainty-equivalence design
on the best linear model, not a bound: on a family whose change the linear model
hardly sees, fixed and self-tuning may beat it. Gap closed: `(m_fixed - m) /
(m_fixed - 1)` with `m` the mean ratio to the oracle over the seeds (1: the
oracle's cost; 0: the fixed controller's). Mean vs fixed: the mean over the seeds
of the post-change cost over the fixed controller's; seeds > 1.01x max(fixed,
oracle) counts the seeds above 1.01 times the larger of the two. Target: gap
closed >= 50 % on every family whose gap is at least 2 % of the fixed cost, and
per seed never above 1.01x max(fixed, oracle).
"""


def doc_section(families: Iterable[str]) -> str | None:
    """The docs/STRESS.md section of a run's families: "arx", "rig" (None: mixed)."""
    rig = {f in RIG_FAMILIES for f in families}
    return None if len(rig) != 1 else ("rig" if rig == {True} else "arx")


def _marker(section: str, end: bool = False) -> str:
    return f"<!-- {'END' if end else 'BEGIN'} stress section: {section} -->"


def write_doc_section(path: str, section: str, text: str) -> None:
    """Put ``text`` into the section ``section`` of the page ``path``.

    The section lies between its markers: replaced where the page has them,
    appended where it has not (a new page: the section alone).
    """
    from baselines.cli import atomic_write_text

    begin, end = _marker(section), _marker(section, end=True)
    block = f"{begin}\n{text}{end}\n"
    page = Path(path).read_text() if Path(path).exists() else ""
    if begin in page and end in page:
        i, j = page.index(begin), page.index(end) + len(end) + 1
        page = page[:i] + block + page[j:]
    else:
        page = (page + "\n" if page else "") + block
    atomic_write_text(path, page)
