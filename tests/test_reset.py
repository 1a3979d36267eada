"""The cheap reset of EHAEnv: reused streams give the same episodes as fresh ones."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import eha_gym  # noqa: F401
from eha_gym.core.dynamics import ARXPlant
from eha_gym.core.models import (
    ARXModel,
    ModelSchedule,
    RandomChangeSampler,
    paper_models,
)
from eha_gym.core.references import Sine, SquareWave
from eha_gym.env import EHAEnv


def _theta(m: ARXModel) -> list[float]:
    return [*m.A[1:].tolist(), *m.B[1:].tolist()]


@pytest.mark.parametrize(
    "times",
    [(0.0,), (0.0, 25.0), (0.0, 0.06, 0.08, 30.0), (0.0, 0.05, 49.95)],
)
def test_theta_of_every_sample_is_the_model_in_force(times):
    # Built per sample from the entry times (k dt >= t), not from entry_at.
    H, Hp = paper_models()
    models = [H, Hp, H, Hp][: len(times)]
    schedule = ModelSchedule(tuple(zip(times, models, strict=True)))
    env = EHAEnv(schedule=schedule)
    obs, info = env.reset(seed=0)
    dt = env.dt
    term = trunc = False
    for k in range(env.max_steps + 1):
        in_force = [m for t, m in zip(times, models, strict=True) if k * dt >= t - 1e-9]
        want = _theta(in_force[-1])
        if k == 0:
            got = info["theta"]
        else:
            _, _, term, trunc, info = env.step(np.zeros(1, np.float32))
            got = info["theta"]
        assert got.tolist() == want, (times, k)
        if term or trunc:
            break
    assert k == env.max_steps


def test_reference_stream_rewritten_after_another_reference():
    # Default square wave, then a sine for one episode, then the square wave again:
    # the preview must be the square wave's (the cached stream is written back).
    env = gym.make("EHA-v0", history_length=1, preview_length=3).unwrapped
    lay = env.observation_layout
    square = SquareWave().sample(env.max_steps + 4, env.dt)
    for options in (None, {"reference": Sine()}, None):
        obs, _ = env.reset(seed=1, options=options)
        ref = Sine() if options else SquareWave()
        want = ref.sample(env.max_steps + 4, env.dt)
        np.testing.assert_array_equal(env.reference_array, want)
        np.testing.assert_allclose(obs[lay.preview], want[1:4] * 10.0, rtol=0, atol=0)
        for _ in range(3):
            obs = env.step(np.zeros(1, np.float32))[0]
        np.testing.assert_allclose(obs[lay.preview], want[4:7] * 10.0, rtol=0, atol=0)
    assert not np.array_equal(square, Sine().sample(env.max_steps + 4, env.dt))


def test_reused_reference_array_is_read_only():
    env = gym.make("EHA-v0").unwrapped
    env.reset(seed=0)
    first = env.reference_array
    env.reset(seed=1)
    assert env.reference_array is first
    with pytest.raises(ValueError, match="read-only"):
        env.reference_array[0] = 1.0


class _SeededLevel(SquareWave):
    """A user's reference declared deterministic that still reads its rng."""

    def _sample(self, n, dt, rng):
        return np.full(n, 0.02 + 0.01 * rng.uniform())


def test_user_reference_gets_the_child_generator_as_before():
    # The reference's child seed is the second of three drawn from np_random.
    env = gym.make("EHA-v0", reference=_SeededLevel()).unwrapped
    env.reset(seed=5)
    seeds = np.random.default_rng(5).integers(0, 2**63 - 1, size=3)
    level = 0.02 + 0.01 * np.random.default_rng(int(seeds[1])).uniform()
    assert env.reference_array[0] == level
    env.reset(seed=6)
    assert env.reference_array[0] != level  # not cached


def test_noise_free_episodes_share_no_state_between_resets():
    # Two envs, one reset once and one reset many times, give the same episode.
    a, b = gym.make("EHA-Random-v0"), gym.make("EHA-Random-v0")
    for s in range(4):
        b.reset(seed=s)
    a.reset(seed=9)
    b.reset(seed=9)
    rng = np.random.default_rng(0)
    for _ in range(200):
        act = rng.uniform(-0.02, 0.02, (1,)).astype(np.float32)
        ra, rb = a.step(act), b.step(act)
        np.testing.assert_array_equal(ra[0], rb[0])
        assert ra[1:4] == rb[1:4]
        assert ra[4]["theta"].tolist() == rb[4]["theta"].tolist()
        if ra[2] or ra[3]:
            break


@pytest.mark.parametrize(
    "ranges",
    [
        {},
        {"change_time_range": (3.3, 3.3), "alpha_range": (-7.1, 0.2)},
        {"gain_range": (0.01, 100.0), "change_time_range": (0.1, 49.0)},
    ],
)
def test_sampler_draws_what_rng_uniform_draws(ranges):
    # The cheap draw (one rng.random(3)) against the three rng.uniform calls it
    # replaced, and the unchecked changed model against a checked ARXModel built from
    # the paper's models by hand.
    sampler = RandomChangeSampler(**ranges)
    H, H2 = paper_models()
    for seed in range(40):
        rng, ref = np.random.default_rng(seed), np.random.default_rng(seed)
        schedule = sampler(rng)
        t = float(ref.uniform(*sampler.change_time_range))
        t = round(t / 0.05) * 0.05
        alpha = float(ref.uniform(*sampler.alpha_range))
        gain = float(ref.uniform(*sampler.gain_range))
        assert rng.random() == ref.random()  # the same use of the stream
        want = ARXModel(
            [H.A[i] + alpha * (H2.A[i] - H.A[i]) for i in range(4)],
            [b * gain for b in H.B],
            0.05,
            name=f"H(alpha={alpha:.3f}, gain={gain:.3f})",
        )
        assert schedule.change_times == (t,)
        checked = ModelSchedule(schedule.entries)
        assert schedule == checked and schedule.models == checked.models
        assert schedule.change_samples() == checked.change_samples()
        assert (schedule.na, schedule.nb) == (checked.na, checked.nb) == (3, 3)
        assert schedule.models[0] == H
        got = schedule.models[1]
        assert got == want and repr(got) == repr(want)
        assert got.A.dtype == np.float64 and not got.A.flags.writeable
        assert not got.B.flags.writeable


def test_schedule_orders_and_change_samples_are_those_of_its_entries():
    H, Hp = paper_models()
    small = ARXModel([1.0, -0.9], [0.0, 0.1, 0.05], 0.05)
    schedule = ModelSchedule(((0.0, small), (0.06, H), (0.08, Hp), (30.0, small)))
    assert schedule.models == (small, H, Hp, small)
    assert schedule.change_times == (0.06, 0.08, 30.0)
    assert (schedule.na, schedule.nb) == (3, 3)
    # first k with k dt >= t: 0.06 / 0.05 = 1.2 -> 2, 0.08 -> 2, 30.0 -> 600
    assert schedule.change_samples() == (2, 2, 600)
    alone = ModelSchedule(((0.0, small),))
    assert alone.change_samples() == () and alone.change_times == ()
    assert (alone.models, alone.na, alone.nb) == ((small,), 1, 2)


def test_sampler_change_rounded_to_time_zero_is_refused_as_before():
    # 0.01-0.02 s rounds to sample 0: the schedule's own error, not a bad schedule.
    sampler = RandomChangeSampler(change_time_range=(0.01, 0.02))
    with pytest.raises(ValueError, match="must increase strictly, got \\[0.0, 0.0\\]"):
        sampler(np.random.default_rng(0))


def _episode_against_reference(env, ref_rng, sampler, amplitude, rng):
    """One episode of ``env`` (just reset) against the sampler's own schedule.

    ``ref_rng`` is a copy of what the env's ``np_random`` was before the reset: the
    child seeds are drawn from it as EHAEnv always drew them, and the schedule is
    ``sampler(default_rng(seed))``, stepped by a freshly built ARXPlant.
    """
    u = env.unwrapped
    s0 = int(ref_rng.integers(0, 2**63 - 1, size=3)[0])
    want = sampler(np.random.default_rng(s0))
    plant = ARXPlant(want)
    plant.reset()
    changes = want.change_samples()
    for k in range(1, u.max_steps + 1):
        a = rng.uniform(-amplitude, amplitude, (1,)).astype(np.float32)
        _, _, term, trunc, info = env.step(a)
        y = plant.step(float(a[0]) * u.u_max)
        assert info["position"] == y, f"sample {k}: position {info['position']} != {y}"
        m = want.models[1 if changes and k >= changes[0] else 0]
        assert info["theta"].tolist() == _theta(m), f"sample {k}: theta of {m.name}"
        if term or trunc:
            break
    got = u.schedule
    assert got.change_times == want.change_times
    assert [_theta(m) for m in got.models] == [_theta(m) for m in want.models]
    assert got.models[1].name == want.models[1].name
    return k


@pytest.mark.parametrize("generator", ["pcg64", "mt19937"])
def test_random_change_episodes_are_the_samplers_own(generator):
    # The reset builds no schedule unless it is read; whatever the pattern of resets
    # (seeded, unseeded runs, a draw from np_random between episodes, another
    # generator), each episode is sampler(default_rng(child seed)), theta included
    # past the templates a reset builds first (changes at samples 80-120).
    sampler = RandomChangeSampler(change_time_range=(4.0, 6.0))
    env = gym.make("EHA-Random-v0", schedule=sampler)
    u = env.unwrapped
    rng = np.random.default_rng(5)
    plan = ["seed"] + ["none"] * 12 + ["draw", "none", "none", "seed", "none"] * 3
    lengths = []
    for i, how in enumerate(plan):
        if how == "seed" and generator == "pcg64":
            env.reset(seed=100 + i)
            ref = np.random.default_rng(100 + i)  # gymnasium's np_random(seed)
        elif how == "seed":  # a user's generator of another kind, then resets
            u.np_random = np.random.Generator(np.random.MT19937(100 + i))
            ref = np.random.Generator(np.random.MT19937(100 + i))
            env.reset()
        elif how == "draw":  # a draw from np_random between episodes
            u.np_random.random()
            ref.random()
            env.reset()
        else:
            env.reset()
        amplitude = 0.002 if i % 4 == 1 else 1.0
        lengths.append(_episode_against_reference(env, ref, sampler, amplitude, rng))
    assert max(lengths) == u.max_steps, "some episode must reach its change"
    assert min(lengths) < 80, "some must end before the change"
