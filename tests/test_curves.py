"""Learning curves of many runs (baselines.rl.curves, scripts/rl_report.py)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from baselines.rl.curves import curves, final_table, find_runs

ROOT = Path(__file__).resolve().parents[1]


def _run(folder: Path, algo: str, seed: int, costs: list[float], hp: dict) -> None:
    folder.mkdir(parents=True)
    ev = [{"timesteps": 1000 * (i + 1), "mean_cost": c} for i, c in enumerate(costs)]
    meta = {
        "algo": algo, "env_id": "EHA-v0", "seed": seed, "evaluations": ev,
        "best_eval_cost_mean": min(costs), "wall_time_s": 10.0 + seed,
        "hyperparameters": hp, "status": "done",
    }  # fmt: skip
    (folder / "metadata.json").write_text(json.dumps(meta))


def test_curves_are_the_iqm_over_seeds_at_each_step(tmp_path):
    # Four seeds of one PPO configuration, one of another, one unfinished run.
    table = [[8.0, 4.0], [6.0, 3.0], [2.0, 1.0], [100.0, 2.0]]
    for k, costs in enumerate(table):
        _run(tmp_path / "a" / f"s{k}", "ppo", k, costs, {"lr": 1})
    _run(tmp_path / "b", "ppo", 0, [5.0, 5.0, 5.0], {"lr": 2})
    _run(tmp_path / "c", "sac", 0, [9.0], {})
    meta = json.loads((tmp_path / "c" / "metadata.json").read_text())
    (tmp_path / "c" / "metadata.json").write_text(json.dumps(meta | {"status": "x"}))
    runs = find_runs([tmp_path])
    assert len(runs) == 5
    found = {(c.label, len(c.seeds)): c for c in curves(runs, reps=50)}
    four = next(c for (label, n), c in found.items() if n == 4)
    assert four.timesteps.tolist() == [1000, 2000]
    # IQM of 4 values: the middle two. Step 1: 2 6 8 100 -> 7; step 2: 1 2 3 4 -> 2.5.
    assert [p.value for p in four.points] == [7.0, 2.5]
    assert all(label.startswith("PPO [") for label, _ in found)  # two variants named
    text = final_table(runs, reps=50)
    # Best costs 4, 3, 1, 2 -> IQM 2.5, median 2.5, mean wall time 11.5 s, at the
    # common budget of EHA-v0's runs (2000 steps: the four seeds' last).
    four_row = next(line for line in text.splitlines() if "| 4 |" in line)
    assert four_row.startswith("| EHA-v0 | PPO [") and "| 4 | 2000 | 2.5 [" in four_row
    assert four_row.endswith("| 2.5 | 12 |")
    # The run of 3000 steps is compared at 2000: its best up to there.
    one_row = next(line for line in text.splitlines() if "| 1 |" in line)
    assert "| 1 | 2000 | 5 [" in one_row
    # The same env id with env keywords (the learned oracle) is its own scenario.
    _run(tmp_path / "d", "ppo", 0, [7.0], {"lr": 1})
    meta = json.loads((tmp_path / "d" / "metadata.json").read_text())
    told = meta | {"env_kwargs": {"notification": "parameters"}}
    (tmp_path / "d" / "metadata.json").write_text(json.dumps(told))
    text = final_table(find_runs([tmp_path]), reps=50)
    assert "| EHA-v0 (notification=parameters) | PPO | 1 | 1000 | 7 [" in text
    assert "| 4 | 2000 | 2.5 [" in text  # the four seeds without it, as before


def test_missing_folder_is_named():
    with pytest.raises(FileNotFoundError, match="no folder 'nowhere'"):
        find_runs(["nowhere"])


def test_report_script_writes_table_and_figure(tmp_path):
    for k in range(2):
        _run(tmp_path / "runs" / f"s{k}", "td3", k, [3.0 + k, 1.0 + k], {})
    out = tmp_path / "out"
    cmd = [sys.executable, str(ROOT / "scripts" / "rl_report.py"), "--folders"]
    res = subprocess.run(
        [*cmd, str(tmp_path / "runs"), "--out", str(out), "--reps", "20"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert (out / "sample_efficiency.png").stat().st_size > 10_000
    assert "| EHA-v0 | TD3 | 2 | 2000 |" in (out / "report.md").read_text()
    bad = subprocess.run(
        [*cmd, str(tmp_path / "none"), "--out", str(out)],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert bad.returncode == 2 and "no folder" in bad.stderr


def test_common_budget_compares_algorithms_at_the_same_step(tmp_path):
    """A run trained longer is compared at the shorter runs' budget: its later,
    lower costs do not count (and its final/ checkpoint is not another run)."""
    _run(tmp_path / "ppo", "ppo", 0, [9.0, 8.0, 1.0], {})  # 3000 steps
    _run(tmp_path / "sac", "sac", 0, [7.0, 6.0], {})  # 2000 steps
    final = tmp_path / "ppo" / "final"
    final.mkdir()
    meta = json.loads((tmp_path / "ppo" / "metadata.json").read_text())
    (final / "metadata.json").write_text(json.dumps(meta | {"checkpoint": "final"}))
    runs = find_runs([tmp_path])
    assert len(runs) == 2
    rows = {line.split("|")[2].strip(): line for line in
            final_table(runs, reps=20).splitlines()[2:]}  # fmt: skip
    assert "| 2000 | 8 [" in rows["PPO"] and "| 2000 | 6 [" in rows["SAC"]
