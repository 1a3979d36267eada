"""The README's quick start runs as written."""

import json
import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_quick_start_runs_and_prints_the_paper_numbers(capsys):
    code = re.search(r"## Quick start\n\n```python\n(.*?)```", README.read_text(), re.S)
    assert code, "README has no Quick start block"
    exec(compile(code.group(1), "README.md", "exec"), {})
    out = capsys.readouterr().out.split("\n")
    # The first step from rest: y(1) = b1 u(0) = 0.01176 m/V * 1 V (action 0.1).
    first = out[0].split()
    assert abs(float(first[0]) - 0.01176) < 1e-8
    # The self-tuning controller re-converges within 10 s and costs less than the
    # fixed controller's 711.8 (tests/test_controllers.py checks the details).
    rmse_after, mf_after, reconvergence, cost = map(float, out[1].split())
    assert reconvergence <= 10.0 and cost < 700.0


def test_every_python_block_of_the_readme_runs(capsys):
    """Every ```python block of the README runs as written (the first is the quick start)."""
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    assert len(blocks) >= 3, "README lost its Python examples"
    for i, block in enumerate(blocks[1:], start=2):
        exec(compile(block, f"README.md block {i}", "exec"), {})
    # The trained-agents example prints the committed PPO's cost on seed 0: the
    # figure its comment gives, which is the sweep's own test cost of that seed.
    claimed = re.search(r"\.cost\)  # ([0-9.]+)", README.read_text()).group(1)
    assert claimed in capsys.readouterr().out
    meta = (README.parent / "models/ppo_eha_v0/seed0/metadata.json").read_text()
    assert f"{json.loads(meta)['test_costs'][0]:.2f}" == claimed


def test_readme_headline_is_what_the_benchmark_writes_from_the_shipped_rows():
    """The README's results table is the benchmark's headline of docs/benchmark's rows."""
    from baselines.benchmark import aggregate

    rows = aggregate.read_csv(README.parent / "docs" / "benchmark" / "results.csv")
    text = README.read_text()
    start = text.index(aggregate.README_START) + len(aggregate.README_START)
    block = text[start : text.index(aggregate.README_END)]
    assert block == "\n" + aggregate.headline_markdown(rows) + "\n"
    assert aggregate.replace_block(text, aggregate.headline_markdown(rows)) == text


def test_the_pages_a_newcomer_reads_stay_short():
    # The README a five-minute read without a line too long to follow; the speed
    # page and the changelog current figures and short entries, not history.
    limits = {"README.md": 12_000, "docs/SPEED.md": 10_000, "CHANGELOG.md": 20_000}
    for name, most in limits.items():
        text = (README.parent / name).read_text(encoding="utf-8")
        assert len(text) <= most, f"{name} has {len(text)} characters (at most {most})"
    long = [
        (i, len(line))
        for i, line in enumerate(README.read_text().splitlines(), 1)
        if len(line) > 400
    ]
    assert not long, f"README.md lines over 400 characters (line, length): {long}"
