"""The physical vector env's cases of baselines.benchmark.speed (tiny sizes)."""

from __future__ import annotations

import os

import numpy as np
import pytest

from baselines.benchmark import speed
from eha_gym.core import compiled
from eha_gym.core import hydraulics as hyd

# baselines/benchmark/speed.py (moved in another branch) still measures the retired
# EHA-Physical-v0: its physical rows fail until it lists EHA-Physical-v1 alone.
V0_IN_SPEED = pytest.mark.xfail(
    strict=True, reason="speed.PHYSICAL_MODELS still lists EHA-Physical-v0"
)


@V0_IN_SPEED
@pytest.mark.parametrize("numba", ["1", "0"])
def test_physical_rows_and_their_ratios(numba, monkeypatch):
    # with the compiled kernel (numba, in the test extra) also the numpy kernel's
    # rows; with EHA_GYM_NUMBA=0 only the numpy kernel's, under the plain names
    if numba == "1":
        pytest.importorskip("numba")
    monkeypatch.setenv(compiled.ENV_VAR, numba)
    cfg = speed.SpeedConfig(repeats=1, physical_n_envs=4, physical_steps=10)
    res = speed.Results(echo=False)
    speed.physical_vector(cfg, res)
    names = [r["name"] for r in res.rows]
    extra = " (numpy kernel)"
    want = []
    for single, vec, kernel in (
        ("EHA-Physical-v0", "PhysicalVectorEnv", "physical"),
        ("EHA-Physical-v1", "HydraulicVectorEnv", "hydraulics"),
    ):
        rows = [f"{vec} N=4 random actions", f"{kernel}.step_batch alone (kernel) N=4"]
        want += [f"{single} gym.make random actions", *rows]
        if numba == "1":  # the single env on floats, then the numpy kernel's rows
            want += [f"{single} gym.make random actions{extra}"]
            want += [r + extra for r in rows]
    assert names == want
    if numba == "1":
        got = dict(speed.ratios(res, cfg))
        label = (
            f"HydraulicVectorEnv{extra} / EHA-Physical-v1 single{extra}, N=4, "
            "per env-step"
        )
        assert got[label] == res.get(
            f"HydraulicVectorEnv N=4 random actions{extra}"
        ) / res.get(f"EHA-Physical-v1 gym.make random actions{extra}")
        label = (
            f"PhysicalVectorEnv / EHA-Physical-v0 single on floats{extra}, N=4, "
            "per env-step"
        )
        assert got[label] == res.get("PhysicalVectorEnv N=4 random actions") / (
            res.get(f"EHA-Physical-v0 gym.make random actions{extra}")
        )
    assert os.environ[compiled.ENV_VAR] == numba  # restored
    assert all(r["median"] > 0 for r in res.rows)
    got = dict(speed.ratios(res, cfg))
    single = res.get("EHA-Physical-v0 gym.make random actions")
    vec = res.get("PhysicalVectorEnv N=4 random actions")
    assert got["PhysicalVectorEnv / EHA-Physical-v0 single, N=4, per env-step"] == (
        vec / single
    )
    assert (
        "physical.step_batch alone (kernel) / EHA-Physical-v0 single, N=4, "
        "per env-step" in got
    )
    single1 = res.get("EHA-Physical-v1 gym.make random actions")
    vec1 = res.get("HydraulicVectorEnv N=4 random actions")
    assert got["HydraulicVectorEnv / EHA-Physical-v1 single, N=4, per env-step"] == (
        vec1 / single1
    )
    assert (
        "hydraulics.step_batch alone (kernel) / EHA-Physical-v1 single, N=4, "
        "per env-step" in got
    )


@V0_IN_SPEED  # (its _StepBatchOnly imports the v0 module)
def test_v1_kernel_floor_steps_the_v1_rigs():
    kernel = speed._StepBatchOnly(2, "v1")
    kernel.reset()
    a = np.array([[0.5], [-1.0]], np.float32)
    p = hyd.HydraulicParams()
    want = hyd.step_batch(p, np.tile(hyd.initial_state(p), (2, 1)), [5.0, -10.0])
    np.testing.assert_array_equal(kernel.step(a), want)


def test_numpy_kernel_rows_run_with_the_compiled_kernel_off(monkeypatch):
    monkeypatch.setenv(compiled.ENV_VAR, "1")
    seen = []
    run = speed._numpy_kernel(lambda: seen.append(compiled.enabled()) or 1.0)
    assert run() == 1.0 and seen == [False]
    assert os.environ[compiled.ENV_VAR] == "1"
    monkeypatch.delenv(compiled.ENV_VAR)
    run()
    assert compiled.ENV_VAR not in os.environ
