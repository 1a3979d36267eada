"""models/README.md's agents table is the one scripts/rl_report.py writes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from baselines.rl.checkpoints import AGENTS_TABLE_MARKERS, agents_table

ROOT = Path(__file__).resolve().parents[1]


def test_models_readme_table_is_the_generated_one() -> None:
    text = (ROOT / "models" / "README.md").read_text()
    start, end = AGENTS_TABLE_MARKERS
    block = text[text.index(start) + len(start) : text.index(end)].strip()
    assert block == agents_table(ROOT / "models"), (
        "run python scripts/rl_report.py --folders models --out docs/rl "
        "--readme models/README.md"
    )


def _seed(folder: Path, **meta: object) -> None:
    folder.mkdir(parents=True)
    base = {"algo": "ppo", "env_id": "EHA-v0", "timesteps": 300000}
    (folder / "metadata.json").write_text(json.dumps(base | meta))


def test_protocol_column_tells_the_three_cases(tmp_path: Path) -> None:
    _seed(tmp_path / "a" / "seed0", validation_episodes=[{}], test_costs=[2.0, 4.0],
          final_test_costs=[5.0], best_eval_cost_mean=1.0)  # fmt: skip
    _seed(tmp_path / "b" / "seed0", test_costs=[3.0], best_eval_cost_mean=3.0)
    _seed(tmp_path / "c" / "seed0", test_costs=[3.0], best_eval_cost_mean=2.5)
    rows = agents_table(tmp_path).splitlines()[2:]
    assert rows[0].endswith("| yes | 3 | 5 |")  # mean of 2 and 4; the final's 5
    assert "validated on its test episode" in rows[1]
    assert "final checkpoint not tested" in rows[2]
    with pytest.raises(FileNotFoundError):
        agents_table(tmp_path / "missing")
