"""The context sets (baselines.benchmark.contexts) and docs/CONTEXTS.md."""

import json
from pathlib import Path

import numpy as np
import pytest

from baselines.benchmark import contexts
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


def _drawn(env, seed):
    """(change time, alpha, gain) of the episode, read from the env's plant."""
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
    env = ctx.make_env()
    for seed in (*ctx.seeds[:100], ctx.seeds[-1]):  # the default run's, the last
        drawn = _drawn(env, seed)
        for axis, v in drawn.items():
            if ctx.kind == "interpolation" or axis != ctx.axis:
                assert _inside(axis, v), (name, seed, axis, v)
            else:
                assert not _inside(axis, v), (name, seed, axis, v)
    assert {c.axis for c in contexts.CONTEXT_SETS.values()} == {None, *_RANGES}


def test_train_and_interpolation_are_the_samplers_ranges():
    for name in ("train", "interpolation"):
        ctx = contexts.CONTEXT_SETS[name]
        assert ctx.alpha_range == _RANGES["alpha"]
        assert ctx.gain_range == _RANGES["gain"]
        assert ctx.change_time_range == _RANGES["change_time"]
    assert contexts.CONTEXT_SETS["train"].seeds.start == TRAIN_SEED_OFFSET


def test_rows_read_the_context_back_and_batches_give_the_single_rows():
    jobs = contexts.build_jobs(["oracle", "self_tuning_paper"], ["alpha_low"], 2)
    batch = tuple(j for j in jobs if j.controller == "oracle")
    rows = [r.row for r in contexts.run_context_batch(batch).results]
    env = contexts.CONTEXT_SETS["alpha_low"].make_env()
    for job, row in zip(batch, rows, strict=True):
        drawn = _drawn(env, job.seed)
        assert row["change_time"] == drawn["change_time"]
        assert row["alpha"] == pytest.approx(drawn["alpha"], rel=1e-9)
        assert row["gain"] == pytest.approx(drawn["gain"], rel=1e-9)
        single = contexts._one(job)
        assert single["post_change_cost"] == row["post_change_cost"]
        assert not row["lost"] and row["error"] is None


def test_bad_input_names_the_value_and_the_allowed_ones():
    with pytest.raises(ValueError, match=r"'nope'.*interpolation.*alpha_low"):
        contexts.context_set("nope")
    with pytest.raises(ValueError, match=r"'interpolation'.*\[1, 1000\], got 0"):
        contexts.set_seeds("interpolation", 0)
    with pytest.raises(ValueError, match=r"'x'.*non-empty range, got range\(5, 5\)"):
        contexts.ContextSet("x", "interpolation", None, (0, 1), (1, 1), (10, 20),
                            range(5, 5), "")  # fmt: skip
    with pytest.raises(ValueError, match=r"'mystery'.*expected one of.*'train'"):
        contexts.ContextSet("x", "mystery", None, (0, 1), (1, 1), (10, 20),
                            range(5), "")  # fmt: skip
    with pytest.raises(ValueError, match=r"'pid'.*'self_tuning'"):
        contexts.build_jobs(["pid"], ["late"], 1)


def test_script_refuses_bad_arguments(capsys):
    from scripts import contexts as script

    for argv, message in (
        (["--sets", "nope"], "--sets: unknown ['nope']"),
        (["--seeds", "0"], "[1, 1000], got 0"),
        (["--agents", "ppo_eha_v0"], "--agents: unknown ['ppo_eha_v0']"),
    ):
        with pytest.raises(SystemExit):
            script.parse_args(argv)
        assert message in capsys.readouterr().err


def test_script_writes_the_page_from_its_rows(tmp_path):
    from scripts import contexts as script

    doc = tmp_path / "CONTEXTS.md"
    argv = ["--seeds", "2", "--sets", "late", "--controllers", "oracle", "fixed",
            "--agents", "none", "--backend", "serial", "--no-progress",
            "--out", str(tmp_path / "out"), "--doc", str(doc)]  # fmt: skip
    assert script.main(argv) == 0
    rows = contexts.read_rows(tmp_path / "contexts" / "results.csv.gz")
    run = json.loads((tmp_path / "contexts" / "run.json").read_text())
    assert len(rows) == 4 and run["seeds"] == 2
    assert doc.read_text() == contexts.render_page(rows, run)
    assert "| `late` | `fixed` | 2 |" in doc.read_text()


def test_the_page_is_what_the_committed_rows_give():
    data = ROOT / "docs" / "contexts"
    rows = contexts.read_rows(data / "results.csv.gz")
    run = json.loads((data / "run.json").read_text())
    page = (ROOT / "docs" / "CONTEXTS.md").read_text()
    assert page == contexts.render_page(rows, run)
    assert contexts.TABLES_BEGIN in page and contexts.TABLES_END in page
    # Every evaluated set, every scripted controller and every agent group.
    for name in contexts.EVALUATED_SETS:
        assert f"| `{name}` | `self_tuning` |" in page
    for group in contexts.agent_groups(ROOT / "models"):
        assert f"| `interpolation` | `{group}` |" in page
