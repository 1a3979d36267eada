"""The rig's cases of benchmarks.speed (tiny sizes)."""

from __future__ import annotations

import numpy as np

from benchmarks import speed
from eha_gym.core import hydraulics as hyd


def test_physical_rows_and_their_ratios():
    cfg = speed.SpeedConfig(repeats=1, physical_n_envs=4, physical_steps=10)
    res = speed.Results(echo=False)
    speed.physical_vector(cfg, res)
    names = [r["name"] for r in res.rows]
    assert names == [
        "EHA-Physical-v1 gym.make random actions",
        "HydraulicVectorEnv N=4 random actions",
        "hydraulics.step_batch alone (kernel) N=4",
    ]
    assert all(r["median"] > 0 for r in res.rows)
    got = dict(speed.ratios(res, cfg))
    single = res.get("EHA-Physical-v1 gym.make random actions")
    vec = res.get("HydraulicVectorEnv N=4 random actions")
    assert got["HydraulicVectorEnv / EHA-Physical-v1 single, N=4, per env-step"] == (
        vec / single
    )
    assert (
        "hydraulics.step_batch alone (kernel) / EHA-Physical-v1 single, N=4, "
        "per env-step" in got
    )


def test_kernel_floor_steps_the_rigs():
    kernel = speed._StepBatchOnly(2)
    kernel.reset()
    a = np.array([[0.5], [-1.0]], np.float32)
    p = hyd.HydraulicParams()
    want = hyd.step_batch(p, np.tile(hyd.initial_state(p), (2, 1)), [5.0, -10.0])
    np.testing.assert_array_equal(kernel.step(a), want)
