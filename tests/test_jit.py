"""The rig's physics compiled as it is written (eha_gym.core.jit), and as Python.

The reference of the compiled path is the same functions run as Python, in a
process started with ``EHA_GYM_NUMBA=0`` (the choice is made at import). CI
installs numba (the ``test`` extra), so both paths run there.
"""

from __future__ import annotations

import math
import os
import pickle
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from eha_gym.core import hydraulic_physics as physics
from eha_gym.core import hydraulics as hyd
from eha_gym.core import jit

ROOT = Path(__file__).resolve().parents[1]

# What a process records: single-env episodes through stops and failures (a
# supply drop at 2 s; a drift, the constants blended anew at every step; a low
# pressure rating), a vector env of 4 whose episodes end in every way, and
# step_batch with per-row parameters.
EPISODES = """
import pickle, sys
from dataclasses import replace
import numpy as np, gymnasium as gym
import eha_gym
from eha_gym.core import hydraulic_physics as physics, hydraulics as hyd, jit
import numba  # noqa: F401  (importable either way: the variable decides)

assert jit.ENABLED == (sys.argv[2] == "1"), (jit.ENABLED, sys.argv[2])
assert isinstance(physics.step, types.FunctionType) != jit.ENABLED


def flat(info):
    return sorted((k, repr(v)) for k, v in info.items())


def single(steps, seed, **kw):
    env = gym.make("EHA-Physical-v1", **kw)
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    out = [(obs.tolist(), flat(info))]
    for _ in range(steps):
        a = rng.uniform(-1.0, 1.0, size=(1,)).astype(np.float32)
        obs, r, te, tr, info = env.step(a)
        out.append((obs.tolist(), r, te, tr, flat(info)))
        if te or tr:
            obs, info = env.reset()
            out.append((obs.tolist(), flat(info)))
    return out


def vector(steps, n, **kw):
    vec = gym.make_vec(
        "EHA-Physical-v1", num_envs=n, vectorization_mode="vector_entry_point", **kw
    )
    obs, info = vec.reset(seed=7)
    out = [(obs.tolist(), flat(info))]
    rng = np.random.default_rng(1)
    for _ in range(steps):
        a = rng.uniform(-1.5, 1.5, (n, 1)).astype(np.float32)
        obs, r, te, tr, info = vec.step(a)
        out.append((obs.tolist(), r.tolist(), te.tolist(), tr.tolist(), flat(info)))
    return out


P = hyd.HydraulicParams()
V = replace(P, pressure_rating=3.9e6, sensor_resolution=1e-5, sensor_bias=1e-3)
drift = [(0.0, P), (5.0, replace(P, supply_pressure=2.5e6), 10.0)]
Q = replace(P, mass=20.0, static_friction=300.0)
x = np.stack([hyd.initial_state(p) for p in (P, Q, P)])
batches = []
for k in range(60):
    x = hyd.step_batch([P, Q, P], x, [10.0 * math.sin(0.3 * k), -8.0, 9.0])
    batches.append(x.tolist())
res = {
    "change": single(1500, 0, change_time=2.0),
    "drift": single(600, 1, schedule=drift),
    "rating": single(300, 2, schedule=V),
    "vector": vector(100, 4, duration=1.0, position_limit=0.1, schedule=V),
    "batch": batches,
}
pickle.dump(res, open(sys.argv[1], "wb"))
"""


def _episodes(tmp_path: Path, numba: str) -> dict:
    script = tmp_path / "episodes.py"
    script.write_text("import math, types\n" + EPISODES)
    out = tmp_path / f"numba{numba}.pkl"
    env = {**os.environ, jit.ENV_VAR: numba, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run(
        [sys.executable, str(script), str(out), numba],
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr
    with out.open("rb") as f:
        return pickle.load(f)


def test_compiled_episodes_are_the_python_episodes_bit_for_bit(tmp_path):
    """numba (default) and EHA_GYM_NUMBA=0 (Python) give the same bits.

    Every observation, reward, end and info value of single-env episodes (with
    end-stop impacts and overpressure, a drift), of a vector env of 4 and of
    step_batch on per-row parameters. Both call the C library's exp, log, tanh
    and pow: no tolerance.
    """
    pytest.importorskip("numba")
    compiled = _episodes(tmp_path, "1")
    plain = _episodes(tmp_path, "0")
    assert compiled.keys() == plain.keys()
    for key in compiled:
        assert compiled[key] == plain[key], key
    reasons = {
        dict(s[4]).get("termination_reason")
        for run in ("change", "rating")
        for s in compiled[run]
        if len(s) == 5 and s[2]
    }
    assert {"'end_stop_impact'", "'overpressure'"} <= reasons


def test_the_compiled_physics_is_cached_on_disk(tmp_path):
    """A second process loads the machine code (cache hit), compiling nothing."""
    pytest.importorskip("numba")
    code = (
        "import sys\n"
        "from eha_gym.core import hydraulic_physics as physics, hydraulics as hyd\n"
        "p = hyd.HydraulicParams()\n"
        "c, vl = physics.coefficients(p), physics.valve(p)\n"
        "x = tuple(hyd.initial_state(p).tolist())\n"
        "physics.step(c, vl, x, 1.0, 8, 0.05 / 8)\n"
        "s = physics.step.stats\n"
        "print(sum(s.cache_hits.values()), sum(s.cache_misses.values()))\n"
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path), "PYTHONPATH": str(ROOT)}
    env.pop(jit.ENV_VAR, None)
    runs = [
        subprocess.run(
            [sys.executable, "-c", code],
            capture_output=True,
            text=True,
            timeout=600,
            env=env,
            cwd=ROOT,
        )
        for _ in range(2)
    ]
    for r in runs:
        assert r.returncode == 0, r.stderr
    assert runs[0].stdout.split() == ["0", "1"]  # compiled, and written
    assert runs[1].stdout.split() == ["1", "0"]  # loaded
    assert any(tmp_path.rglob("*.nbi"))


def test_rates_are_the_first_four_of_rates_jacobian():
    # Two functions share forces(); the values of the two must agree exactly.
    rng = np.random.default_rng(3)
    p = hyd.HydraulicParams()
    c = physics.coefficients(p)
    for _ in range(300):
        y = float(rng.uniform(-0.001, 0.151))  # into both stops' contacts too
        x = hyd.initial_state(p, min(max(y, 0.0), 0.15))
        args = (
            y,
            float(rng.uniform(-0.5, 0.5)),
            float(x[2] * rng.uniform(0.99, 1.01)),
            float(x[3] * rng.uniform(0.99, 1.01)),
            float(rng.uniform(-1.2, 1.2)),
        )
        assert physics.rates(c, *args) == physics.rates_jacobian(c, *args)[:4]


def test_rows_step_each_row_with_its_own_constants():
    # step_rows: row j is step() of its state with the constants tab[key[j]];
    # rows driven into the stops (contact refinements) and per-row parameters.
    ps = [hyd.HydraulicParams(), hyd.HydraulicParams(mass=20.0, static_friction=300)]
    consts = [(physics.coefficients(p), physics.valve(p)) for p in ps]
    tab = physics.table(consts)
    key = np.array([0, 1, 1, 0, 1], dtype=np.intp)
    x = np.stack([hyd.initial_state(ps[k]) for k in key])
    rng = np.random.default_rng(2)
    h = 0.05 / hyd.DEFAULT_SUBSTEPS
    impacts = 0
    for _ in range(120):
        u = rng.choice([-10.0, 10.0], size=len(key)) * rng.uniform(0.5, 1.0)
        x1, impact, peak, press = hyd.step_rows(tab, key, x, u, 8, h)
        for j, k in enumerate(key.tolist()):
            c, vl = consts[k]
            want = physics.step(c, vl, tuple(x[j].tolist()), float(u[j]), 8, h)
            got = (tuple(x1[j].tolist()), impact[j], peak[j], *press[j].tolist())
            assert got == want, j
        impacts += int(np.count_nonzero(impact > 0.0))
        x = x1
    assert impacts >= 10


def test_a_diverging_row_comes_out_non_finite_when_compiled():
    # Negative oil in a chamber: the log of a negative number. Compiled
    # (error_model="numpy") the row is non-finite, for the vector env's finite
    # test; the other rows are untouched. (As Python, math.log raises.)
    if not jit.ENABLED:
        pytest.skip("numba off: math.log raises ValueError instead")
    p = hyd.HydraulicParams()
    x = np.tile(hyd.initial_state(p), (3, 1))
    x[1, 2] = -x[1, 2]
    tab = physics.table([(physics.coefficients(p), physics.valve(p))])
    key = np.zeros(3, dtype=np.intp)
    x1, *_ = hyd.step_rows(tab, key, x, np.ones(3), hyd.DEFAULT_SUBSTEPS, 0.05 / 8)
    assert not np.isfinite(x1[1, :4]).all()
    assert np.isfinite(x1[[0, 2]]).all() and np.array_equal(x1[0], x1[2])


def test_step_batch_takes_any_leading_shape_and_broadcasts_commands():
    p = hyd.HydraulicParams()
    x = np.tile(hyd.initial_state(p), (2, 3, 1))
    u = np.array([-2.0, 0.0, 3.0])  # broadcast over the first axis
    got = hyd.step_batch(p, x, u)
    assert got.shape == (2, 3, 7)
    for j in range(3):
        single = hyd.HydraulicPlant(p)
        single.step(u[j])
        assert np.array_equal(got[0, j], single.state)
        assert np.array_equal(got[1, j], single.state)


def test_step_batch_names_bad_input():
    hp = hyd.HydraulicParams()
    x0 = np.tile(hyd.initial_state(hp), (2, 1))
    with pytest.raises(ValueError, match=r"x must have shape \(\.\.\., 7\)"):
        hyd.step_batch(hp, np.zeros((3, 5)), np.zeros(3))
    with pytest.raises(ValueError, match="u must be finite"):
        hyd.step_batch(hp, x0, [0.0, math.nan])
    with pytest.raises(ValueError, match="x must be finite"):
        hyd.step_batch(hp, np.full((2, 7), math.inf), [0.0, 0.0])
    with pytest.raises(ValueError, match="substeps must be an integer >= 1"):
        hyd.step_batch(hp, x0, 0.0, substeps=0)
    with pytest.raises(ValueError, match="does not broadcast"):
        hyd.step_batch(hp, x0, np.zeros(3))


def test_njit_is_numba_or_the_function_itself():
    def f(x):
        return 2.0 * x

    g = jit.njit(f)
    assert g(1.5) == 3.0
    if jit.ENABLED:
        numba = pytest.importorskip("numba")
        assert isinstance(g, numba.core.dispatcher.Dispatcher)
        assert type(physics.step._cache).__name__ == "FunctionCache"  # cache=True
    else:
        assert g is f
        assert isinstance(physics.step, types.FunctionType)
