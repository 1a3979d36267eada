"""The random-action cases of benchmarks.speed (tiny sizes)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from benchmarks.speed import (
    Results,
    SpeedConfig,
    draw_actions,
    ratios,
    single_envs_random,
    vector_envs,
)


def test_drawn_actions_are_seeded_and_inside_the_space():
    box = gym.spaces.Box(-2.0, 3.0, (1,), np.float32)
    drawn = draw_actions(box, 500)
    assert isinstance(drawn, list) and len(drawn) == 500  # one object a step
    a, b = np.asarray(drawn), np.asarray(draw_actions(box, 500))
    np.testing.assert_array_equal(a, b)
    assert a.shape == (500, 1) and a.dtype == np.float32
    assert a.min() >= -2.0 and a.max() <= 3.0 and a.std() > 1.0  # uniform: ~1.44
    d = draw_actions(gym.spaces.Discrete(2), 400)
    assert set(d) == {0, 1} and 150 < sum(d) < 250


def test_random_action_rows_and_their_ratios():
    cfg = SpeedConfig(repeats=1, single_steps=60, n_envs=8, vector_steps=5)
    res = Results(echo=False)
    single_envs_random(cfg, res)
    vector_envs(cfg, res)
    names = [r["name"] for r in res.rows]
    assert names == [
        "EHA-v0 gym.make random actions",
        "CartPole-v1 gym.make random actions",
        "EHAVectorEnv N=8 random actions",
        "EHAVectorEnv float32 observations N=8 random actions",
        "CartPoleVectorEnv N=8 random actions",
        "observation unwritten (floor) N=8 random actions",
    ]
    assert all(r["median"] > 0 for r in res.rows)
    got = dict(ratios(res, cfg))
    want = res.get("EHAVectorEnv N=8 random actions") / res.get(
        "CartPoleVectorEnv N=8 random actions"
    )
    assert got["EHAVectorEnv / CartPoleVectorEnv, N=8, random actions"] == want
