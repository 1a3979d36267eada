"""Context sets (CARL's protocol): how agents generalise to changes never seen.

A context set is ``EHA-Random-v0``'s change law with its own sampler ranges and reset
seeds (:data:`CONTEXT_SETS`; ``docs/CONTEXTS.md`` has the table and the method). Each
set is a family of the stress suite, whose jobs, batches and rows run it;
:func:`render_sections` scores the rows as the benchmark does (``score_matrix``, IQM
intervals, P(improvement)).
"""

from __future__ import annotations

import gzip
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from baselines.benchmark import stress
from baselines.benchmark.aggregate import score_matrix
from baselines.benchmark.jobs import agent_group, discover_agents
from baselines.common.intervals import iqm_interval, probability_of_improvement
from baselines.rl.hyperparameters import TRAIN_SEED_OFFSET
from eha_gym.core.models import RandomChangeSampler

__all__ = [
    "AGENT_ENV",
    "CONTEXT_SETS",
    "DEFAULT_CONTROLLERS",
    "EVALUATED_SETS",
    "ContextSet",
    "agent_groups",
    "read_rows",
    "render_sections",
    "run_context_batch",
    "write_rows",
]

#: The env the agents were trained on and every context set plays.
AGENT_ENV = "EHA-Random-v0"


@dataclass(frozen=True)
class ContextSet:
    """A set of contexts: EHA-Random-v0's change law with its own ranges and seeds.

    ``axis`` is the range an extrapolation set moves off the training range (None
    for the others); episode ``i`` of the set is ``reset(seed=seeds[i])``.
    """

    kind: str
    axis: str | None
    sampler: RandomChangeSampler
    seeds: range
    description: str


def _set(block: int, what: str, axis: str, bounds: tuple[float, float]) -> ContextSet:
    """An extrapolation set: ``axis`` in ``bounds``, seeds 20000 + 1000 block on."""
    ranges: dict[str, Any] = {f"{axis}_range": bounds}
    sampler = RandomChangeSampler(**ranges)
    seeds = range(20_000 + 1_000 * block, 21_000 + 1_000 * block)
    return ContextSet("extrapolation", axis, sampler, seeds, what)


#: The sets, by name: ``train`` (the agents' training envs' first resets), then sets
#: on seeds no agent was trained, selected or tested on: ``interpolation`` (the
#: training ranges) and one extrapolation set per side of each axis (that axis out
#: of the training range, the other two in it).
CONTEXT_SETS: dict[str, ContextSet] = {
    "train": ContextSet(
        "train", None, RandomChangeSampler(),
        range(TRAIN_SEED_OFFSET, TRAIN_SEED_OFFSET + 10_000),
        "the training contexts (the agents' training envs' first resets)",
    ),
    "interpolation": ContextSet(
        "interpolation", None, RandomChangeSampler(), range(20_000, 21_000),
        "the training ranges, unseen episodes",
    ),
    "alpha_low": _set(1, "the A change opposite to the paper's, beyond the "
                      "training's", "alpha", (-2.0, -1.0)),
    "alpha_high": _set(2, "a larger A change in the paper's direction", "alpha",
                       (1.5, 2.5)),
    "gain_low": _set(3, "a larger loss of flow gain", "gain", (0.25, 0.4)),
    "gain_high": _set(4, "a larger rise of flow gain", "gain", (1.6, 2.0)),
    # The change time is rounded to the 0.05 s sample: no draw on 10 s or 40 s.
    "early": _set(5, "the change before 10 s", "change_time", (3.0, 9.95)),
    "late": _set(6, "the change after 40 s", "change_time", (40.05, 47.0)),
}  # fmt: skip

#: The sets of the default run: every set but ``train``.
EVALUATED_SETS: tuple[str, ...] = tuple(n for n in CONTEXT_SETS if n != "train")

#: The scripted controllers of the default run (names of the stress suite's).
DEFAULT_CONTROLLERS = tuple(
    "self_tuning self_tuning_paper fixed oracle oracle_mpc".split()
)


def _family(c: ContextSet) -> stress.Family:
    return stress.Family(c.description, lambda rng: (c.sampler, 0.0), AGENT_ENV)


# The sets as stress families: EHA-Random-v0 drawing from the set's sampler.
stress.FAMILIES.update({n: _family(c) for n, c in CONTEXT_SETS.items()})


def agent_groups(models_dir: str | Path = "models") -> list[str]:
    """The groups of ``models_dir`` trained on EHA-Random-v0, parameters untold."""
    out = []
    for name, path in discover_agents(models_dir).items():
        meta = Path(path).with_name("metadata.json")
        env = json.loads(meta.read_text()).get("env_id") if meta.is_file() else None
        if env == AGENT_ENV and stress.agent_fits(path, "interpolation"):
            out.append(agent_group(name))
    return list(dict.fromkeys(out))


def run_context_batch(batch: tuple[stress.StressJob, ...]) -> Any:
    """``stress.run_stress_batch`` in a worker that has the sets; one torch thread."""
    if batch[0].agent is not None:
        import torch

        torch.set_num_threads(1)
    return stress.run_stress_batch(batch)


#: The row keys kept on disk (``docs/contexts/results.jsonl.gz``).
ROW_KEYS = ("family", "controller", "seed", "post_change_cost", "lost")


def write_rows(path: str | Path, rows: Sequence[dict[str, Any]]) -> None:
    """The rows' :data:`ROW_KEYS` as gzipped JSON lines (reproducible bytes)."""
    text = "".join(json.dumps({k: r[k] for k in ROW_KEYS}) + "\n" for r in rows)
    Path(path).write_bytes(gzip.compress(text.encode(), mtime=0))


def read_rows(path: str | Path) -> list[dict[str, Any]]:
    """The rows :func:`write_rows` wrote."""
    text = gzip.decompress(Path(path).read_bytes()).decode()
    return [json.loads(line) for line in text.splitlines()]


# ------------------------------------------------------------------ the page
def _iqm(rows: list[dict[str, Any]], s: str, g: str, key: str) -> Any:
    """IQM [95 % CI] of ``key``; a scripted controller's episodes are its runs."""
    m, _ = score_matrix(rows, s, g, key)
    return (
        iqm_interval(np.asarray(m).T if g in stress.CONTROLLERS else m) if m else None
    )


def _poi(rows: list[dict[str, Any]], s: str, x: str, y: str) -> float:
    """P(x's post-change cost < y's on the same episode), runs x runs."""
    (mx, cx), (my, cy) = (score_matrix(rows, s, c, "post_change_cost") for c in (x, y))
    both = sorted(set(cx) & set(cy))
    pick = lambda m, c: np.asarray(m)[:, [c.index(e) for e in both]]  # noqa: E731
    return probability_of_improvement(pick(mx, cx), pick(my, cy))


def _ci(v: Any) -> str:
    return "-" if v is None else str(v)


def _value(v: Any) -> str:
    return "-" if v is None else f"{v.value:.4g}"


def _tables(rows: Sequence[dict[str, Any]]) -> str:
    """The result tables and verdict lines of the page."""
    oracle = {
        (r["family"], r["seed"]): r["post_change_cost"]
        for r in rows
        if r["controller"] == "oracle"
    }
    by: dict[tuple[str, str], list[dict[str, Any]]] = {}  # (set, group) -> rows
    for r in rows:
        cost, ref = r["post_change_cost"], oracle.get((r["family"], r["seed"]))
        ratio = cost / ref if cost is not None and ref else None
        row = {**r, "kind": "episode", "scenario": r["family"], "ratio": ratio}
        by.setdefault((r["family"], agent_group(r["controller"])), []).append(row)
    sets = [s for s in CONTEXT_SETS if any(k[0] == s for k in by)]
    groups = list(dict.fromkeys(g for _, g in by))
    cells: dict[tuple[str, str], tuple[int, int, Any, Any]] = {}  # n, lost, cost, ratio
    for k in ((s, g) for s in sets for g in groups if (s, g) in by):
        v = by[k]
        cost, ratio = (_iqm(v, *k, key) for key in ("post_change_cost", "ratio"))
        cells[k] = (len(v), sum(bool(r["lost"]) for r in v), cost, ratio)
    out = [
        "## Post-change cost per set\n",
        "| set | controller | episodes | lost | post-change cost, IQM [95 % CI] "
        "| / oracle, IQM [95 % CI] |",
        "|---|---|---|---|---|---|",
    ]
    out += [
        f"| `{s}` | `{g}` | {n} | {lost} | {_ci(c)} | {_ci(q)} |"
        for (s, g), (n, lost, c, q) in cells.items()
    ]
    wins: dict[str, list[str]] = {"adaptation": [], "learning": []}
    lines = []
    for s in sets:
        st = [g for g in groups if g.startswith("self_tuning") and (s, g) in cells]
        ag = [g for g in groups if g not in stress.CONTROLLERS and (s, g) in cells]
        if not st or not ag:
            continue
        a, b = (min(x, key=lambda g: cells[(s, g)][2].value) for x in (st, ag))
        (na, la, ia, _), (nb, lb, ib, _) = cells[(s, a)], cells[(s, b)]
        win = "adaptation" if ia.value <= ib.value else "learning"
        wins[win].append(f"`{s}`")
        p = _poi(by[(s, a)] + by[(s, b)], s, a, b)
        lines.append(
            f"- **{s}**: {win} wins: best self-tuning `{a}` {ia}, best agent `{b}` "
            f"{ib} ({ib.value / ia.value:.3g}x the self-tuning's IQM); `{a}` costs "
            f"less than `{b}` on the same episode with probability {p:.2f}; lost: "
            f"`{a}` {la} of {na} episodes, `{b}` {lb} of {nb} episodes."
        )
    out += ["", "## Adaptation against learning, per set\n"]
    if lines:
        ad, le = wins["adaptation"], wins["learning"]
        names = lambda v: f" ({', '.join(v)})" if v else ""  # noqa: E731
        out.append(
            f"Adaptation wins {len(ad)} of the {len(lines)} sets{names(ad)}, "
            f"learning {len(le)}{names(le)}.\n"
        )
    out += lines
    extra = [s for s in sets if CONTEXT_SETS[s].axis]
    if "interpolation" in sets and extra:
        out += [
            "",
            "## Generalisation gap: IQM ratio to the oracle, interpolation against "
            "extrapolation\n",
            "Per extrapolation set, the IQM ratio alone (its interval is in the "
            "first table).\n",
            "| controller | interpolation | extrapolation (pooled) | gap | "
            + " | ".join(f"`{s}`" for s in extra)
            + " |",
            "|---|---|---|---|" + "---|" * len(extra),
        ]
        said: dict[str, list[str]] = {"agents": [], "self-tuning controllers": []}
        for g in (g for g in groups if g != "oracle"):
            ratio = {s: cells[(s, g)][3] for s in sets if (s, g) in cells}
            pooled = [{**r, "scenario": "-"} for s in extra for r in by.get((s, g), [])]
            i, e = ratio.get("interpolation"), _iqm(pooled, "-", g, "ratio")
            gap = "-" if i is None or e is None else f"{e.value / i.value:.3g}x"
            per = " | ".join(_value(ratio.get(s)) for s in extra)
            out.append(f"| `{g}` | {_ci(i)} | {_ci(e)} | {gap} | {per} |")
            if g not in stress.CONTROLLERS or g.startswith("self_tuning"):
                kind = (
                    "self-tuning controllers" if g in stress.CONTROLLERS else "agents"
                )
                said[kind].append(f"`{g}` {_value(i)} -> {_value(e)} ({gap})")
        parts = [
            f"the {k}' {', '.join(v)}" if v else f"no {k}" for k, v in said.items()
        ]
        out += [
            "",
            "Gap, IQM ratio to the oracle on interpolation -> extrapolation "
            f"(pooled): {'; '.join(parts)}.\n",
        ]
    return "\n".join(out) + "\n"


def render_sections(
    rows: Sequence[dict[str, Any]], run: dict[str, Any]
) -> dict[str, str]:
    """The generated sections of ``docs/CONTEXTS.md``, by name: the sets, the results.

    ``rows``: :data:`ROW_KEYS` (none failed); ``run``: the run's record (``run.json``).
    """
    have = {r["family"] for r in rows}
    groups = {agent_group(r["controller"]) for r in rows}
    table = [
        "| set | kind | alpha | gain kappa | change time [s] | seeds | what |",
        "|---|---|---|---|---|---|---|",
    ]
    for n in (s for s in CONTEXT_SETS if s == "train" or s in have):
        c = CONTEXT_SETS[n]
        r = [
            "{:g} - {:g}".format(*getattr(c.sampler, f"{k}_range"))
            for k in ("alpha", "gain", "change_time")
        ]
        seeds = f"{c.seeds.start}-{c.seeds.stop - 1}"
        table.append(
            f"| `{n}` | {c.kind} | {' | '.join(r)} | {seeds} | {c.description} |"
        )
    vers = ", ".join(f"{k} {v}" for k, v in run["versions"].items() if v)
    results = (
        f"Command: `{run['command']}`  \nThe first {run['seeds']} seeds of every "
        f"evaluated set, {len(groups)} controllers and agent groups, {len(rows)} "
        "episodes (every training seed of an agent plays every episode), "
        f"{len(rows) - run.get('resumed_rows', 0)} of them run by this command in CPU "
        f"time {run['cpu_s'] / 60:.1f} min (the run's processes summed; "
        f"{run['wall_s'] / 60:.1f} min wall with {run['workers']} {run['backend']} "
        f"workers on {run['machine']}).  \n{run['created']}.  \nVersions: {vers}.\n\n"
    )
    return {
        "contexts_sets": "\n".join(table) + "\n",
        "contexts_results": results + _tables(rows),
    }
