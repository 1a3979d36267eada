"""The compiled (numba) kernels of the physical rigs, and the numpy fallback.

References are independent of the compiled code: the single plants, stepping the
physics on Python floats (``MATH``) one rig at a time, and the numpy kernels. CI
installs numba (the ``test`` extra), so the compiled path is tested there; the
numpy path is forced with ``EHA_GYM_NUMBA=0``.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from eha_gym.core import compiled
from eha_gym.core import hydraulics as hyd
from eha_gym.core.rig import MATH

numba = pytest.importorskip("numba")  # in the test extra: CI runs these


@pytest.fixture
def use_numba(monkeypatch):
    monkeypatch.setenv(compiled.ENV_VAR, "1")
    assert compiled.enabled()


@pytest.fixture
def use_numpy(monkeypatch):
    monkeypatch.setenv(compiled.ENV_VAR, "0")
    assert not compiled.enabled()


def _held_commands(seed, n_steps, n_rows, volts=10.0):
    """Random commands in +-volts held 1-6 samples: the rods reach the stops."""
    rng = np.random.default_rng(seed)
    out = np.empty((n_steps, n_rows))
    for j in range(n_rows):
        k = 0
        while k < n_steps:
            hold = int(rng.integers(1, 7))
            out[k : k + hold, j] = rng.uniform(-volts, volts)
            k += hold
    return out


# ------------------------------------------------------------------ specialiser


def _v1_rates_args(rng):
    p = hyd.HydraulicParams()
    x = hyd.initial_state(p, float(rng.uniform(0.0, 0.15)))
    return (
        hyd._coeffs(p),
        MATH,
        float(x[0]),
        float(rng.uniform(-0.5, 0.5)),
        float(x[2] * rng.uniform(0.999, 1.001)),
        float(x[3] * rng.uniform(0.999, 1.001)),
        float(rng.uniform(-1.0, 1.0)),
    )


def test_specialised_rates_equal_the_original_on_floats():
    module, make_args = hyd, _v1_rates_args
    rng = np.random.default_rng(3)
    fold = {v: compiled.specialise(module._rates, {"jac": v}) for v in (True, False)}
    lengths = set()
    for _ in range(200):
        args = make_args(rng)
        for v in (True, False):
            want = module._rates(*args, v)
            got = fold[v](*args, v)
            assert got == want
            # the flag is folded: the other branch is gone whatever it is passed
            assert len(fold[v](*args, not v)) == len(want)
            lengths.add((v, len(want)))
    assert lengths == {(True, 8), (False, 4)}


def test_specialised_v1_period_is_the_float_path():
    # The batch-only branch folded to False is the single plant's own path: equal
    # on floats, from states driven into the stops (contact refinements).
    p = hyd.HydraulicParams()
    c, vl = hyd._coeffs(p), hyd._valve(p)
    test = "isinstance(enter, np.ndarray) and enter.ndim"
    period = compiled.specialise(hyd._period, tests={test: False})
    h = 0.05 / hyd.DEFAULT_SUBSTEPS
    state = tuple(float(e) for e in hyd.initial_state(p))
    impacts = 0
    for u in _held_commands(0, 120, 1)[:, 0]:
        want = hyd._period(c, vl, MATH, state, float(u), hyd.DEFAULT_SUBSTEPS, h)
        got = period(c, vl, MATH, state, float(u), hyd.DEFAULT_SUBSTEPS, h)
        assert got == want
        impacts += want[1] > 0.0
        state = want[0]
    assert impacts >= 2


def test_specialise_checks_what_it_folds():
    with pytest.raises(ValueError, match=r"no if statement on \['jacobian'\]"):
        compiled.specialise(hyd._rates, {"jacobian": True})
    with pytest.raises(ValueError, match="no if statement on"):
        compiled.specialise(hyd._period, tests={"enter.ndim": False})

    def outer():
        k = 2.0

        def inner(x):
            return k * x

        return inner

    with pytest.raises(ValueError, match="closure"):
        compiled.specialise(outer())


def _fifth(x):
    return x**5


def test_integer_exponents_compile_as_cpython_computes_them():
    # CPython: float ** int is pow(x, 5.0); numba's own x ** 5 multiplies.
    xs = np.random.default_rng(0).uniform(0.1, 10.0, 20000).tolist()
    want = [x**5 for x in xs]
    fifth = numba.njit(compiled.rebind(_fifth, {}))
    assert [fifth(x) for x in xs] == want
    plain = numba.njit(_fifth)
    assert sum(plain(x) != w for x, w in zip(xs, want, strict=True)) > 100


# ------------------------------------------------------------------ kernels


def test_v1_compiled_kernel_is_the_float_period_bit_for_bit(use_numba):
    # step_rows on the compiled kernel, rows with their own coefficients, against
    # the single plant's _period on floats and its pressure law (_check_failure's
    # expressions): state, impact speed, peak pressure, end pressures, exactly.
    p = hyd.HydraulicParams()
    q = replace(p, mass=20.0, static_friction=300.0)
    params = [p, q, p, q, p, q, p]
    n = len(params)
    consts = [(hyd._coeffs(r), hyd._valve(r)) for r in params]
    c = hyd._C(*np.array([k[0] for k in consts]).T)
    vl = hyd._Valve(*np.array([k[1] for k in consts]).T)
    h = 0.05 / hyd.DEFAULT_SUBSTEPS
    x = np.stack([hyd.initial_state(r) for r in params])
    cmds = _held_commands(2, 200, n)
    impacts = 0
    for k in range(len(cmds)):
        x1, impact, peak, press = hyd.step_rows(
            c, vl, x, cmds[k], hyd.DEFAULT_SUBSTEPS, h
        )
        for i, (ci, vi) in enumerate(consts):
            st = tuple(float(e) for e in x[i])
            want, imp, pk = hyd._period(
                ci, vi, MATH, st, float(cmds[k, i]), hyd.DEFAULT_SUBSTEPS, h
            )
            assert tuple(x1[i]) == want, (k, i)
            assert (impact[i], peak[i]) == (imp, pk), (k, i)
            y = want[0]
            pa = hyd._pressure(ci, MATH, want[2], ci.V0a + ci.Aa * y)[0]
            pb = hyd._pressure(ci, MATH, want[3], ci.V0b + ci.Ab * (ci.L - y))[0]
            assert tuple(press[i]) == (pa, pb), (k, i)
        impacts += int(np.count_nonzero(impact > 0.0))
        x = x1
    assert impacts >= 10  # contact refinements on the compiled path


def test_compiled_and_numpy_kernels_agree(monkeypatch):
    mod, p = hyd, hyd.HydraulicParams()
    x0 = np.tile(mod.initial_state(p), (16, 1))
    cmds = _held_commands(4, 40, 16)
    runs = {}
    for flag in ("0", "1"):
        monkeypatch.setenv(compiled.ENV_VAR, flag)
        x, xs = x0, []
        for u in cmds:
            x = mod.step_batch(p, x, u)
            xs.append(x)
        runs[flag] = np.array(xs)
    scale = np.array([0.15, 1.0, 1e7, 1e7, 1.0, 1.0, 0.15])
    scale[2:4] = x0[0, 2:4]  # oil volumes, m^3
    # Worst difference per step, relative to each state's scale. Measured:
    # <= 3.2e-15 over the first 8, then the ~1 ulp differences of numpy's
    # exp/log/tanh grow ~10x per step through a stop contact and the friction's
    # stick phase, to 1.3e-8 (of 1 m/s) at step 12.
    worst = (np.abs(runs["1"] - runs["0"]) / scale).max(axis=(1, 2))
    assert worst[:8].max() <= 1e-13 and worst.max() <= 1e-6, worst
    assert not np.array_equal(runs["1"], runs["0"])  # two arithmetics indeed


def test_bad_input_keeps_its_errors_on_the_compiled_path(use_numba):
    hp = hyd.HydraulicParams()
    with pytest.raises(ValueError, match=r"x must have shape \(\.\.\., 7\)"):
        hyd.step_batch(hp, np.zeros((3, 5)), np.zeros(3))
    with pytest.raises(ValueError, match="u must be finite"):
        hyd.step_batch(hp, np.tile(hyd.initial_state(hp), (2, 1)), [0.0, math.nan])
    with pytest.raises(ValueError, match="x must be finite"):
        hyd.step_batch(hp, np.full((2, 7), math.inf), [0.0, 0.0])
    with pytest.raises(ValueError, match="substeps must be an integer >= 1"):
        hyd.step_batch(hp, np.tile(hyd.initial_state(hp), (2, 1)), 0.0, substeps=0)
    with pytest.raises(ValueError, match="does not broadcast"):
        hyd.step_batch(hp, np.tile(hyd.initial_state(hp), (2, 1)), np.zeros(3))


def test_any_leading_shape_and_broadcast_commands(use_numba):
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


@pytest.mark.parametrize("flag", ["0", "1"])
def test_a_diverging_row_comes_out_non_finite(flag, monkeypatch):
    # Negative oil in a chamber: log of a negative number. Neither kernel raises;
    # the row is non-finite (the vector env's finite test ends it), the others
    # are untouched.
    monkeypatch.setenv(compiled.ENV_VAR, flag)
    p = hyd.HydraulicParams()
    x = np.tile(hyd.initial_state(p), (3, 1))
    x[1, 2] = -x[1, 2]
    c, vl = hyd._coeffs(p), hyd._valve(p)
    x1, impact, peak, press = hyd.step_rows(
        c, vl, x, np.array([1.0, 1.0, 1.0]), hyd.DEFAULT_SUBSTEPS, 0.05 / 8
    )
    assert not np.isfinite(x1[1, :4]).all()
    assert np.isfinite(x1[[0, 2]]).all() and np.array_equal(x1[0], x1[2])


# ------------------------------------------------------------------ switch


def test_env_var_selects_the_kernel(monkeypatch):
    monkeypatch.delenv(compiled.ENV_VAR, raising=False)
    assert compiled.enabled()
    for off in ("0", " 0 "):
        monkeypatch.setenv(compiled.ENV_VAR, off)
        assert not compiled.enabled()
    monkeypatch.setenv(compiled.ENV_VAR, "1")
    assert compiled.enabled()


def test_core_works_without_numba():
    # numba made unimportable: the numpy kernels, the same physics.
    code = (
        "import sys; sys.modules['numba'] = None\n"
        "import numpy as np, gymnasium as gym, eha_gym\n"
        "from eha_gym.core import compiled, hydraulics as hyd\n"
        "assert not compiled.available() and not compiled.enabled()\n"
        "p = hyd.HydraulicParams(); x = np.tile(hyd.initial_state(p), (2, 1))\n"
        "assert hyd.step_batch(p, x, [1.0, -1.0]).shape == (2, 7)\n"
        "envs = gym.make_vec('EHA-Physical-v1', 2, "
        "vectorization_mode='vector_entry_point')\n"
        "envs.reset(seed=0); envs.step(np.zeros((2, 1), np.float32))\n"
        "assert 'numba' not in sys.modules or sys.modules['numba'] is None\n"
        "print('ok')\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


# ------------------------------------------------------------------ single plants


def _env_episodes(env_id: str, seed: int, steps: int, numba: bool, **kw):
    """Observations, rewards, ends and plant info of ``steps`` random actions."""
    import gymnasium as gym

    import eha_gym  # noqa: F401

    with compiled.kernels(numba):
        env = gym.make(env_id, **kw)
        rng = np.random.default_rng(seed)
        obs, _ = env.reset(seed=seed)
        out: list = [obs.tolist()]
        for _ in range(steps):
            a = rng.uniform(-1.0, 1.0, size=(1,)).astype(np.float32)
            obs, r, te, tr, info = env.step(a)
            keys = ("position", "velocity", "pressure_a", "termination_reason")
            out.append((obs.tolist(), r, te, tr, [info.get(key) for key in keys]))
            if te or tr:
                obs, _ = env.reset()
                out.append(obs.tolist())
        return out


@pytest.mark.parametrize(
    "env_id, kw",
    [
        # its supply drop, at 2 s: random actions end v1 episodes within ~5 s
        ("EHA-Physical-v1", {"change_time": 2.0}),
        # a drift: the constants blended anew at every step of the ramp
        (
            "EHA-Physical-v1",
            {
                "schedule": [
                    (0.0, hyd.HydraulicParams()),
                    (5.0, replace(hyd.HydraulicParams(), supply_pressure=2.5e6), 10.0),
                ]
            },
        ),
    ],
)
def test_single_env_on_the_compiled_kernel_is_the_float_env_bit_for_bit(env_id, kw):
    """The single rigs step compiled where numba is there: the same episodes.

    Random actions (the v1 rod hits its stops hard: end-stop impacts and
    overpressure end episodes), 1500 steps with resets, against the same env with
    ``EHA_GYM_NUMBA=0`` (``_period`` on Python floats): every observation, reward,
    end and plant info value equal.
    """
    pytest.importorskip("numba")
    compiled_run = _env_episodes(env_id, 0, 1500, True, **kw)
    float_run = _env_episodes(env_id, 0, 1500, False, **kw)
    assert compiled_run == float_run
    if env_id.endswith("v1") and "change_time" in kw:
        reasons = {s[4][3] for s in compiled_run if isinstance(s, tuple) and s[2]}
        assert {"end_stop_impact", "overpressure"} <= reasons


def test_kernels_sets_the_variable_for_the_block_and_restores_it(monkeypatch):
    monkeypatch.delenv(compiled.ENV_VAR, raising=False)
    with compiled.kernels(False):
        assert os.environ[compiled.ENV_VAR] == "0" and not compiled.enabled()
    assert compiled.ENV_VAR not in os.environ  # unset again
    monkeypatch.setenv(compiled.ENV_VAR, "0")
    with pytest.raises(RuntimeError), compiled.kernels(True):
        assert compiled.enabled()
        raise RuntimeError  # restored on the way out of an error too
    assert os.environ[compiled.ENV_VAR] == "0"


def test_kernels_refuses_a_non_bool():
    with pytest.raises(ValueError, match="takes True or False, got '0'"):
        with compiled.kernels("0"):  # type: ignore[arg-type]
            pass
