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
        "--eval-seeds", "1",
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
    # The best copy is the lower-cost seed's run.
    best = min(rows, key=lambda r: r["eval_cost_mean"])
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
        (["--tune"], "--tune needs --backend ray"),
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
    from baselines.rl.sweeps import TrainJob, run_train_job

    job = TrainJob("ppo", "paper", 0, 256, json.dumps({"n_step": 3}),
                   str(tmp_path / "bad"), (0,), 1)  # fmt: skip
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
        assert sorted(p.name for p in folder.iterdir()) == sorted(
            [
                "best_model.zip",
                "metadata.json",
                "obs_statistics.npz",
                "vecnormalize.pkl",
            ]
        )
        meta = json.loads((folder / "metadata.json").read_text())
        assert meta["seed"] == seed and "--export" in meta["sweep_command"]
        run_row = next(r for r in rows if r["seed"] == seed)
        assert meta["test_costs"] == run_row["eval_costs"] and meta["test_seeds"] == [0]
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
