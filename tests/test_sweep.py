"""Training sweeps (baselines.rl.sweeps, scripts/sweep.py) on the serial, process and Ray backends."""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from baselines.common import backends  # noqa: E402

TINY_PPO = {"n_envs": 2, "n_steps": 64, "batch_size": 64, "n_epochs": 1}


# --------------------------------------------------------------------- sweeps
def _sweep(out: Path, backend: str, *extra: str) -> tuple[int, str]:
    from scripts import sweep

    argv = [
        "--out", str(out),
        "--backend", backend,
        "--algos", "ppo",
        "--scenarios", "paper",
        "--seeds", "2",
        "--timesteps", "256",
        "--test-episodes", "1",
        "--val-episodes", "1",
        "--hparams", json.dumps(TINY_PPO),
        *extra,
    ]  # fmt: skip
    return sweep.main(argv), (out / "sweep.jsonl").read_text()


def _interrupt_and_resume(out: Path, backend: str, capsys) -> list[dict]:
    rc, text = _sweep(out, backend)
    assert rc == 0
    rows = [json.loads(line) for line in text.splitlines()]
    assert len(rows) == 2 and all(r["error"] is None for r in rows)
    for r in rows:  # the paper episode, by the selected and the final checkpoint
        assert r["eval_episodes"] == [{"seed": 0}] and r["eval_seeds"] == [0]
        assert len(r["eval_costs"]) == len(r["final_eval_costs"]) == 1
        assert (Path(r["checkpoint"]) / "final" / "best_model.zip").is_file()
    # Interrupted midway: one row lost (and a line cut by the crash).
    kept, lost = rows[0], rows[1]
    (out / "sweep.jsonl").write_text(json.dumps(kept) + "\n" + '{"algo": "pp')
    kept_zip = Path(kept["checkpoint"]) / "best_model.zip"
    mtime = kept_zip.stat().st_mtime_ns
    capsys.readouterr()
    rc, text = _sweep(out, backend, "--resume")
    assert rc == 0
    assert "2 jobs (1 already done)" in capsys.readouterr().err
    resumed = [json.loads(line) for line in text.splitlines()[1:] if line.strip()]
    done = [r for r in resumed if r.get("algo") == "ppo"]
    assert [r["seed"] for r in done] == [lost["seed"]]  # only the lost job ran
    assert kept_zip.stat().st_mtime_ns == mtime  # the finished run was not retrained
    table = (out / "sweep.md").read_text()
    assert "| ppo | paper |" in table and "| 2 |" in table
    return [kept, done[0]]


def test_sweep_resumes_without_recomputing_serial(tmp_path, capsys):
    rows = _interrupt_and_resume(tmp_path / "sw", "serial", capsys)
    assert sorted(r["seed"] for r in rows) == [0, 1]


def test_a_resumed_sweep_only_appends_to_the_log(tmp_path, capsys):
    """A second sweep on the folder (an export, say) keeps the first one's rows."""
    assert _sweep(tmp_path / "sw", "serial")[0] == 0
    log = tmp_path / "sw" / "sweep.jsonl"
    with log.open("a") as first:  # the log as a running sweep holds it
        assert _sweep(tmp_path / "sw", "serial", "--resume")[0] == 0
        first.write('{"row": "appended by the first sweep"}\n')
    assert log.read_text().endswith('{"row": "appended by the first sweep"}\n')


def test_ray_sweep_checkpoints_load_in_the_benchmark(tmp_path, capsys):
    ray = pytest.importorskip("ray")
    started = backends.init_ray(num_cpus=2)  # a local cluster of 2 CPUs
    try:
        rows = _interrupt_and_resume(tmp_path / "sw", "ray", capsys)
    finally:
        if started:
            ray.shutdown()
    out = tmp_path / "sw"
    for r in rows:
        assert (Path(r["checkpoint"]) / "best_model.zip").is_file()
        assert r["trained_timesteps"] >= 256
    # The best copy is the lower-validation-cost seed's run (never chosen on test).
    best = min(rows, key=lambda r: r["val_cost"])
    meta = json.loads((out / "best" / "ppo_paper" / "metadata.json").read_text())
    assert meta["seed"] == best["seed"]
    agent = out / "best" / "ppo_paper" / "best_model.zip"
    proc = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "benchmark.py"), "--agent", str(agent),
         "--quick", "--controllers", "ppo_paper", "--backend", "serial", "--no-figures",
         "--no-progress", "--out", str(tmp_path / "bench")],
        capture_output=True, text=True, cwd=ROOT, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    data = json.loads((tmp_path / "bench" / "results.json").read_text())
    (row,) = [r for r in data["rows"] if r["controller"] == "ppo_paper"]
    assert row["error"] is None
    # The benchmark's episode 0 is the sweep's held-out evaluation episode.
    assert row["cost"] == pytest.approx(best["eval_costs"][0], rel=1e-6)


def test_sweep_bad_arguments(capsys):
    from scripts import sweep

    for argv, message in [
        (["--algos", "dqn"], "unknown algorithm 'dqn'"),
        (["--scenarios", "mars"], "unknown scenario 'mars'"),
        (["--address", "auto"], "--address needs --backend ray"),
        (["--hparams", "[1]"], "--hparams must be a JSON object"),
    ]:
        with pytest.raises(SystemExit):
            sweep.parse_args(argv)
        assert message in capsys.readouterr().err


def test_process_sweep_resumes_and_matches_a_standalone_training(tmp_path, capsys):
    rows = _interrupt_and_resume(tmp_path / "sw", "process", capsys)
    # The same run through scripts/train.py gives the same validation history.
    run = min(rows, key=lambda r: r["seed"])
    meta = json.loads((Path(run["checkpoint"]) / "metadata.json").read_text())
    proc = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "train.py"), "--algo", "ppo",
         "--env", "EHA-v0", "--timesteps", "256", "--seed", str(run["seed"]),
         "--eval-episodes", "1", "--hparams", json.dumps(TINY_PPO), "--no-progress",
         "--out", str(tmp_path / "alone")],
        capture_output=True, text=True, cwd=ROOT, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    alone = json.loads((tmp_path / "alone" / "metadata.json").read_text())
    # Two trainings' costs pass through torch: compared to 1e-6, not to the bit.
    assert [e["timesteps"] for e in alone["evaluations"]] == [
        e["timesteps"] for e in meta["evaluations"]
    ]
    for a, b in zip(alone["evaluations"], meta["evaluations"], strict=True):
        assert a["mean_cost"] == pytest.approx(b["mean_cost"], rel=1e-6)
    assert run["val_cost"] == pytest.approx(meta["best_eval_cost_mean"], rel=1e-6)
    # The command recorded by the sweep's run reproduces it with train.py.
    assert meta["command"].startswith("python scripts/train.py --algo ppo --env EHA-v0")


def test_train_job_error_is_a_row_not_an_exit(tmp_path):
    from baselines.rl.episodes import Episode
    from baselines.rl.sweeps import TrainJob, run_train_job

    job = TrainJob("ppo", "paper", 0, 256, json.dumps({"n_step": 3}),
                   str(tmp_path / "bad"), (Episode(0),), 1)  # fmt: skip
    row = run_train_job(job)
    assert row["error"].startswith("ValueError: unknown hyperparameter(s) ['n_step']")
    assert row["eval_cost_mean"] is None and row["wall_time"] > 0


def test_export_writes_the_models_layout_the_benchmark_reads(tmp_path, capsys):
    from baselines.benchmark.jobs import discover_agents
    from baselines.rl.sweeps import export_runs

    out, models = tmp_path / "sw", tmp_path / "models"
    rc, text = _sweep(out, "serial", "--export", str(models))
    assert rc == 0 and "exported 2 runs" in capsys.readouterr().err
    rows = [json.loads(line) for line in text.splitlines()]
    for seed in (0, 1):
        folder = models / "ppo_eha_v0" / f"seed{seed}"
        files = ["best_model.zip", "metadata.json", "obs_statistics.npz",
                 "vecnormalize.pkl"]  # fmt: skip
        assert sorted(p.name for p in folder.iterdir()) == sorted([*files, "final"])
        # The final checkpoint, whole, beside the selected one.
        assert sorted(p.name for p in (folder / "final").iterdir()) == sorted(files)
        meta = json.loads((folder / "metadata.json").read_text())
        assert meta["seed"] == seed and "--export" in meta["sweep_command"]
        run_row = next(r for r in rows if r["seed"] == seed)
        assert meta["test_costs"] == run_row["eval_costs"] and meta["test_seeds"] == [0]
        assert meta["final_test_costs"] == run_row["final_eval_costs"]
        assert meta["test_episodes"] == [{"seed": 0}]
        assert meta["command"].startswith("python scripts/train.py --algo ppo")
        run = next(r for r in rows if r["seed"] == seed)
        src = Path(run["checkpoint"]) / "best_model.zip"
        with zipfile.ZipFile(src) as a, zipfile.ZipFile(folder / "best_model.zip") as b:
            assert a.read("policy.pth") == b.read("policy.pth")  # the same weights
    assert list(discover_agents(models)) == ["ppo_eha_v0_seed0", "ppo_eha_v0_seed1"]
    # A scenario with env keywords gets its own folder (the learned oracle is not
    # filed with the agents of the same env id that do not see the parameters).
    from baselines.rl.sweeps import export_group

    told = rows[0] | {"env_id": "EHA-Random-v0", "scenario": "random_parameters"}
    assert export_group(told) == "ppo_eha_random_v0_parameters"
    assert export_group(rows[0] | {"scenario": "printed"}) == "ppo_eha_v0_printed"
    # Two configurations of one (algorithm, env, seed) cannot share a folder.
    clash = rows[0] | {"timesteps": 999}
    with pytest.raises(ValueError, match="two runs export to .*seed0"):
        export_runs([rows[0], clash], models)


# ------------------------------------------------------------------ summaries
def _rows(
    costs: list[list[float]], final: list[list[float]] | None = None
) -> list[dict]:
    final = final or costs
    return [
        {"algo": "ppo", "scenario": "paper", "timesteps": 300_000, "seed": i,
         "error": None, "eval_costs": c, "eval_cost_mean": sum(c) / len(c),
         "final_eval_costs": f, "val_cost": 10.0 + i}
        for i, (c, f) in enumerate(zip(costs, final, strict=True))
    ]  # fmt: skip


def _cells(table: str) -> list[str]:
    return [c.strip() for c in table.splitlines()[-1].strip("|").split("|")]


def test_summary_counts_identical_episodes_as_one_task():
    """A deterministic scenario measured on 5 seeds (the old EHA-v0 rows: one episode)
    is seeds x 1: its interval is that of the 4 runs' costs alone."""
    import numpy as np

    from baselines.common.intervals import iqm_interval
    from baselines.rl.sweeps import summarize

    per_run = [500.0, 420.0, 610.0, 455.0]
    same = _rows([[c] * 5 for c in per_run])
    cells = _cells(summarize(same, {}))
    assert cells[3:5] == ["4", "1"]  # runs, tasks
    assert cells[5] == str(iqm_interval(np.array(per_run)[:, None]))
    # Five seeds as five tasks would resample each column: another interval.
    assert cells[5] != str(iqm_interval(np.array([[c] * 5 for c in per_run])))
    # Distinct episodes (held-out references) are tasks of their own.
    varied = _rows([[c, c + 1.0, 2.0 * c] for c in per_run])
    assert _cells(summarize(varied, {}))[4] == "3"


def test_summary_reports_the_final_checkpoint_and_the_validation_best():
    import numpy as np

    from baselines.common.intervals import iqm_interval
    from baselines.rl.sweeps import summarize

    rows = _rows([[5.0, 6.0], [1.0, 2.0]], final=[[7.0, 9.0], [3.0, 4.0]])
    # The best seed is the lowest validation cost (seed 0: 10.0), not test (seed 1).
    best = {"ppo_paper": rows[0]}
    cells = _cells(summarize(rows, best))
    assert cells[6] == str(iqm_interval(np.array([[7.0, 9.0], [3.0, 4.0]])))
    assert cells[8:] == ["0", "5.5"]


def test_select_best_chooses_on_validation(tmp_path):
    from baselines.rl.sweeps import select_best

    rows = _rows([[5.0], [1.0]])
    for r in rows:
        r["checkpoint"] = str(tmp_path / f"run{r['seed']}")
        Path(r["checkpoint"]).mkdir()
        (Path(r["checkpoint"]) / "tag").write_text(str(r["seed"]))
    best = select_best(rows, tmp_path)
    assert best["ppo_paper"]["seed"] == 0  # validation 10.0 < 11.0; test 5.0 > 1.0
    assert (tmp_path / "best" / "ppo_paper" / "tag").read_text() == "0"


def test_sweep_defaults_are_the_protocol():
    from scripts import sweep

    _, spec = sweep.parse_args(["--algos", "ppo", "recurrent_ppo", "sac", "td3"])
    assert spec.timesteps == 300_000
    assert [spec.seeds_of(a) for a in spec.algos] == [10, 10, 5, 5]
    from baselines.rl.sweeps import build_jobs

    jobs = build_jobs(spec, Path("/tmp/unused"))
    assert len(jobs) == 2 * (10 + 10 + 5 + 5)  # paper and random scenarios
    assert {j.timesteps for j in jobs} == {300_000}
    paper = next(j for j in jobs if j.scenario == "paper")
    rand = next(j for j in jobs if j.scenario == "random")
    assert len(paper.test_episodes) == 13 and len(rand.test_episodes) == 50


def test_unknown_scenario_names_the_value():
    from baselines.rl.sweeps import scenario_test_episodes

    with pytest.raises(ValueError, match=r"unknown scenario 'mars'; expected one of"):
        scenario_test_episodes("mars")
