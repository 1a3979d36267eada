"""The README's headline table: one task per deterministic scenario, marks, markers."""

import pytest
from scipy.stats import trim_mean

from baselines.benchmark import aggregate


def _row(controller, scenario, seed, cost, terminated=False):
    return {"kind": "episode", "controller": controller, "scenario": scenario,
            "seed": seed, "cost": cost, "terminated": terminated, "error": None}  # fmt: skip


def _rows():
    rows = []
    for seed in range(4):
        # paper: every seed the same episode; random: a different one each seed.
        rows.append(_row("fixed", "paper", seed, 700.0))
        rows.append(_row("self_tuning", "paper", seed, 600.0))
        rows.append(_row("fixed", "random", seed, 100.0 * (seed + 1), seed == 3))
        rows.append(_row("self_tuning", "random", seed, 50.0 + seed))
        for run in range(3):
            agent = f"ppo_x_seed{run}"
            rows.append(_row(agent, "paper", seed, 400.0 + 10 * run))
            rows.append(_row(agent, "random", seed, 300.0 + 10 * run + seed))
    return rows


def test_a_deterministic_scenario_is_one_task():
    rows = _rows()
    assert aggregate.one_task(rows, "paper") and not aggregate.one_task(rows, "random")
    m, seeds = aggregate.task_matrix(rows, "paper", "ppo_x")
    assert m == [[400.0], [410.0], [420.0]] and seeds == [0]
    m, seeds = aggregate.task_matrix(rows, "random", "ppo_x")
    assert len(m) == 3 and seeds == [0, 1, 2, 3]


def test_headline_cells_marks_and_verdict():
    text = aggregate.headline_markdown(_rows())
    lines = text.splitlines()
    assert lines[0] == "| controller | paper | random |"
    # The agent's paper cell: the IQM of its three runs on one task (a plain mean
    # of three values once scipy trims a quarter from each end: none).
    iqm = trim_mean([400.0, 410.0, 420.0], 0.25)
    assert f"| ppo_x | {iqm:.4g} [" in text
    # fixed lost an episode on random: its cell is marked; self_tuning's is not.
    fixed = next(line for line in lines if line.startswith("| fixed |"))
    assert fixed.endswith("‡ |") and fixed.count("‡") == 1
    assert "‡" not in next(line for line in lines if line.startswith("| self_tuning"))
    paper = next(line for line in lines if line.startswith("- **paper**"))
    random = next(line for line in lines if line.startswith("- **random**"))
    # paper: the agent's 410 against 600; random: self_tuning's IQM of 50..53 (51.5)
    # against the agent's IQM of 300..303, 310..313, 320..323 (the middle six: 311.5).
    assert paper.startswith(
        f"- **paper** (the paper's change, one episode): learning wins, `ppo_x` {iqm:.4g}"
    )
    assert f"({600 / iqm:.2f}x; it costs less on the same episode with probability " \
        "1.00)." in paper  # fmt: skip
    assert random.startswith(
        "- **random** (random changes): adaptation wins, `self_tuning` 51.5 ["
    )
    assert "against `ppo_x` 311.5 [" in random and f"({311.5 / 51.5:.2f}x" in random


def test_replace_block_needs_both_markers():
    text = f"a\n{aggregate.README_START}\nold\n{aggregate.README_END}\nb\n"
    new = aggregate.replace_block(text, "new")
    assert new == f"a\n{aggregate.README_START}\nnew\n{aggregate.README_END}\nb\n"
    with pytest.raises(ValueError, match="markers .* are missing"):
        aggregate.replace_block("no markers here", "new")


def test_publish_takes_the_defaults_only(capsys):
    from scripts import benchmark

    args = benchmark.parse_args(["--publish", "--workers", "2"])
    assert args.out == str(benchmark.ROOT / "docs" / "benchmark")
    with pytest.raises(SystemExit):
        benchmark.parse_args(["--publish", "--seeds", "3"])
    assert "--publish writes the published tables" in capsys.readouterr().err


def test_agents_found_from_another_folder(tmp_path, monkeypatch):
    from scripts import benchmark

    monkeypatch.chdir(tmp_path)  # no models/ here: the repository's are used
    args = benchmark.parse_args(["--quick"])
    assert args.models_dir == str(benchmark.ROOT / "models")
    _, _, controllers = benchmark.build_jobs(args)
    assert "ppo_eha_v0" in controllers


def test_the_main_job_is_a_command():
    """pyproject's eha-benchmark entry point is the benchmark's main."""
    from importlib import import_module
    from pathlib import Path

    import tomllib

    from baselines.benchmark import main

    pyproject = tomllib.loads((Path(main.ROOT) / "pyproject.toml").read_text())
    target = pyproject["project"]["scripts"]["eha-benchmark"]
    module, name = target.split(":")
    assert getattr(import_module(module), name) is main.main
    assert (Path(main.ROOT) / "README.md").is_file()  # ROOT is the repository


def test_a_cell_far_above_the_oracle_is_marked_sensitive():
    rows = [_row("oracle", "random", s, 600.0 + s) for s in range(3)]
    rows += [_row("self_tuning", "random", s, 650.0) for s in range(3)]
    rows += [
        _row("ppo_x_seed0", "random", s, c) for s, c in enumerate((500, 700, 7000))
    ]
    lines = aggregate.headline_markdown(rows).splitlines()
    table = [line for line in lines[2:] if line.startswith("| ")]
    marked = {line.split(" | ")[0][2:]: "‡" in line for line in table}
    assert marked == {"self_tuning": False, "oracle": False, "ppo_x": True}


def test_an_agent_trained_before_the_protocol_is_marked(tmp_path):
    import json

    for name, meta in {"old": {"best_eval_cost_mean": 5.0, "test_costs": [5.0]},
                       "new": {"validation_episodes": [{"seed": 50000}],
                               "final_test_costs": [6.0]}}.items():  # fmt: skip
        (tmp_path / name).mkdir()
        (tmp_path / name / "metadata.json").write_text(json.dumps(meta))
    rows = [_row("self_tuning", "random", s, 650.0 + s) for s in range(3)]
    for name in ("old", "new"):
        for s in range(3):
            row = _row(f"ppo_{name}_seed0", "random", s, 500.0 + s)
            rows.append(row | {"agent_path": str(tmp_path / name / "best_model.zip")})
    assert not aggregate.follows_protocol(rows, "ppo_old")
    assert aggregate.follows_protocol(rows, "ppo_new")
    text = aggregate.headline_markdown(rows)
    assert "| ppo_old§ |" in text and "| ppo_new |" in text
    assert text.splitlines()[-1].startswith("§ trained before the RL protocol")
