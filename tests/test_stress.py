"""The stress suite: families, jobs, ratios, summary, resume and the script.

The family checks restate the documented bounds (the docstring of
``baselines.benchmark.stress``) as literals and recover each drawn plant's
parameters independently (roots of A, ratios to the paper's polynomials), so a change
of a bound or of a draw in the code fails them.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import eha_gym  # noqa: F401
from baselines.benchmark import stress, stress_summary
from baselines.benchmark.jobs import SCRIPTED_CONTROLLERS
from baselines.control.presets import preset
from eha_gym.core.models import paper_models, paper_schedule

ROOT = Path(__file__).resolve().parents[1]
H, H2 = paper_models()
SEEDS = range(40)


def _changes(ep: stress.Episode) -> list[tuple[int, object]]:
    assert ep.schedule is not None
    assert ep.schedule.entries[0][1] == H  # every family starts from H
    return [(round(t / 0.05), m) for t, m in ep.schedule.entries[1:]]


def _kappa(model: object) -> float:
    ratio = model.B[1:] / H.B[1:]  # type: ignore[attr-defined]
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-12)  # B is a multiple of H's
    return float(ratio[0])


def _alpha(model: object) -> float:
    """A = A_H + alpha (A_H' - A_H): alpha from each coefficient, all equal."""
    a = (model.A[1:] - H.A[1:]) / (H2.A[1:] - H.A[1:])  # type: ignore[attr-defined]
    np.testing.assert_allclose(a, a[0], rtol=1e-9, atol=1e-12)
    return float(a[0])


def _check_random_change(model: object) -> None:
    assert -1.0 <= _alpha(model) <= 1.5
    assert 0.4 <= _kappa(model) <= 1.6


@pytest.mark.parametrize("family", list(stress.ARX_FAMILIES))
def test_families_deterministic_per_seed_and_differ_across_seeds(family: str) -> None:
    eps = [stress.draw_episode(family, s) for s in range(6)]
    assert eps == [stress.draw_episode(family, s) for s in range(6)]
    thetas = []
    for s in range(6):
        env = stress.make_env(eps[s])
        _, info0 = env.reset(seed=s)
        A, B = env.unwrapped.plant_polynomials()
        thetas.append(np.r_[A[-1], B[-1], env.unwrapped.change_times])
        env2 = stress.make_env(stress.draw_episode(family, s))
        env2.reset(seed=s)
        np.testing.assert_array_equal(np.r_[A, B], np.r_[
            env2.unwrapped.plant_polynomials()[0], env2.unwrapped.plant_polynomials()[1]
        ])  # fmt: skip
    if family == "noise":  # same plants: the noise level differs instead
        assert len({e.noise_std for e in eps}) == 6
    else:
        assert len({t.tobytes() for t in thetas}) == 6


def test_families_draw_independently_for_one_seed() -> None:
    kappas = {_kappa(_changes(stress.draw_episode(f, 3))[0][1]) for f in
              ("gain_b", "gain_ab", "at_step", "between_steps")}  # fmt: skip
    assert len(kappas) == 4


@pytest.mark.parametrize("family", ["gain_b", "gain_ab"])
def test_gain_families(family: str) -> None:
    A = H.A if family == "gain_b" else np.array([1.0, -1.952, 0.9821, -0.10952])
    kappas = []
    for s in SEEDS:
        ((k, m),) = _changes(stress.draw_episode(family, s))
        assert k == 500
        np.testing.assert_array_equal(m.A, A)
        kappas.append(_kappa(m))
    assert 0.4 <= min(kappas) < 0.6 and 1.4 < max(kappas) <= 1.6


def test_at_step_and_between_steps() -> None:
    r = gym.make("EHA-v0").unwrapped.episode_spec()[1].sample(1000)
    steps = {k for k in range(1, 1000) if r[k] != r[k - 1]}
    assert steps == set(range(50, 1000, 50))  # the default square wave's steps
    at, between = set(), set()
    for s in SEEDS:
        ((k, m),) = _changes(stress.draw_episode("at_step", s))
        assert k in steps and 100 <= k <= 900
        at.add(k)
        _check_random_change(m)
        ep = stress.draw_episode("between_steps", s)
        ((k, m),) = _changes(ep)
        assert ep.schedule is not None and ep.schedule.change_samples() == (k,)
        assert min(abs(k - j) for j in steps) >= 10 and 100 <= k <= 900
        between.add(k)
        _check_random_change(m)
    assert len(at) >= 10 and len(between) >= 30


@pytest.mark.parametrize("n", [2, 3])
def test_multiple_changes(n: int) -> None:
    for s in SEEDS:
        changes = _changes(
            stress.draw_episode(f"{'two' if n == 2 else 'three'}_changes", s)
        )
        ks = [k for k, _ in changes]
        assert len(ks) == n and 100 <= ks[0] and ks[-1] <= 900
        assert all(b - a >= 100 for a, b in zip(ks, ks[1:], strict=False))
        for _, m in changes:
            _check_random_change(m)
        assert len({m for _, m in changes}) == n


@pytest.mark.parametrize(
    ("family", "lo", "hi"),
    [("plant_stable", 0.98, 0.9995), ("plant_unstable", 1.0, 1.005)],
)
def test_other_plants(family: str, lo: float, hi: float) -> None:
    h_zeros = np.sort_complex(np.roots(H.B[1:]))
    h_fast = np.sort(np.roots(H.A).real)[:2]
    h_gain = np.sum(H.B) / np.prod(1 - h_fast)
    kinds = set()
    for s in SEEDS:
        ((k, m),) = _changes(stress.draw_episode(family, s))
        assert k == 500
        poles = np.roots(m.A)
        slow = poles[np.argmax(np.abs(poles))]
        fast = np.delete(poles, np.argmax(np.abs(poles)))
        assert abs(slow.imag) < 1e-9 and lo <= slow.real <= hi
        if np.all(np.abs(fast.imag) < 1e-9):
            kinds.add("real")
            p3, p2 = np.sort(fast.real)
            assert 0.6 <= p2 <= 0.85 and 0.0 <= p3 <= 0.3
        else:
            kinds.add("complex")
            assert np.isclose(fast[0], np.conj(fast[1]))
            assert 0.5 <= abs(fast[0]) <= 0.85
            assert 0.05 <= abs(np.angle(fast[0])) <= 0.5
        np.testing.assert_allclose(np.sort_complex(np.roots(m.B[1:])), h_zeros)
        gain = np.sum(m.B) / np.prod(1 - fast).real
        assert 0.4 - 1e-12 <= gain / h_gain <= 1.6 + 1e-12
    assert kinds == {"real", "complex"}


def test_noise_and_random_families() -> None:
    sigmas = []
    for s in SEEDS:
        ep = stress.draw_episode("noise", s)
        assert ep.schedule == paper_schedule()
        sigmas.append(ep.noise_std)
        rnd = stress.draw_episode("random", s)
        assert rnd.env_id == "EHA-Random-v0" and rnd.schedule is None
    assert 0.0 <= min(sigmas) < 30e-6 and 170e-6 < max(sigmas) <= 200e-6
    env = stress.make_env(stress.draw_episode("noise", 1))
    assert env.unwrapped.measurement_noise_std == sigmas[1]


def test_bad_inputs_are_named() -> None:
    with pytest.raises(ValueError, match="'typo'.*gain_b"):
        stress.draw_episode("typo", 0)
    with pytest.raises(ValueError, match="-1"):
        stress.draw_episode("gain_b", -1)
    row = stress.run_stress_job(stress.StressJob("nope", "gain_b", 0))
    assert "unknown controller 'nope'" in row["error"]


def _rewards_after_change(
    family: str, controller: str, seed: int
) -> tuple[float, bool]:
    """The env's info["cost"] of the steps producing samples >= the first change."""
    ep = stress.draw_episode(family, seed)
    env = stress.make_env(ep)
    ctrl = SCRIPTED_CONTROLLERS[controller](env)
    obs, _ = env.reset(seed=seed)
    ctrl.reset()
    kc = int(math.ceil(env.unwrapped.change_times[0] / 0.05 - 1e-9))
    total, k, term, trunc = 0.0, 0, False, False
    while not (term or trunc):
        action, _ = ctrl.predict(obs, deterministic=True)
        obs, _, term, trunc, info = env.step(action)
        k += 1  # this step produced sample k
        if k >= kc:
            total += info["cost"]
    return total, term


@pytest.mark.parametrize(
    ("family", "controller", "seed"),
    [("between_steps", "self_tuning", 1), ("random", "fixed", 4),
     ("three_changes", "oracle", 2), ("at_step", "fixed", 2),
     ("rig_seal_wear", "oracle", 1)],
)  # fmt: skip
def test_post_change_cost_equals_the_env_rewards(
    family: str, controller: str, seed: int
) -> None:
    row = stress.run_stress_job(stress.StressJob(controller, family, seed))
    assert row["error"] is None
    expected, lost = _rewards_after_change(family, controller, seed)
    assert row["post_change_cost"] == pytest.approx(expected, rel=1e-12)
    assert row["lost"] is lost
    if (family, controller) in (("random", "fixed"), ("at_step", "fixed")):
        assert lost  # these seeds lose the fixed loop: the termination charge counts


def test_ratios_pair_with_the_oracle_of_the_same_seed_and_T() -> None:
    rows = [stress.run_stress_job(stress.StressJob(c, f, s))
            for f in ("gain_b", "noise") for s in (0, 1) for c in ("fixed", "oracle")]  # fmt: skip
    qs = stress_summary.ratios(rows)
    for r, q in zip(rows, qs, strict=True):
        if r["controller"] == "oracle":
            assert q == 1.0
        else:
            (o,) = [x for x in rows if x["controller"] == "oracle"
                    and (x["family"], x["seed"]) == (r["family"], r["seed"])]  # fmt: skip
            assert q == r["post_change_cost"] / o["post_change_cost"]
    summary = {
        (s["family"], s["controller"]): s for s in stress_summary.summarize(rows)
    }
    assert summary[("gain_b", "oracle")]["median_ratio"] == 1.0
    assert summary[("gain_b", "oracle")]["within_1_1"] == 1.0


def _row(ctrl: str, seed: int, cost: float, lost: bool = False) -> dict:
    return {"family": "f", "controller": ctrl, "seed": seed,
            "post_change_cost": cost, "lost": lost}  # fmt: skip


def test_summary_counts_by_hand() -> None:
    rows = [
        _row("oracle", 0, 100.0), _row("oracle", 1, 200.0), _row("oracle", 2, 50.0, True),
        _row("fixed", 0, 105.0), _row("fixed", 1, 300.0, True), _row("fixed", 2, 60.0),
        _row("self_tuning", 0, 115.0, True), _row("self_tuning", 1, 200.0),
        _row("self_tuning", 2, 400.0, True),
        _row("oracle_tuned", 0, 10.0), _row("fixed_tuned", 0, 11.5),
    ]  # fmt: skip
    s = {x["controller"]: x for x in stress_summary.summarize(rows)}
    stc = s["self_tuning"]  # ratios 1.15, 1.0, 8.0
    assert (stc["within_1_1"], stc["within_1_2"]) == (1 / 3, 2 / 3)
    assert (stc["median_ratio"], stc["worst_ratio"], stc["worst_seed"]) == (
        1.15,
        8.0,
        2,
    )
    assert stc["lost"] == 2
    assert stc["lost_oracle_survives"] == 1  # seed 0 (the oracle lost seed 2)
    assert stc["lost_fixed_survives"] == 2  # seeds 0 and 2 (fixed lost seed 1)
    assert s["fixed"]["lost_oracle_survives"] == 1
    assert s["fixed_tuned"]["median_ratio"] == pytest.approx(1.15)  # vs oracle_tuned
    assert s["oracle"]["lost"] == 1 and s["oracle"]["lost_oracle_survives"] == 0


class _Traj:
    """A trajectory by hand: 10 samples 1 s apart, step k (cost k + 1) gives k + 1."""

    def __init__(self, change_times: list[float]) -> None:
        self.dt = 1.0
        self.time = np.arange(10.0)
        self.step_cost = np.arange(1.0, 10.0)
        self.change_times = change_times


def test_settled_cost_leaves_out_each_transient_by_hand() -> None:
    # change at 3, skip 2: samples 5..9 remain, made by steps 4..8: 5 + ... + 9.
    assert stress.settled_cost(_Traj([3.0]), skip=2) == 35.0
    # changes at 3 and 6: samples 5, 8, 9 remain (steps 4, 7, 8).
    assert stress.settled_cost(_Traj([3.0, 6.0]), skip=2) == 5.0 + 8.0 + 9.0
    assert stress.settled_cost(_Traj([3.0]), skip=0) == sum(range(3, 10))
    assert math.isnan(stress.settled_cost(_Traj([])))


def test_transient_summary_by_hand() -> None:
    def row(ctrl: str, seed: int, cost: float, settled: float) -> dict:
        return {**_row(ctrl, seed, cost), "settled_cost": settled}

    rows = [
        row("oracle", 0, 100.0, 50.0), row("oracle", 1, 100.0, 50.0),
        row("oracle_delay6", 0, 110.0, 50.0), row("oracle_delay6", 1, 200.0, 50.0),
        row("self_tuning", 0, 121.0, 55.0), row("self_tuning", 1, 230.0, 65.0),
    ]  # fmt: skip
    s = {x["controller"]: x for x in stress_summary.summarize(rows)}["self_tuning"]
    # late ratios 121/110 = 1.1 and 230/200 = 1.15; settled 1.1 and 1.3.
    assert s["late_within_1_2"] == 1.0
    assert (s["worst_late_ratio"], s["worst_late_seed"]) == (pytest.approx(1.15), 1)
    assert (s["worst_settled_ratio"], s["worst_settled_seed"]) == (1.3, 1)
    table = stress_summary.render_transient_table([s])
    assert "| f | self_tuning | 1.3 (1) | 100% | 1.15 (1) | missed | met |" in table


def test_agent_table_by_hand() -> None:
    rows = [_row("oracle", s, 100.0) for s in range(4)]
    for s, cost in enumerate([110.0, 120.0, 100.0, 300.0]):  # ratios 1.1 1.2 1.0 3.0
        rows.append(_row("self_tuning", s, cost, lost=s == 3))
    for s, cost in enumerate([90.0, 130.0, 100.0, 50.0]):  # 0.9 1.3 1.0 0.5
        rows.append(_row("ag_x_seed0", s, cost))
    table = stress_summary.render_agent_table(rows)
    # IQMs: the middle two of four, (1.1 + 1.2) / 2 and (0.9 + 1.0) / 2; P(agent
    # costs less) per episode: 1, 0, a tie (1/2), 1.
    line = next(x for x in table.splitlines() if x.startswith("| f | ag_x |"))
    cells = [c.strip() for c in line.split("|")[1:-1]]
    assert cells[2] == "4" and cells[4] == "1" and cells[6] == "0"
    assert cells[3].startswith("1.15 [") and cells[5].startswith("0.95 [")
    assert cells[7] == f"{(1 + 0 + 0.5 + 1) / 4:.2f}"
    # A second training seed (ratios 1.0): its seeds are the runs of each episode,
    # P per episode the mean over the two runs: 1, 1/2, 1/2, 1.
    rows += [_row("ag_x_seed1", s, 100.0) for s in range(4)]
    line = next(
        x
        for x in stress_summary.render_agent_table(rows).splitlines()
        if x.startswith("| f | ag_x |")
    )
    cells = [c.strip() for c in line.split("|")[1:-1]]
    assert cells[5].startswith("1 [") and cells[7] == f"{3 / 4:.2f}"
    assert stress_summary.render_agent_table(rows[:8]) == ""  # no agent
    apart = [_row("oracle", 9, 100.0), _row("ag_y_seed0", 9, 90.0)]
    assert "ag_y" not in stress_summary.render_agent_table(rows + apart)  # no episode


def _script(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "stress.py"), *args, "--no-progress"],
        cwd=cwd, env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip


def test_resume_writes_no_duplicate_rows(tmp_path: Path) -> None:
    from scripts.stress import main

    argv = ["--seeds", "2", "--families", "noise", "--controllers", "fixed", "oracle",
            "--backend", "serial", "--out", str(tmp_path), "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    log = tmp_path / "results.jsonl"
    lines = log.read_text().splitlines()
    assert len(lines) == 4
    log.write_text(lines[0] + "\n" + lines[1][:20])  # a crash cut the second row
    assert main([*argv, "--resume"]) == 0
    assert main([*argv, "--resume"]) == 0  # nothing left to do: nothing appended
    rows = [json.loads(x) for x in log.read_text().splitlines()]
    keys = [(r["family"], r["controller"], r["seed"]) for r in rows]
    assert len(keys) == len(set(keys)) == 4
    assert rows[0] == json.loads(lines[0])  # the finished row was kept, not rerun


def test_first_seed_runs_unseen_instances(tmp_path: Path) -> None:
    from scripts.stress import main

    argv = ["--seeds", "2", "--first-seed", "7", "--families", "gain_b",
            "--controllers", "oracle", "--backend", "serial", "--out", str(tmp_path),
            "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    rows = [
        json.loads(x) for x in (tmp_path / "results.jsonl").read_text().splitlines()
    ]
    assert sorted(r["seed"] for r in rows) == [7, 8]
    # The same episodes as those seeds of a run from 0 (family + seed -> episode).
    ref = stress.run_stress_job(stress.StressJob("oracle", "gain_b", 8))
    assert (
        next(r for r in rows if r["seed"] == 8)["post_change_cost"]
        == (ref["post_change_cost"])
    )
    assert "Seeds 7-8 of every family" in (tmp_path / "summary.md").read_text()
    with pytest.raises(SystemExit):
        main(["--first-seed", "-1", "--out", str(tmp_path)])


def test_script_end_to_end(tmp_path: Path) -> None:
    doc = tmp_path / "STRESS.md"
    res = _script("--seeds", "2", "--families", "gain_b", "--backend", "process",
                  "--workers", "2", "--out", str(tmp_path), "--doc", str(doc),
                  cwd=tmp_path)  # fmt: skip
    assert res.returncode == 0, res.stderr
    rows = [
        json.loads(x) for x in (tmp_path / "results.jsonl").read_text().splitlines()
    ]
    assert sorted((r["controller"], r["seed"]) for r in rows) == sorted(
        (c, s) for c in stress.DEFAULT_CONTROLLERS for s in (0, 1)
    )
    assert "| gain_b | oracle | 2 | 100% | 100% | 1 | 1 (0) | 0 | 0 | 0 |" in res.stdout
    section = (tmp_path / "summary.md").read_text()
    assert doc.read_text() == (
        f"<!-- BEGIN stress section: arx -->\n{section}"
        "<!-- END stress section: arx -->\n"
    )
    assert section in res.stdout
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert [s["controller"] for s in summary["summary"]] == [
        "fixed",
        "self_tuning",
        "oracle",
        "oracle_delay6",
    ]
    assert summary["provenance"]["versions"]["numpy"] == np.__version__
    for args, message in [
        (["--families", "nope"], "unknown ['nope']"),
        (["--families"], "--families: names nothing; expected some of ['gain_b'"),
        (["--controllers"], "--controllers: names nothing; expected some of ['fixed'"),
        (["--workers", "0"], "--workers must be >= 1, got 0"),
    ]:
        bad = _script(*args, "--out", str(tmp_path / "bad"), cwd=tmp_path)
        assert bad.returncode == 2 and message in bad.stderr, args


def test_self_tuning_robust_is_a_stress_controller_paired_with_the_oracle():
    from baselines.control.self_tuning import SelfTuningController

    assert "self_tuning_robust" in stress.CONTROLLERS
    ctrl = stress.EXTRA_CONTROLLERS["self_tuning_robust"](gym.make("EHA-v0"))
    assert isinstance(ctrl, SelfTuningController)
    assert ctrl.reset_covariance == 100.0 and ctrl.rls.error_clip == 1.0
    rows = [
        {"family": "gain_b", "controller": c, "seed": 0, "post_change_cost": v}
        for c, v in (("self_tuning_robust", 3.0), ("oracle", 2.0))
    ]
    assert stress_summary.ratios(rows) == [1.5, 1.0]


# ------------------------------------------------------------------ rig families
#: docs/PHYSICAL.md's nominal values and each family's documented change, restated.
RIG_CHANGES = {
    "supply_pressure_drop": {"supply_pressure": (4.0e6, 2.5e6)},
    "entrained_air": {"air_fraction": (0.005, 0.10)},
    "seal_wear": {"internal_leakage": (1e-13, 3e-11)},
    "load_mass": {"mass": (100.0, 200.0)},
    "valve_wear": {"lap": (0.0, -0.03), "null_leakage": (5e-13, 5e-12)},
    "pump_flow_loss": {"pump_flow": (6.0e-4, 4.2e-5)},  # 36 -> 2.52 L/min
}


def _rig_change(family: str, seed: int) -> tuple[float, object, float]:
    """Change time, changed parameters and severity, checked against RIG_CHANGES."""
    from dataclasses import fields

    from eha_gym.core.hydraulics import HydraulicParams

    ep = stress.draw_episode(f"rig_{family}", seed)
    assert ep.env_id == "EHA-Physical-v1" and ep.noise_std == 5e-5
    assert ep.schedule is not None
    (t0, p0, r0), (t1, p1, r1) = ep.schedule
    assert (t0, r0, r1) == (0.0, 0.0, 0.0) and p0 == HydraulicParams()
    k = round(t1 / 0.05)
    assert 200 <= k <= 800 and t1 == pytest.approx(k * 0.05, abs=1e-12)
    changed = {f.name for f in fields(p0) if getattr(p0, f.name) != getattr(p1, f.name)}
    assert changed == set(RIG_CHANGES[family])
    severities = {
        (getattr(p1, name) - a) / (b - a)
        for name, (a, b) in RIG_CHANGES[family].items()
    }  # one severity moves every changed field
    s = severities.pop()
    assert all(math.isclose(x, s, rel_tol=1e-9) for x in severities)
    assert ep.severity == pytest.approx(s, rel=1e-9)
    if family == "pump_flow_loss":
        assert s == pytest.approx(1.0, rel=1e-12)
    else:
        assert 0.5 <= s <= 1.0
    return t1, p1, s


@pytest.mark.parametrize("family", list(RIG_CHANGES))
def test_rig_families_draw_the_documented_change(family: str) -> None:
    draws = [_rig_change(family, seed) for seed in SEEDS]
    times = [t for t, _, _ in draws]
    assert 10.0 <= min(times) < 13.0 and 37.0 < max(times) <= 40.0
    if family != "pump_flow_loss":
        sev = [s for _, _, s in draws]
        assert min(sev) < 0.6 and max(sev) > 0.9
    assert stress.draw_episode(f"rig_{family}", 3) == stress.draw_episode(
        f"rig_{family}", 3
    )
    assert stress.RIG_FAMILIES == ("rig", *(f"rig_{f}" for f in RIG_CHANGES))
    assert not set(stress.RIG_FAMILIES) & set(stress.ARX_FAMILIES)


@pytest.mark.parametrize("family", ["rig", *(f"rig_{f}" for f in RIG_CHANGES)])
def test_rig_smoke_the_change_happens_in_the_env(family: str) -> None:
    """2 seeds of each rig family: theta before and after the change, in the env."""
    from dataclasses import replace

    from eha_gym.core.hydraulics import HydraulicParams, model_change, reference_arx

    nominal = reference_arx(HydraulicParams())
    for seed in (0, 1):
        row = stress.run_stress_job(stress.StressJob("oracle", family, seed))
        assert row["error"] is None and not row["lost"]
        if family == "rig":  # the env's own episode: 40 -> 25 bar at 25 s
            t1, s = 25.0, 1.0
            p1 = replace(HydraulicParams(), supply_pressure=2.5e6)
        else:
            t1, p1, s = _rig_change(family.removeprefix("rig_"), seed)
        assert row["change_times"] == [pytest.approx(t1, abs=1e-9)]
        after = np.array(row["plants"][0])
        np.testing.assert_allclose(after, reference_arx(p1), rtol=1e-12)
        moved = model_change(nominal, after)
        # Regression pins (docs/PHYSICAL.md): the full change moves the 1 s step response by
        # 22.9 / 1.4 / 20.3 / 3.9 / 19.0 / 35.1 %; a severity s >= 0.5 by
        # at least a third of that (measured: about s times it, pump excepted)
        full = {"rig": 0.2293, "rig_supply_pressure_drop": 0.2293,
                "rig_entrained_air": 0.0140, "rig_seal_wear": 0.2027,
                "rig_load_mass": 0.0389, "rig_valve_wear": 0.1904,
                "rig_pump_flow_loss": 0.3511}[family]  # fmt: skip
        if s == 1.0:
            assert moved == pytest.approx(full, abs=0.0015), (family, moved)
        elif family != "rig_load_mass":  # 3.9 % at s = 1
            assert full / 3 < moved <= full + 0.0015, (family, s, moved)
        assert row["post_change_cost"] > 0
        assert row["severity"] == pytest.approx(s, rel=1e-9)


def test_rig_controllers_start_from_the_commissioned_rig() -> None:
    """fixed and self-tuning start from the offline model of the nominal rig."""
    from baselines.benchmark.jobs import offline_model

    ep = stress.draw_episode("rig_seal_wear", 0)
    assert stress.design_model(ep) is offline_model("physical_v1")
    assert stress.design_model(stress.draw_episode("gain_b", 0)) is None
    env = stress.make_env(ep)
    ctrl = stress.EXTRA_CONTROLLERS["self_tuning_robust"](env, stress.design_model(ep))
    np.testing.assert_array_equal(ctrl.model.A, offline_model("physical_v1").A)
    assert ctrl.reset_covariance == 100.0


def test_self_tuning_rig_is_the_robust_cusum_preset() -> None:
    from baselines.control.parts import RobustCusum
    from baselines.control.self_tuning import SelfTuningController
    from baselines.estimation.robust_detection import RobustCusumDetector

    assert preset("rig") == {"detector": RobustCusum()}
    ep = stress.draw_episode("rig_entrained_air", 0)
    env = stress.make_env(ep)
    ctrl = stress.EXTRA_CONTROLLERS["self_tuning_rig"](env, stress.design_model(ep))
    assert isinstance(ctrl.detector, RobustCusumDetector)
    assert ctrl.rls.error_clip == 0.2  # the estimator's defaults otherwise
    default = SelfTuningController(stress.design_model(ep), env=env)
    assert not isinstance(default.detector, RobustCusumDetector)
    assert "self_tuning_rig" in stress.CONTROLLERS
    both = stress.EXTRA_CONTROLLERS["self_tuning_rig_mm"](env, stress.design_model(ep))
    assert isinstance(both.detector, RobustCusumDetector)
    assert both.multiple_models is not None and ctrl.multiple_models is None
    assert "self_tuning_rig_mm" in stress.CONTROLLERS


def test_gap_closed_and_against_fixed_by_hand() -> None:
    rows = [
        _row("oracle", 0, 100.0), _row("oracle", 1, 200.0),
        _row("fixed", 0, 120.0), _row("fixed", 1, 260.0),
        _row("self_tuning", 0, 110.0), _row("self_tuning", 1, 265.0),
    ]  # fmt: skip
    s = {x["controller"]: x for x in stress_summary.summarize(rows)}
    stc = s["self_tuning"]  # ratios 1.1, 1.325 (mean 1.2125); fixed 1.2, 1.3 (1.25)
    assert stc["mean_ratio"] == pytest.approx(1.2125)
    assert stc["gap_closed"] == pytest.approx((1.25 - 1.2125) / 0.25)
    assert stc["mean_vs_fixed"] == pytest.approx((110 / 120 + 265 / 260) / 2)
    # seed 1: 265 > 1.01 x max(260, 200); seed 0: 110 < 1.01 x 120.
    assert (stc["worst_vs_fixed_seed"], stc["worse_than_fixed"]) == (1, 1)
    assert stc["fixed_gap"] == pytest.approx(1 - 1 / 1.25)  # 20 % of fixed
    assert s["oracle"]["gap_closed"] == pytest.approx(1.0)
    assert s["fixed"]["gap_closed"] == pytest.approx(0.0)
    table = stress_summary.render_gap_table(stress_summary.summarize(rows))
    assert (
        "| f | self_tuning | 1.212 | 15% | 0.9679 | 1 | 1.019 (1) | missed |" in table
    )
    assert "| f | fixed | 1.25 | 0% | 1 | 0 | 1 (0) |  |  |" in table
    # the oracle no better than fixed (mean ratio 0.95): no gap; 95.5 is within
    # 1.01 x max(95, 100) even though above 1.01 x fixed.
    rows = [_row("oracle", 0, 100.0), _row("fixed", 0, 95.0),
            _row("self_tuning", 0, 95.5)]  # fmt: skip
    stc = {x["controller"]: x for x in stress_summary.summarize(rows)}["self_tuning"]
    assert stc["gap_closed"] is None and stc["worse_than_fixed"] == 0
    assert "| f | self_tuning | 0.955 | - | 1.005 | 0 | 1.005 (0) | met | met |" in (
        stress_summary.render_gap_table(stress_summary.summarize(rows))
    )
    # a gap of 1 % of the fixed cost is below the 2 % that asks for 50 % closed
    rows = [_row("oracle", 0, 99.0), _row("fixed", 0, 100.0),
            _row("self_tuning", 0, 100.0)]  # fmt: skip
    stc = {x["controller"]: x for x in stress_summary.summarize(rows)}["self_tuning"]
    assert stc["gap_closed"] == pytest.approx(0.0)
    assert "| met | met |" in stress_summary.render_gap_table([stc])


def test_doc_sections_replace_their_own(tmp_path: Path) -> None:
    from scripts.stress import parse_args

    write_doc = stress_summary.write_doc_section
    page = tmp_path / "S.md"
    write_doc(str(page), "arx", "A1\n")
    write_doc(str(page), "rig", "R1\n")
    write_doc(str(page), "arx", "A2\n")
    assert page.read_text() == (
        "<!-- BEGIN stress section: arx -->\nA2\n<!-- END stress section: arx -->\n"
        "\n<!-- BEGIN stress section: rig -->\nR1\n<!-- END stress section: rig -->\n"
    )
    with pytest.raises(SystemExit):
        parse_args(["--families", "gain_b", "rig", "--doc", str(page)])
    assert parse_args([]).families == list(stress.ARX_FAMILIES)


def test_rig_fast_controllers_settings() -> None:
    from baselines.estimation.robust_detection import RobustCusumDetector

    ep = stress.draw_episode("rig_load_mass", 0)
    env = stress.make_env(ep)
    for name, mm in (
        ("self_tuning_rig_fast", False),
        ("self_tuning_rig_fast_mm", True),
    ):
        assert name in stress.CONTROLLERS
        ctrl = stress.EXTRA_CONTROLLERS[name](env, stress.design_model(ep))
        assert isinstance(ctrl.detector, RobustCusumDetector)
        assert ctrl.covariance0 == 100.0 and ctrl.reset_covariance == 100.0
        assert ctrl._settings["estimator"].forgetting == 0.98
        assert (ctrl.multiple_models is not None) == mm
        np.testing.assert_array_equal(ctrl.model.A, stress.design_model(ep).A)
        # (the estimator's initial covariance: 100 I)
        np.testing.assert_array_equal(ctrl.rls.covariance, 100.0 * np.eye(6))
