"""The benchmark library: job plans, tables of summary.md, figures, resume, --help."""

from __future__ import annotations

import json
import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from baselines.benchmark import aggregate, figures, runner
from baselines.benchmark import jobs as bj

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def _row(controller, scenario, seed, cost, kind="episode", **kw):
    row = dict.fromkeys(bj.ROW_FIELDS)
    row.update(kind=kind, controller=controller, scenario=scenario, seed=seed)
    row.update(cost=cost, saturation_fraction=0.0, terminated=False)
    row.update(kw)
    return row


# ------------------------------------------------------------------ job plans
def test_plan_jobs_counts_and_trajectories():
    scen = ["paper", "random", "physical_v1"]
    ctrls = ["fixed", "oracle_mpc", "oracle_mpc_preview"]
    jobs = bj.plan_jobs(scen, ctrls, seeds=2)
    # Bounds: 2 linear scenarios x 2 seeds; episodes: fixed everywhere (3 x 2), the
    # two MPCs on the linear scenarios only (2 x 2 x 2).
    assert sum(j.kind == "optimum" for j in jobs) == 4
    assert sum(j.kind == "episode" for j in jobs) == 6 + 8
    assert not any(j.scenario == "physical_v1" and "mpc" in j.controller for j in jobs)
    kept = sorted(j.controller for j in jobs if j.keep_trajectory)
    assert kept == sorted(ctrls)
    assert all((j.scenario, j.seed) == ("paper", 0) for j in jobs if j.keep_trajectory)
    assert len({j.key for j in jobs}) == len(jobs)


def test_resolve_names_with_clear_errors():
    assert bj.resolve_scenarios(["paper"], faults=True)[1:] == list(bj.FAULT_SCENARIOS)
    with pytest.raises(ValueError, match="unknown scenario 'mars'; expected one of"):
        bj.resolve_scenarios(["paper", "mars"])
    agents = {"ppo_x": "models/ppo_x/best_model.zip"}
    assert bj.resolve_controllers(None, agents)[-1] == "ppo_x"
    with pytest.raises(ValueError, match="unknown controller 'pid'; expected one of"):
        bj.resolve_controllers(["pid"], agents)
    assert bj.agent_name("runs/a/best_model.zip") == "a"
    assert bj.agent_name("runs/b.zip") == "b"
    assert bj.agent_name("models/ppo_x/seed12/best_model.zip") == "ppo_x_seed12"
    assert bj.agent_group("ppo_x_seed12") == "ppo_x"
    assert bj.agent_train_seed("ppo_x_seed12") == 12
    assert bj.agent_train_seed("oracle") is None


def test_discover_agents_reads_seed_folders_in_seed_order(tmp_path):
    for k in (10, 2, 0):
        (tmp_path / "ppo_a" / f"seed{k}").mkdir(parents=True)
        (tmp_path / "ppo_a" / f"seed{k}" / "best_model.zip").write_bytes(b"")
    (tmp_path / "single").mkdir()
    (tmp_path / "single" / "best_model.zip").write_bytes(b"")
    found = bj.discover_agents(tmp_path)
    assert list(found) == ["ppo_a_seed0", "ppo_a_seed2", "ppo_a_seed10", "single"]
    assert found["ppo_a_seed2"].endswith("ppo_a/seed2/best_model.zip")


def test_plan_jobs_runs_agents_on_their_own_number_of_episodes():
    agents = {f"ppo_a_seed{k}": f"m/ppo_a/seed{k}/best_model.zip" for k in range(3)}
    ctrls = ["fixed", *agents]
    jobs = bj.plan_jobs(["paper"], ctrls, seeds=4, agents=agents, agent_seeds=2)
    episodes = [j for j in jobs if j.kind == "episode"]
    assert sum(j.controller == "fixed" for j in episodes) == 4
    for name in agents:
        assert sorted(j.seed for j in episodes if j.controller == name) == [0, 1]
    # One tracking trace per agent group: its first training seed's.
    kept = sorted(j.controller for j in jobs if j.keep_trajectory)
    assert kept == ["fixed", "ppo_a_seed0"]
    with pytest.raises(ValueError, match="agent_seeds must be >= 1, got 0"):
        bj.plan_jobs(["paper"], ctrls, seeds=4, agents=agents, agent_seeds=0)


def test_agents_run_only_on_scenarios_with_their_observations(tmp_path):
    # An agent trained with the parameters observed (metadata env_kwargs) runs on
    # random_parameters only; one without (or without metadata) everywhere else.
    def agent(name, env_kwargs):
        folder = tmp_path / name / "seed0"
        folder.mkdir(parents=True)
        (folder / "best_model.zip").write_bytes(b"")
        if env_kwargs is not None:
            meta = {"env_id": "EHA-Random-v0", "env_kwargs": env_kwargs}
            (folder / "metadata.json").write_text(json.dumps(meta))
        return str(folder / "best_model.zip")

    agents = {
        "told_seed0": agent("told", {"notification": "parameters"}),
        "blind_seed0": agent("blind", {}),
        "bare_seed0": agent("bare", None),
    }
    assert [bj.agent_notification(p) for p in agents.values()] == [
        "parameters", "none", "none"
    ]  # fmt: skip
    scenarios = ["random", "random_parameters"]
    jobs = bj.plan_jobs(scenarios, ["fixed", *agents], seeds=1, agents=agents)
    ran = {(j.controller, j.scenario) for j in jobs if j.kind == "episode"}
    assert ran == {
        ("fixed", "random"), ("fixed", "random_parameters"),
        ("told_seed0", "random_parameters"),
        ("blind_seed0", "random"), ("bare_seed0", "random"),
    }  # fmt: skip
    # The two scenarios are the same episodes; only the observation differs.
    import gymnasium as gym

    a, b = bj.make_env("random"), bj.make_env("random_parameters")
    oa, _ = a.reset(seed=3)
    ob, info = b.reset(seed=3)
    n = oa.shape[0]
    assert np.array_equal(oa, ob[:n]) and ob.shape == (n + 6,)
    # a_1..a_3 as they are, b_1..b_3 / 0.01 (the parameters in force at reset)
    expect = np.asarray(info["theta"], dtype=np.float64) * [1, 1, 1, 100, 100, 100]
    assert np.allclose(ob[n:], expect.astype(ob.dtype), rtol=1e-6)
    assert isinstance(b.observation_space, gym.spaces.Box)


def test_agent_groups_aggregate_over_training_seeds_by_hand():
    # Two training seeds x three episodes of one agent, and the self-tuning
    # controller on the same episodes.
    costs = {0: [10.0, 20.0, 30.0], 1: [40.0, 5.0, 60.0]}
    rows = [
        _row(f"ppo_a_seed{k}", "paper", e, c)
        for k, cs in costs.items()
        for e, c in enumerate(cs)
    ]
    rows += [_row("self_tuning", "paper", e, 25.0) for e in range(3)]
    rows.append(_row("ppo_a_seed1", "paper", 3, 1.0))  # an episode seed 0 lacks
    m, seeds = aggregate.score_matrix(rows, "paper", "ppo_a")
    assert seeds == [0, 1, 2] and m == [costs[0], costs[1]]
    assert len(aggregate.episodes(rows, "paper", "ppo_a")) == 7
    text = aggregate.rl_tables(rows, ["paper"], ["self_tuning", "ppo_a"])
    # IQM of the six costs: sorted 5 10 20 30 40 60, middle half 10 20 30 40 -> 25.
    assert "| ppo_a | 2 | 25 [" in text
    # P(agent < 25): pairs per episode: (10, 40) -> 1/2, (20, 5) -> 1, (30, 60) -> 0.
    assert text.rstrip().endswith("| ppo_a | 2 | 0.50 |")
    assert aggregate.rl_tables(rows[-4:-1], ["paper"], ["self_tuning"]) == ""


def test_design_model_comes_from_the_scenario_argument_not_the_env():
    env = bj.make_env("physical_v1")
    assert not hasattr(env.unwrapped, "_benchmark_scenario")
    offline = bj.offline_model("physical_v1")
    ctrl = bj.make_controller("fixed", env, scenario="physical_v1")
    np.testing.assert_array_equal(ctrl.model.A, offline.A)
    np.testing.assert_array_equal(ctrl.model.B, offline.B)
    from baselines.control.policy import env_model
    from eha_gym.core.models import paper_models

    H = paper_models()[0]
    # No scenario: the env's own model (its offline identification on a physical
    # rig), no longer silently the paper's H.
    default = bj.make_controller("self_tuning", env)
    np.testing.assert_array_equal(default.model.A, env_model(env).A)
    assert not np.allclose(default.model.A, H.A)
    assert not np.allclose(offline.A, H.A)  # the test can tell the two apart


# ------------------------------------------------------------------ tables
def test_format_mean_std_round_off_and_real_spread():
    # 5 identical costs give numpy a std of 1 ulp (measured: 1.39e-17 for 0.121).
    costs = np.full(5, 0.120970864602501)
    assert costs.std() > 0
    assert aggregate.format_mean_std(costs.mean(), costs.std()) == "0.121 ± 0"
    # A real spread of 2.6e-9 of the mean is shown.
    assert aggregate.format_mean_std(1.0, 2.6e-9) == "1 ± 2.6e-09"
    assert aggregate.format_mean_std(5884.0, 0.0) == "5.884e+03 ± 0"


def test_cost_table_by_hand():
    rows = [
        _row("a", "s", 0, 1.0),
        _row("a", "s", 1, 2.0),
        _row("a", "s", 2, 6.0, terminated=True),
        _row("b", "s", 0, 4.0),
        _row("clairvoyant", "s", 0, 0.5, kind="optimum"),
        _row("clairvoyant", "s", 1, 1.5, kind="optimum"),
    ]
    text = aggregate.cost_table(rows, ["s"], ["a", "b"])
    lines = text.splitlines()
    # mean 3, std sqrt(((1-3)^2 + (2-3)^2 + (6-3)^2) / 3) = sqrt(14/3) = 2.16
    assert lines[2] == "| a | 3 ± 2.2 (1 lost) |"
    assert lines[3] == "| b | 4 ± 0 |"
    assert lines[4] == "| *clairvoyant optimum* | 1 |"


def test_metrics_table_words_losses_as_the_cost_table_and_drops_zero_columns():
    rows = [
        _row("a", "s", 0, 1.0, rmse_before=0.002, u_rms=0.5, terminated=True),
        _row("a", "s", 1, 1.0, rmse_before=0.004, u_rms=0.5),
        _row("b", "s", 0, 1.0, rmse_before=0.001, u_rms=1.0),
    ]
    table, dropped = aggregate.metrics_table(rows, ["s"], ["a", "b"])
    assert "sat. [%]" in dropped and "sat. [%]" not in table
    head, _, a, b = table.splitlines()
    assert "RMSE before [mm]" in head and "u rms [V]" in head
    # rmse_before of a: mean 3 mm, std 1 mm; u_rms identical -> ± 0.
    assert "| 3 ± 1 |" in a and "| 0.5 ± 0 |" in a
    assert a.endswith("| 2 (1 lost) |") and b.endswith("| 1 |")
    assert "(1 lost)" in aggregate.cost_table(rows, ["s"], ["a"])
    # A column with any non-zero value stays.
    rows[2]["saturation_fraction"] = 0.01
    table, dropped = aggregate.metrics_table(rows, ["s"], ["a", "b"])
    assert "sat. [%]" not in dropped and "1 ± 0" in table.splitlines()[-1]


def test_summary_names_dropped_columns_and_has_no_round_off_stds():
    rows = [_row("a", "s", k, 0.8716 + 0.0 * k, u_rms=0.8716) for k in range(5)]
    rows.append(_row("clairvoyant", "s", 0, 0.1, kind="optimum"))
    aggregate.attach_ratios(rows)
    assert rows[0]["cost_ratio"] == pytest.approx(8.716)
    prov = {"command": "x", "commit": "c", "machine": "m", "wall_time_s": 1.0}
    md = aggregate.summary_markdown(rows, ["s"], ["a"], prov)
    assert "Left out (0 in every row): sat. [%]." in md
    assert not re.search(r"± \d(\.\d+)?e-1\d", md), md


# ------------------------------------------------------------------ resume
class _FakeRuns:
    """Stands in for run_jobs: a row per job, and counts what it is asked to run."""

    def __init__(self):
        self.asked: list[tuple] = []

    def __call__(self, todo, **kwargs):
        for job in todo:
            self.asked.append(job.key)
            row = dict.fromkeys(bj.ROW_FIELDS)
            row.update(kind=job.kind, controller=job.controller, cost=float(job.seed))
            row.update(scenario=job.scenario, seed=job.seed)
            traj = {"time": [0.0]} if job.keep_trajectory else None
            yield job, bj.JobResult(row, traj)


def test_run_benchmark_appends_and_resumes_only_missing_rows(tmp_path, monkeypatch):
    fake = _FakeRuns()
    monkeypatch.setattr(runner, "run_jobs", fake)
    jobs = bj.plan_jobs(["paper"], ["fixed", "oracle"], seeds=2)
    log = tmp_path / "results.jsonl"
    first = runner.run_benchmark(jobs, log, show_progress=False)
    assert [runner.row_key(r) for r in first.rows] == [j.key for j in jobs]
    assert set(first.trajectories) == {"fixed", "oracle"}
    # A crash: the last row lost, a half-written line left.
    lines = log.read_text().splitlines()
    log.write_text("\n".join(lines[:-1]) + "\n" + lines[-1][:15])
    fake.asked.clear()
    seen = []
    again = runner.run_benchmark(
        jobs,
        log,
        resume=True,
        trajectories=False,
        show_progress=False,
        announce=lambda n, done: seen.append((n, done)),
    )
    assert fake.asked == [jobs[-1].key] and seen == [(len(jobs), len(jobs) - 1)]
    assert again.rows == first.rows and again.n_resumed == len(jobs) - 1
    assert [json.loads(x) for x in log.read_text().splitlines()] == first.rows
    # With figures, the resumed episodes that feed them run again for their arrays
    # only: their rows stay the logged ones.
    fake.asked.clear()
    third = runner.run_benchmark(jobs, log, resume=True, show_progress=False)
    assert sorted(fake.asked) == sorted(j.key for j in jobs if j.keep_trajectory)
    assert third.rows == first.rows and set(third.trajectories) == {"fixed", "oracle"}
    assert len(log.read_text().splitlines()) == len(jobs)


# ------------------------------------------------------------------ figures
@pytest.fixture(scope="module")
def paper_trajectories():
    ctrls = ["fixed", "self_tuning", "oracle_mpc_preview"]
    out = {}
    for c in ctrls:
        res = bj.run_job(bj.Job("episode", c, "paper", 0, keep_trajectory=True))
        out[c] = res.trajectory
    out["ppo_fake"] = out["fixed"]  # an agent family, drawn from fixed's arrays
    return out


def _legend_texts(fig):
    return [
        t.get_text()
        for ax in fig.axes
        if ax.get_legend()
        for t in ax.get_legend().get_texts()
    ] + [t.get_text() for lg in fig.legends for t in lg.get_texts()]


def test_tracking_draws_every_family_in_its_own_row(paper_trajectories):
    plt = pytest.importorskip("matplotlib.pyplot")
    ctrls = list(paper_trajectories)
    fig = figures.tracking_figure(paper_trajectories, ctrls)
    titles = [ax.get_title(loc="left") for ax in fig.axes if ax.get_title(loc="left")]
    assert titles == ["pole placement, paper's T", "oracle MPC", "PPO agents"]
    labels = _legend_texts(fig)
    assert set(ctrls) <= set(labels) and labels.count("reference") == 3
    # Legends sit outside the axes (right of the valve panels): nothing covered.
    for ax in fig.axes:
        if ax.get_legend():
            assert ax.get_legend().get_bbox_to_anchor().x0 >= ax.get_position().x1
    plt.close(fig)


def test_estimates_figure_names_the_change_and_the_time_axis(paper_trajectories):
    plt = pytest.importorskip("matplotlib.pyplot")
    fig = figures.estimates_figure(paper_trajectories)
    assert "plant change H -> H' (25 s)" in _legend_texts(fig)
    bottom = [ax.get_xlabel() for ax in fig.axes if ax.get_xlabel()]
    assert bottom == ["time [s]", "time [s]"]
    assert {ax.get_ylabel() for ax in fig.axes} >= {"a1 [-]", "b3 [m/V]"}
    plt.close(fig)
    assert figures.estimates_figure({"x": {"theta_hat": None}}) is None


def test_cost_ratio_figure_ranks_and_names_the_missing_scenario():
    plt = pytest.importorskip("matplotlib.pyplot")
    rows = []
    for seed in range(2):
        rows.append(_row("clairvoyant", "paper", seed, 1.0, kind="optimum"))
        rows += [
            _row("fixed", "paper", seed, 5000.0 + seed),
            _row("self_tuning", "paper", seed, 3000.0),
            _row("fixed", "physical_v1", seed, 7.0),
        ]
    aggregate.attach_ratios(rows)
    fig = figures.cost_ratio_figure(
        rows, ["paper", "physical_v1"], ["fixed", "self_tuning"]
    )
    panels = [ax for ax in fig.axes if ax.get_visible()]
    assert [ax.get_title() for ax in panels] == ["paper"]
    assert panels[0].get_xscale() == "log"
    ticks = [t.get_text() for t in panels[0].get_yticklabels()]
    assert ticks == ["self_tuning", "fixed"]  # ranked: lower ratio on top
    texts = " ".join(t.get_text() for t in fig.texts)
    assert "Not shown: physical_v1 (nonlinear plant: no clairvoyant bound" in texts
    values = {t.get_text() for t in panels[0].texts}
    assert values == {"3e+03", "5e+03"}  # means 3000 and 5000.5 at .3g
    plt.close(fig)


def test_profile_figure_draws_the_share_of_episodes_below_tau():
    plt = pytest.importorskip("matplotlib.pyplot")
    rows = []
    for seed in range(4):
        rows.append(_row("clairvoyant", "paper", seed, 1.0, kind="optimum"))
        rows.append(_row("self_tuning", "paper", seed, 10.0 + seed))  # 10 11 12 13
        for k in range(2):  # an agent of two training seeds: 20-23 and 30-33
            rows.append(_row(f"ppo_a_seed{k}", "paper", seed, 20.0 + 10 * k + seed))
    aggregate.attach_ratios(rows)
    # No agent group among the controllers: no figure.
    assert figures.profile_figure(rows, ["paper"], ["self_tuning"]) is None
    fig = figures.profile_figure(
        rows, ["paper", "physical_v1"], ["self_tuning", "ppo_a"]
    )
    (ax,) = [a for a in fig.axes if a.get_visible()]
    assert ax.get_title() == "paper" and ax.get_xscale() == "log"
    lines = {line.get_label(): line for line in ax.get_lines()}
    assert set(lines) == {"self_tuning", "ppo_a"}
    tau, frac = lines["ppo_a"].get_data()
    # By hand: 8 agent episodes 20-23, 30-33; at tau = 25 half are below.
    j = int(np.searchsorted(tau, 25.0))
    assert frac[j] == 0.5 and frac[-1] == 1.0 and frac[0] == 0.0
    tau_s, frac_s = lines["self_tuning"].get_data()
    assert frac_s[int(np.searchsorted(tau_s, 11.5))] == 0.5
    plt.close(fig)
    # An agent that runs on the second scenario only is in the legend too.
    for seed in range(2):
        rows.append(_row("clairvoyant", "random", seed, 1.0, kind="optimum"))
        rows.append(_row("ppo_b_seed0", "random", seed, 5.0))
    aggregate.attach_ratios(rows)
    fig = figures.profile_figure(rows, ["paper", "random"], ["ppo_a", "ppo_b"])
    legend = next(a.get_legend() for a in fig.axes if a.get_legend())
    assert [t.get_text() for t in legend.get_texts()] == ["ppo_a", "ppo_b"]
    plt.close(fig)


def test_figures_without_matplotlib_name_the_plot_extra(monkeypatch, tmp_path):
    from gymnasium.error import DependencyNotInstalled

    for name in list(sys.modules):
        if name == "matplotlib" or name.startswith("matplotlib."):
            monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(DependencyNotInstalled, match=r"eha-gym\[plot\]"):
        figures.make_figures(tmp_path, {}, [], ["paper"], ["fixed"])


# ------------------------------------------------------------------ --help
def test_help_tells_the_truth_and_documents_every_option(capsys):
    from scripts import benchmark

    with pytest.raises(SystemExit):
        benchmark.parse_args(["--help"])
    text = capsys.readouterr().out
    flat = " ".join(text.split())
    for box in "│╭╮╰╯─":
        flat = flat.replace(box, " ")
    flat = " ".join(flat.split())
    n = len(benchmark.DEFAULT_SCENARIOS)
    assert n == 6 and f"all {n} by default" in flat
    for s in benchmark.DEFAULT_SCENARIOS:
        assert s in flat
    assert f"{len(bj.FAULT_SCENARIOS)} fault scenarios" in flat
    for c in bj.SCRIPTED_CONTROLLERS:
        assert c in flat
    assert bj.MPC_PREVIEW == 10
    assert (
        "oracle_mpc (knows the plant, 10-step horizon, sees no reference preview"
        in flat
    )
    assert "oracle_mpc_preview (the same MPC, seeing r(k+1..k+10))" in flat
    # Every option is there with its help text: the field's docstring (read here
    # from the source), as tyro prints it after the flag.
    import ast
    import inspect

    body = ast.parse(inspect.getsource(benchmark.Args)).body[0].body
    docs = {
        a.target.id: " ".join(b.value.value.split())
        for a, b in zip(body, body[1:], strict=False)
        if isinstance(a, ast.AnnAssign) and isinstance(b, ast.Expr)
    }
    import dataclasses

    for f in dataclasses.fields(benchmark.Args):
        flag = "--" + ("no-" if f.default is True else "") + f.name.replace("_", "-")
        assert f.name in docs, f"{f.name} has no help text"
        words = " ".join(docs[f.name].split()[:4])
        assert re.search(re.escape(flag) + r"\b.*?" + re.escape(words), flat), flag


def test_bad_workers_is_refused(capsys):
    from scripts import benchmark

    with pytest.raises(SystemExit):
        benchmark.parse_args(["--workers", "0"])
    assert "--workers must be >= 1, got 0" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        benchmark.parse_args(["--address", "auto"])  # the default backend: process
    assert "'auto' is only used by the ray backend" in capsys.readouterr().err


@pytest.mark.parametrize("names", [["nope"], ["paper", "mars"]])
def test_unknown_scenarios_are_named_with_the_known_ones(names, capsys):
    from scripts import benchmark

    args = benchmark.parse_args(["--scenarios", *names, "--controllers", "fixed"])
    with pytest.raises(SystemExit) as e:
        benchmark.build_jobs(args)
    msg = str(e.value)
    assert f"unknown scenario {names[-1]!r}" in msg
    assert "expected one of" in msg and "'paper'" in msg and "'random'" in msg


def test_deterministic_rows_have_zero_std_in_the_reference_run():
    # Independent check on the rows of a real run (docs/benchmark): a scenario whose
    # seeds give identical episodes prints "± 0" in every cell of both tables.
    import csv

    path = ROOT / "docs" / "benchmark" / "results.csv"
    rows = [
        {k: (None if v == "" else v) for k, v in r.items()}
        for r in csv.DictReader(path.open())
    ]
    for r in rows:
        r["seed"] = int(r["seed"])
        for k in ("cost", "u_rms", "rmse_before", "saturation_fraction", "cost_ratio"):
            r[k] = None if r.get(k) is None else float(r[k])
        r["terminated"] = r.get("terminated") == "True"
    paper = [r for r in rows if r["scenario"] == "paper"]
    costs = [r["cost"] for r in paper if r["controller"] == "oracle_mpc_preview"]
    assert len(set(costs)) == 1 and not math.isnan(costs[0])
    text = aggregate.cost_table(paper, ["paper"], ["oracle_mpc_preview"])
    assert "| oracle_mpc_preview | 0.121 ± 0 |" in text
