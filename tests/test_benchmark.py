"""The benchmark: the bound is a bound, the results files, resume, and bad names."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from baselines.benchmark.jobs import SCRIPTED_CONTROLLERS, Job, discover_agents, run_job

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "benchmark.py"


def _run(*args, check=True):
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
    )
    if check and proc.returncode != 0:
        raise AssertionError(proc.stdout + proc.stderr)
    return proc


@pytest.mark.parametrize("scenario, seed", [("paper", 0), ("random", 1), ("noise", 2)])
def test_every_controller_costs_at_least_the_clairvoyant_optimum(scenario, seed):
    opt = run_job(Job("optimum", "clairvoyant", scenario, seed)).row
    assert opt["error"] is None and opt["cost"] > 0
    names = [
        c
        for c in SCRIPTED_CONTROLLERS
        if c != "oracle_mpc_preview" or scenario == "paper"
    ]
    agents = discover_agents(ROOT / "models")
    for name in names + list(agents)[:2]:
        row = run_job(Job("episode", name, scenario, seed, agents.get(name))).row
        assert row["error"] is None, row["error"]
        assert row["cost"] >= opt["cost"] * (1 - 1e-9), (name, row["cost"], opt["cost"])


def test_results_files_schema_and_resume(tmp_path):
    out = tmp_path / "bench"
    argv = ["--quick", "--controllers", "fixed", "self_tuning", "--out", str(out)]
    argv += ["--no-progress", "--no-figures", "--backend", "serial"]
    _run(*argv)
    for name in ("results.jsonl", "results.json", "results.csv", "summary.md"):
        assert (out / name).is_file(), name
    data = json.loads((out / "results.json").read_text())
    assert {"command", "commit", "versions", "created"} <= set(data["provenance"])
    rows = data["rows"]
    kinds = sorted((r["kind"], r["controller"]) for r in rows)
    assert kinds == [
        ("episode", "fixed"),
        ("episode", "self_tuning"),
        ("optimum", "clairvoyant"),
    ]
    ep = [r for r in rows if r["kind"] == "episode"]
    for r in ep:
        assert r["cost_ratio"] == pytest.approx(r["cost"] / r["optimum_cost"])
        assert r["cost_ratio"] >= 1.0
        for key in (
            "rmse",
            "rmse_before",
            "rmse_after",
            "mf_rmse_after",
            "u_rms",
            "saturation_fraction",
        ):
            assert isinstance(r[key], float)
    with (out / "results.csv").open() as f:
        assert len(list(csv.DictReader(f))) == 3
    # Interrupt: drop the last row (and leave a cut line, as a crash would); resume
    # recomputes only that one.
    lines = (out / "results.jsonl").read_text().splitlines()
    kept = lines[:-1]
    (out / "results.jsonl").write_text("\n".join(kept) + "\n" + lines[-1][:20])
    before = {
        json.loads(line)["controller"]: json.loads(line)["wall_time"] for line in kept
    }
    proc = _run(*argv, "--resume")
    assert "2 already done" in proc.stderr
    rows = json.loads((out / "results.json").read_text())["rows"]
    assert len(rows) == 3
    for r in rows:
        if r["controller"] in before:
            assert r["wall_time"] == before[r["controller"]]  # not recomputed


@pytest.mark.parametrize(
    "args, message",
    [
        (["--controllers", "pid9000"], "unknown controller 'pid9000'"),
        (["--scenarios", "mars"], "unknown scenario 'mars'"),
        (
            ["--agent", "does/not/exist.zip"],
            "checkpoint 'does/not/exist.zip' does not exist",
        ),
        (["--workers", "0"], "--workers must be >= 1, got 0"),
        (["--scenarios"], "--scenarios names nothing; expected some of ['fault_"),
        (["--controllers"], "--controllers names nothing"),
        (
            ["--scenarios", "physical_v1", "--controllers", "oracle_mpc"],
            "no jobs: none of the controllers ['oracle_mpc'] runs on the scenarios "
            "['physical_v1']",
        ),
    ],
)
def test_bad_names_give_clear_errors(tmp_path, args, message):
    proc = _run("--out", str(tmp_path / "o"), "--no-progress", *args, check=False)
    assert proc.returncode != 0
    assert message in proc.stderr


def test_corrupt_checkpoint_is_named(tmp_path):
    bad = tmp_path / "broken" / "best_model.zip"
    bad.parent.mkdir()
    bad.write_bytes(b"not a zip at all")
    proc = _run(
        "--quick",
        "--agent",
        str(bad),
        "--controllers",
        "broken",
        "--out",
        str(tmp_path / "o"),
        check=False,
    )
    assert proc.returncode != 0
    assert str(bad) in proc.stderr


def test_a_damaged_checkpoint_fails_its_check_without_torch(tmp_path):
    """A flipped byte (a member's checksum) or a missing member is named."""
    import zipfile

    from baselines.benchmark.jobs import check_agent

    good = ROOT / "models" / "ppo_eha_v0" / "seed0" / "best_model.zip"
    if not good.is_file():  # pragma: no cover
        pytest.skip("no committed checkpoint")
    with zipfile.ZipFile(good) as z:
        info = z.getinfo("policy.pth")
        members = {n: z.read(n) for n in z.namelist()}
    flipped = bytearray(good.read_bytes())
    flipped[info.header_offset + 30 + len(info.filename) + 100] ^= 0xFF  # its data
    (tmp_path / "flipped.zip").write_bytes(bytes(flipped))
    with zipfile.ZipFile(tmp_path / "partial.zip", "w") as z:
        for name, data in members.items():
            if name != "policy.pth":
                z.writestr(name, data)
    with pytest.raises(ValueError, match=r"flipped\.zip.*'policy\.pth' is corrupt"):
        check_agent("a", str(tmp_path / "flipped.zip"))
    with pytest.raises(ValueError, match=r"partial\.zip.*no \['policy\.pth'\]"):
        check_agent("a", str(tmp_path / "partial.zip"))
    check_agent("a", str(good))  # the shipped one passes


def test_unwritable_output_folder(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    proc = _run("--quick", "--out", str(blocker / "sub"), check=False)
    assert proc.returncode != 0 and "not writable" in proc.stderr
