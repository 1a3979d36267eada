"""benchmarks.speed: the floor computes what it claims; ratios; the CLI."""

from __future__ import annotations

import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from benchmarks import speed

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def test_unwritten_observation_floor_steps_the_env_but_not_its_observation():
    """The floor's step is EHA-v0's vector step (rewards, flags, info the same bits)
    with an observation of the right shape and dtype that is never written."""
    real = gym.make_vec("EHA-v0", num_envs=6, vectorization_mode="vector_entry_point")
    floor = speed.unwritten_observation_env(6)
    real.reset(seed=2)
    floor.reset(seed=2)
    rng = np.random.default_rng(2)
    for _ in range(80):  # random actions: terminations and autoresets
        a = rng.uniform(-1, 1, (6, 1)).astype(np.float32)
        got, want = floor.step(a), real.step(a)
        assert got[0].shape == want[0].shape and got[0].dtype == want[0].dtype
        for g, w in zip(got[1:4], want[1:4], strict=True):
            assert g.tobytes() == w.tobytes()
        assert got[4]["position"].tobytes() == want[4]["position"].tobytes()


def test_ratios_use_medians_and_skip_missing_parts():
    cfg = speed.SpeedConfig(n_envs=64)
    res = speed.Results(echo=False)
    res.add("g", "EHA-v0 gym.make random actions", "steps/s", [3.0, 9.0, 6.0])
    res.add("g", "CartPole-v1 gym.make random actions", "steps/s", [2.0, 2.0, 4.0])
    res.add("g", "EHAVectorEnv N=64 random actions", "env-steps/s", [10.0])
    got = dict(speed.ratios(res, cfg))
    assert got == {"EHA-v0 / CartPole-v1, single, random actions": 6.0 / 2.0}
    text = speed.table(res, list(got.items()))
    assert "| g | EHA-v0 gym.make random actions | 6 | 3 | 9 | steps/s |" in text
    assert "| EHA-v0 / CartPole-v1, single, random actions | 3 |" in text


def test_quick_and_bad_arguments(capsys):
    from scripts import speed as script

    a = script.parse_args(["--quick"])
    assert a.repeats == 3 and a.n_envs <= 1024 and a.no_ppo and a.no_benchmark
    with pytest.raises(SystemExit):
        script.parse_args(["--repeats", "0"])
    assert "--repeats must be >= 1, got 0" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        script.parse_args(["--single-steps", "0"])
    assert "--single-steps must be >= 1, got 0" in capsys.readouterr().err


def test_ppo_env_share_sees_a_slow_env():
    """The env-step share of learn() is large when the env step is made slow."""
    import time as _time

    import gymnasium as gym
    from stable_baselines3.common.env_util import make_vec_env

    from benchmarks import speed

    class Slow(gym.Wrapper):
        def step(self, action):
            _time.sleep(0.004)
            return self.env.step(action)

    def make():
        return make_vec_env("EHA-v0", n_envs=2, seed=0, wrapper_class=Slow)

    shares: list[float] = []
    rate = speed._ppo_rate(make, 256, 128, shares)()
    assert rate > 0 and len(shares) == 1 and 0.0 < shares[0] < 100.0
    # The env seconds it counted hold the 128 steps' sleeps (256 steps of 2 envs).
    wall = 256 / rate
    assert shares[0] / 100 * wall >= 128 * 0.004
