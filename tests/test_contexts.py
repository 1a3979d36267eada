"""The context sets (baselines.benchmark.contexts) and docs/CONTEXTS.md."""

import json
import re
from pathlib import Path

import numpy as np
import pytest

from baselines.benchmark import contexts, stress, stress_summary
from baselines.rl.episodes import RANDOM_TEST_SEEDS
from baselines.rl.hyperparameters import TEST_SEEDS, TRAIN_SEED_OFFSET, VALIDATION_SEEDS
from eha_gym.core.models import RandomChangeSampler, paper_models

ROOT = Path(__file__).resolve().parents[1]

# The training ranges, from the sampler itself (not from the module under test).
_TRAIN = RandomChangeSampler()
_RANGES = {
    "alpha": _TRAIN.alpha_range,
    "gain": _TRAIN.gain_range,
    "change_time": _TRAIN.change_time_range,
}


def test_evaluated_sets_are_disjoint_from_every_protocol_seed_and_each_other():
    protocol = set(VALIDATION_SEEDS) | set(RANDOM_TEST_SEEDS) | set(TEST_SEEDS)
    seen: set[int] = set()
    assert "train" not in contexts.EVALUATED_SETS
    for name in contexts.EVALUATED_SETS:
        seeds = contexts.CONTEXT_SETS[name].seeds
        assert len(seeds) >= 100
        assert not protocol & set(seeds), name
        assert max(seeds) < TRAIN_SEED_OFFSET, name  # training envs: offset + ...
        assert not seen & set(seeds), name
        seen |= set(seeds)


def _drawn(name, seed):
    """(change time, alpha, gain) of the set's episode, read from the env's plant."""
    env = stress.make_env(stress.draw_episode(name, seed))
    env.reset(seed=seed)
    schedule = env.unwrapped.schedule
    (t,) = schedule.change_times
    H, H2 = paper_models()
    A, B = schedule.models[1].A, schedule.models[1].B
    alpha = (A - H.A)[1:] / (H2.A - H.A)[1:]
    gain = B[1:] / H.B[1:]
    assert np.allclose(alpha, alpha[0]) and np.allclose(gain, gain[0])
    return {"change_time": t, "alpha": alpha[0], "gain": gain[0]}


def _inside(axis, v):
    lo, hi = _RANGES[axis]
    return lo <= v <= hi


@pytest.mark.parametrize("name", contexts.EVALUATED_SETS)
def test_draws_lie_inside_or_outside_the_training_ranges(name):
    ctx = contexts.CONTEXT_SETS[name]
    for seed in (*ctx.seeds[:100], ctx.seeds[-1]):  # the default run's, the last
        drawn = _drawn(name, seed)
        for axis, v in drawn.items():
            if ctx.kind == "interpolation" or axis != ctx.axis:
                assert _inside(axis, v), (name, seed, axis, v)
            else:
                assert not _inside(axis, v), (name, seed, axis, v)
    assert {c.axis for c in contexts.CONTEXT_SETS.values()} == {None, *_RANGES}


def test_train_and_interpolation_are_the_samplers_ranges():
    for name in ("train", "interpolation"):
        sampler = contexts.CONTEXT_SETS[name].sampler
        assert sampler.alpha_range == _RANGES["alpha"]
        assert sampler.gain_range == _RANGES["gain"]
        assert sampler.change_time_range == _RANGES["change_time"]
    assert contexts.CONTEXT_SETS["train"].seeds.start == TRAIN_SEED_OFFSET


def test_batches_give_the_single_and_the_committed_rows_and_read_the_context():
    batch = tuple(stress.StressJob("oracle", "alpha_low", s) for s in (21000, 21001))
    rows = [r.row for r in contexts.run_context_batch(batch).results]
    committed = {
        (r["family"], r["controller"], r["seed"]): r
        for r in contexts.read_rows(ROOT / "docs" / "contexts" / "results.jsonl.gz")
    }
    H, H2 = paper_models()
    for job, row in zip(batch, rows, strict=True):
        drawn = _drawn("alpha_low", job.seed)
        assert row["change_times"] == [drawn["change_time"]]
        a1, b1 = row["plants"][0][0], row["plants"][0][3]  # theta = (a1..a3, b1..b3)
        assert (a1 - H.A[1]) / (H2.A[1] - H.A[1]) == pytest.approx(drawn["alpha"])
        assert b1 / H.B[1] == pytest.approx(drawn["gain"])
        single = stress.run_stress_job(job)
        assert single["post_change_cost"] == row["post_change_cost"]
        assert not row["lost"] and row["error"] is None
        mine = committed[("alpha_low", "oracle", job.seed)]
        assert (mine["post_change_cost"], mine["lost"]) == (
            row["post_change_cost"],
            False,
        )


def test_script_refuses_bad_arguments(capsys):
    from scripts import contexts as script

    for argv, message in (
        (["--sets", "nope"], "--sets: unknown ['nope']; expected some of ['train'"),
        (["--sets"], "--sets: names nothing"),
        (["--seeds", "0"], "--seeds must lie in [1, 1000], got 0"),
        (["--seeds", "1001", "--sets", "train", "late"], "[1, 1000], got 1001"),
        (["--controllers", "pid"], "--controllers: unknown ['pid']"),
    ):
        with pytest.raises(SystemExit):
            script.parse_args(argv)
        assert message in capsys.readouterr().err
    assert script.parse_args(["--seeds", "5000", "--sets", "train"]).seeds == 5000


def _rewritten(page, rows, run, tmp_path):
    """``page`` with its generated sections rewritten from ``rows`` and ``run``."""
    out = tmp_path / "rewritten.md"
    if page.exists():
        out.write_text(page.read_text())
    for name, text in contexts.render_sections(rows, run).items():
        stress_summary.write_doc_section(str(out), name, text)
    return out.read_text()


def test_script_writes_the_page_from_its_rows(tmp_path):
    from scripts import contexts as script

    doc = tmp_path / "CONTEXTS.md"
    argv = ["--seeds", "2", "--sets", "late", "--controllers", "oracle", "fixed",
            "--backend", "serial", "--no-progress",
            "--out", str(tmp_path / "out"), "--doc", str(doc)]  # fmt: skip
    assert script.main(argv) == 0
    rows = contexts.read_rows(tmp_path / "contexts" / "results.jsonl.gz")
    run = json.loads((tmp_path / "contexts" / "run.json").read_text())
    assert len(rows) == 4 and run["seeds"] == 2 and run["cpu_s"] > 0
    assert doc.read_text() == _rewritten(tmp_path / "none.md", rows, run, tmp_path)
    assert "| `late` | `fixed` | 2 |" in doc.read_text()
    doc.write_text("# Hand-written\n\n" + doc.read_text() + "\nMore prose.\n")
    assert script.main([*argv, "--resume"]) == 0  # the prose stays
    text = doc.read_text()
    assert text.startswith("# Hand-written\n") and text.endswith("\nMore prose.\n")


def test_the_page_is_what_the_committed_rows_give(tmp_path):
    data = ROOT / "docs" / "contexts"
    rows = contexts.read_rows(data / "results.jsonl.gz")
    run = json.loads((data / "run.json").read_text())
    page = ROOT / "docs" / "CONTEXTS.md"
    text = page.read_text()
    assert text == _rewritten(page, rows, run, tmp_path)
    assert all(
        f"section: {name} -->" in text for name in contexts.render_sections([], run)
    )
    assert not re.search(r"\b[0-9a-f]{40}\b", text)  # results, not history
    # Every evaluated set, every scripted controller and every agent group.
    for name in contexts.EVALUATED_SETS:
        assert f"| `{name}` | `self_tuning` |" in text
    for group in contexts.agent_groups(ROOT / "models"):
        assert f"| `interpolation` | `{group}` |" in text
