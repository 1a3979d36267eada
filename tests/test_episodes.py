"""The RL protocol's episodes: validation (model selection) is never a test episode.

Episode identity is judged on what the env does, not on the options' names: a
fixed scripted controller (the paper's pole placement) runs every validation and
every test episode; two episodes are the same when their reference and true-plant
trajectories coincide, and a validation episode that repeated a test episode would
also give the same cost.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import eha_gym  # noqa: F401
from baselines.control.fixed import FixedPolePlacementController
from baselines.evaluation import Trajectory, rollout
from baselines.rl.episodes import Episode, held_out_episodes, validation_episodes
from baselines.rl.training import TrainConfig

#: The paper's fixed controller on the paper episode (seed 0), as test_rl pins it.
PAPER_FIXED_COST = 711.75


def _run(env_id: str, episodes: list[Episode]) -> list[Trajectory]:
    env = gym.make(env_id)
    ctrl = FixedPolePlacementController(env=env)
    out = [rollout(env, ctrl, seed=e.seed, options=e.options) for e in episodes]
    env.close()
    return out


def _same(a: Trajectory, b: Trajectory) -> bool:
    """The same episode: same reference and same true plant over the whole run."""
    return (
        a.reference.shape == b.reference.shape
        and np.array_equal(a.reference, b.reference)
        and np.array_equal(a.theta_true, b.theta_true)
    )


@pytest.mark.parametrize("env_id", ["EHA-v0", "EHA-Random-v0"])
def test_validation_episodes_are_no_test_episode(env_id: str) -> None:
    # The default of training (TrainConfig's 5 episodes; the sweep takes 3 of them).
    val = TrainConfig(env_id=env_id).validation_episodes()
    assert len(val) == 5
    test = held_out_episodes(env_id)
    vt, tt = _run(env_id, val), _run(env_id, test)
    for i, v in enumerate(vt):
        for j, t in enumerate(tt):
            assert not _same(v, t), (val[i], test[j])
            assert abs(v.cost - t.cost) > 1e-6 * t.cost, (val[i], test[j])
    # The test episodes are distinct episodes too (none counted twice).
    for j, t in enumerate(tt):
        assert not any(_same(t, u) for u in tt[:j]), test[j]
    # And so are the validation episodes.
    for i, v in enumerate(vt):
        assert not any(_same(v, u) for u in vt[:i]), val[i]


def test_first_test_episode_is_the_paper_episode() -> None:
    (paper,) = _run("EHA-v0", held_out_episodes("EHA-v0")[:1])
    assert paper.cost == pytest.approx(PAPER_FIXED_COST, abs=0.01)


def test_held_out_references_are_the_documented_ones() -> None:
    test = held_out_episodes("EHA-v0")
    assert len(test) == 13
    trajs = _run("EHA-v0", test[:4])
    # Square waves of 4 s and 7 s: the reference switches every 40 and 70 samples
    # (dt = 0.05 s), between the paper's levels 10 and 50 mm.
    for traj, half in zip(trajs[1:3], (40, 70), strict=True):
        r = traj.reference[:-1]
        switches = np.flatnonzero(np.diff(r)) + 1
        assert switches[:3].tolist() == [half, 2 * half, 3 * half]
        assert set(np.round(r, 6)) == {0.01, 0.05}
    # Random steps: more than two levels, inside the paper's range.
    r = trajs[3].reference
    assert len(set(r)) > 2 and r.min() >= 0.01 and r.max() <= 0.05
    # EHA-Random-v0: seeds 0-49 with the env's own reference.
    rand = held_out_episodes("EHA-Random-v0")
    assert [e.seed for e in rand] == list(range(50))
    assert all(e.options is None for e in rand)


def test_episode_json_round_trip() -> None:
    for e in validation_episodes("EHA-v0", 4) + held_out_episodes("EHA-v0"):
        assert Episode.from_dict(e.as_dict()) == e


def test_bad_episode_requests_name_the_value() -> None:
    with pytest.raises(ValueError, match=r"must lie in \[1, 100\], got 0"):
        validation_episodes("EHA-v0", 0)
    with pytest.raises(ValueError, match="unknown env id 'EHA-v9'"):
        held_out_episodes("EHA-v9")
