"""eha_gym.core.compiled: the specialiser of the ARX vector kernel and its switch.

(The rig's physics, compiled as written, is tested in tests/test_jit.py.) CI
installs numba (the ``test`` extra), so the compiled path is tested there.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from eha_gym.core import compiled

numba = pytest.importorskip("numba")  # in the test extra: CI runs these


# ------------------------------------------------------------------ specialiser


def _flagged(x, jac):
    if not jac:
        return x
    if isinstance(x, np.ndarray) and x.ndim:
        return x, 3 * x
    return x, 2 * x


def test_specialise_folds_flags_and_tests():
    # the folded copies on the branch taken, whatever the flag passed at run time
    short = compiled.specialise(_flagged, {"jac": False})
    assert short(3.0, True) == 3.0
    batch = "isinstance(x, np.ndarray) and x.ndim"
    scalar = compiled.specialise(_flagged, {"jac": True}, tests={batch: False})
    assert scalar(np.array([1.0]), False)[1].tolist() == [2.0]


def test_specialise_checks_what_it_folds():
    with pytest.raises(ValueError, match=r"no if statement on \['jacobian'\]"):
        compiled.specialise(_flagged, {"jacobian": True})
    with pytest.raises(ValueError, match="no if statement on"):
        compiled.specialise(_flagged, tests={"x.ndim": False})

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
    # numba made unimportable: the numpy path of the ARX vector env, the rig's
    # physics as Python (the same functions).
    code = (
        "import sys; sys.modules['numba'] = None\n"
        "import numpy as np, gymnasium as gym, eha_gym\n"
        "from eha_gym.core import compiled, hydraulics as hyd, jit\n"
        "assert not compiled.available() and not compiled.enabled()\n"
        "assert not jit.ENABLED\n"
        "p = hyd.HydraulicParams(); x = np.tile(hyd.initial_state(p), (2, 1))\n"
        "assert hyd.step_batch(p, x, [1.0, -1.0]).shape == (2, 7)\n"
        "envs = gym.make_vec('EHA-Physical-v1', 2, "
        "vectorization_mode='vector_entry_point')\n"
        "envs.reset(seed=0); envs.step(np.zeros((2, 1), np.float32))\n"
        "arx = gym.make_vec('EHA-v0', 2, vectorization_mode='vector_entry_point')\n"
        "arx.reset(seed=0); arx.step(np.zeros((2, 1), np.float32))\n"
        "assert 'numba' not in sys.modules or sys.modules['numba'] is None\n"
        "print('ok')\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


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
