"""EHAVectorEnv's contract where a caller keeps, writes or weakly references what a
step returned, and under a time limit.

The step reuses its terminated indices (the envs a next-step autoreset resets never
count) as the next step's reset indices. The references here are independent of
that: the reason a terminated env has (``"position_limit"`` where ``terminated``,
None elsewhere, read off the returned flags), ``SyncVectorEnv`` of single envs
(TimeLimit-wrapped for ``max_episode_steps``) and what a step returned, kept.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

MODES = [AutoresetMode.NEXT_STEP]
N = 16


def _make(mode, **kwargs):
    kwargs.setdefault("position_limit", 0.05)
    return gym.make_vec(
        "EHA-v0",
        num_envs=N,
        vectorization_mode="vector_entry_point",
        autoreset_mode=mode,
        **kwargs,
    )


def _reason(info, mode):
    """The step's termination_reason array, or None."""
    return info.get("termination_reason")


def _want(terminated):
    return ["position_limit" if t else None for t in terminated.tolist()]


@pytest.mark.parametrize("mode", MODES)
def test_a_reason_array_the_caller_wrote_and_dropped_leaks_into_no_later_step(
    mode,
):
    """A caller that fills the None entries of its termination_reason (for logging,
    say) and drops it must not see those entries in a later step's array: every
    step's reasons are "position_limit" exactly where an env terminated, None
    elsewhere (as fresh arrays, and SyncVectorEnv, give)."""
    envs = _make(mode)
    envs.reset(seed=1)
    rng = np.random.default_rng(1)
    checked = 0
    for t in range(120):
        _, _, terminated, _, info = envs.step(
            rng.uniform(-1, 1, (N, 1)).astype(np.float32)
        )
        reason = _reason(info, mode)
        if reason is None:
            assert not terminated.any(), t
            continue
        assert reason.tolist() == _want(terminated), (
            f"step {t}: termination_reason {reason.tolist()}, allowed only "
            f"{_want(terminated)} (terminated {terminated.tolist()})"
        )
        checked += 1
        reason[reason == None] = "none"  # noqa: E711 (the caller's own array)
        del info, reason
    assert checked > 50


def test_a_caller_clearing_its_terminated_array_changes_no_autoreset():
    """The returned ``terminated`` is the caller's: clearing it in place (a wrapper
    that masks terminations, say) must not change which envs the next step resets.
    SyncVectorEnv of single envs, whose autoreset mask is its own, is the
    reference; both envs get the same actions and the same writes."""
    n = 6
    kwargs = dict(duration=2.0, position_limit=0.05)
    vec = gym.make_vec(
        "EHA-v0", num_envs=n, vectorization_mode="vector_entry_point", **kwargs
    )
    sync = SyncVectorEnv(
        [lambda: gym.make("EHA-v0", disable_env_checker=True, **kwargs)] * n,
        autoreset_mode=AutoresetMode.NEXT_STEP,
    )
    np.testing.assert_array_equal(vec.reset(seed=0)[0], sync.reset(seed=0)[0])
    rng = np.random.default_rng(0)
    ends = 0
    for t in range(60):
        a = rng.uniform(-1, 1, (n, 1)).astype(np.float32)
        got, want = vec.step(a), sync.step(a)
        for j, name in enumerate(("obs", "reward", "terminated", "truncated")):
            np.testing.assert_array_equal(
                got[j], want[j], err_msg=f"{name} at step {t} (SyncVectorEnv's)"
            )
        ends += int(want[2].sum())
        got[2][:] = False
        want[2][:] = False
    assert ends >= n


@pytest.mark.parametrize("mode", MODES)
def test_termination_on_the_time_limit_step_is_truncated_too_as_time_limit_does(
    mode,
):
    """max_episode_steps has "the semantics of gymnasium.wrappers.TimeLimit": an
    env that terminates on the step its time limit is reached is also truncated
    (TimeLimit sets truncated from the step count alone), as SyncVectorEnv of
    gym.make(..., max_episode_steps=3) gives. Env 0 terminates at step 3 (0.2 of
    full command against a 0.05 m bound), the others never do."""
    n, limit = 3, 3
    kwargs = dict(duration=2.0, position_limit=0.05, max_episode_steps=limit)
    vec = gym.make_vec(
        "EHA-v0",
        num_envs=n,
        vectorization_mode="vector_entry_point",
        autoreset_mode=mode,
        **kwargs,
    )
    sync = SyncVectorEnv(
        [lambda: gym.make("EHA-v0", disable_env_checker=True, **kwargs)] * n,
        autoreset_mode=mode,
    )
    vec.reset(seed=0)
    sync.reset(seed=0)
    a = np.zeros((n, 1), np.float32)
    a[0] = 0.2
    for t in range(1, limit + 1):
        got, want = vec.step(a), sync.step(a)
        for j, name in ((2, "terminated"), (3, "truncated")):
            assert got[j].tolist() == want[j].tolist(), (
                f"step {t}: {name} {got[j].tolist()}, SyncVectorEnv's (TimeLimit) "
                f"{want[j].tolist()}"
            )
    assert want[2].tolist() == [True, False, False]  # the case is the one meant
    assert want[3].tolist() == [True, True, True]


# ------------------------------------------------------------ scenarios that hold
def test_hydraulic_env_reasons_exact_and_kept_arrays_never_written_again():
    """EHA-Physical-v1 (its own reasons: end-stop impacts written over the
    base class's array): full command drives every rod into its stop again and again;
    the reasons kept from every other termination are as returned at the end."""
    envs = gym.make_vec(
        "EHA-Physical-v1", num_envs=4, vectorization_mode="vector_entry_point"
    )
    envs.reset(seed=0)
    kept, seen = [], 0
    for t in range(80):
        a = np.full((4, 1), 1.0 if (t // 7) % 2 == 0 else -1.0, np.float32)
        _, _, terminated, _, info = envs.step(a)
        reason = info.get("termination_reason")
        if reason is None:
            continue
        seen += 1
        values = reason.tolist()
        assert all(
            (v is not None) == bool(x) for v, x in zip(values, terminated, strict=True)
        ), (t, values, terminated)
        if seen % 2:
            kept.append((reason, values))
        del info, reason
    assert seen >= 4
    assert any("end_stop_impact" in v for _, v in kept)
    for arr, values in kept:
        assert arr.tolist() == values


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("limit", [1, 7, 23])
def test_random_actions_under_a_time_limit_match_sync_vector_env(mode, limit):
    """max_episode_steps below the episode's 40 steps, random saturating actions
    (terminations on and off the time-limit step, autoresets), against
    SyncVectorEnv of gym.make(..., max_episode_steps=limit) (TimeLimit)."""
    from test_vector_env import _compare_with_sync

    kwargs = dict(
        duration=2.0, change_time=1.0, position_limit=0.08, max_episode_steps=limit
    )
    ends, _, _ = _compare_with_sync("EHA-v0", kwargs, mode, steps=120)
    assert ends >= 120 // limit
