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
    # Best costs 4, 3, 1, 2 -> IQM 2.5, median 2.5, mean wall time 11.5 s.
    four_row = next(line for line in text.splitlines() if "| 4 |" in line)
    assert four_row.startswith("| EHA-v0 | PPO [") and "| 4 | 2.5 [" in four_row
    assert four_row.endswith("| 2.5 | 12 |")
    # The same env id with env keywords (the learned oracle) is its own scenario.
    _run(tmp_path / "d", "ppo", 0, [7.0], {"lr": 1})
    meta = json.loads((tmp_path / "d" / "metadata.json").read_text())
    told = meta | {"env_kwargs": {"notification": "parameters"}}
    (tmp_path / "d" / "metadata.json").write_text(json.dumps(told))
    text = final_table(find_runs([tmp_path]), reps=50)
    assert "| EHA-v0 (notification=parameters) | PPO | 1 | 7 [" in text
    assert "| 4 | 2.5 [" in text  # the four seeds without it, as before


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
    assert "| EHA-v0 | TD3 | 2 |" in (out / "report.md").read_text()
    bad = subprocess.run(
        [*cmd, str(tmp_path / "none"), "--out", str(out)],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert bad.returncode == 2 and "no folder" in bad.stderr
