"""EHAVectorEnv's drawn episodes (issue: Smaller and clearer).

The vector env draws every episode from its own generator ``np_random`` (as
Gymnasium's ``CartPoleVectorEnv``), so drawn episodes are not those of single envs
seeded ``seed + i``. Two kinds of test hold them:

- the draws follow the single env's distributions: two-sample Kolmogorov-Smirnov
  tests of the drawn change time and changed coefficients, the measurement noise and
  the random reference, vector env against single envs;
- the draws are the documented ones, replayed: a generator seeded as the vector env's
  draws, per reset event (the sorted envs being reset), the schedules, then the
  references, then the noise; single envs reset with those schedules and references
  (``reset(options=...)``) give the vector env's numbers bit for bit, and its
  measured positions are the positions plus the replayed noise.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from scipy import stats

import eha_gym  # noqa: F401  (registers the ids)
from eha_gym import RandomChangeSampler, paper_schedule
from eha_gym.vector_env import EHAVectorEnv

#: The KS tests' level: each sample pair is drawn from fixed seeds, so a test either
#: passes or fails every time; the samples are large enough that a range off by 10 %
#: fails (checked by mutation: see the test's docstring).
P_MIN = 1e-3


def _ks(got, want, what):
    res = stats.ks_2samp(got, want)
    assert res.pvalue > P_MIN, (
        f"{what}: the vector env's draws differ from the single env's "
        f"(KS D = {res.statistic:.4f}, p = {res.pvalue:.2e}, n = {len(got)})"
    )


def _single_changes(env_id, n, **kwargs):
    """Change time, changed a1 and b1 of ``n`` single-env episodes (unseeded after
    the first reset)."""
    env = gym.make(env_id, disable_env_checker=True, **kwargs).unwrapped
    env.reset(seed=1)
    out = []
    for _ in range(n):
        env.reset()
        s = env.schedule
        out.append((s.change_times[0], s.models[1].A[1], s.models[1].B[1]))
    return np.array(out)


def _vector_changes(vec, info):
    """The same three numbers of every env's episode, just started (``info``: its
    first), from the theta each env reports at its change: stepped at rest (zero
    actions) up to the latest change."""
    u = vec.unwrapped
    N, na = u.num_envs, u.na
    times = np.full(N, np.nan)
    theta = np.full((N, 2), np.nan)
    zero = np.zeros((N, 1), np.float32)
    assert (u.steps == 0).all()
    before = info["theta"].copy()
    for _ in range(u.max_steps):
        _, _, term, trunc, info = vec.step(zero)
        assert not (term | trunc).any()  # (at rest: no env ends)
        moved = np.isnan(times) & (info["theta"] != before).any(axis=1)
        times[moved] = info["time"][moved]
        theta[moved] = info["theta"][moved][:, [0, na]]
        if not np.isnan(times).any():
            break
    return np.column_stack([times, theta])


def test_drawn_changes_follow_the_single_envs_distribution():
    """EHA-Random-v0: the change time, a1 and b1 of the changed model, over 8000
    episodes each (the vector env's first episodes, read off info["theta"] at the
    change; the single env's from its schedule), KS at p > 1e-3.

    Mutation check (made once, by hand, in EHAVectorEnv._draw_random_changes):
    the alpha draws' range 10 % wider (``x[:, 1] = 1.1 x[:, 1] - 0.05``), the
    gain's shifted by 10 % of its width (``x[:, 2] += 0.1``) and the change
    time's 10 % narrower (``x[:, 0] = 0.9 x[:, 0] + 0.05``) each fail it."""
    n = 8000
    sampler = RandomChangeSampler(change_time_range=(2.0, 18.0))
    kwargs = dict(
        duration=20.0,
        schedule=sampler,
        position_limit=0.03,
        reference_kwargs={"high": 0.02},
    )
    vec = gym.make_vec(
        "EHA-Random-v0", num_envs=n, vectorization_mode="vector_entry_point", **kwargs
    )
    want = _single_changes("EHA-Random-v0", n, **kwargs)
    _, info = vec.reset(seed=2)
    at_reset = _vector_changes(vec, info)
    # every env beyond the bound (y(1) >= 0.4 * 0.118 m), then autoreset: new draws
    _, _, terminated, _, _ = vec.step(np.ones((n, 1), np.float32))
    assert terminated.all()
    *_, info = vec.step(np.zeros((n, 1), np.float32))
    at_autoreset = _vector_changes(vec, info)
    for got, when in ((at_reset, "reset"), (at_autoreset, "autoreset")):
        for j, what in enumerate(("change time", "changed a1", "changed b1")):
            _ks(got[:, j], want[:, j], f"{what} at {when}")


def test_measurement_noise_follows_the_single_envs_distribution():
    """measured_position - position at rest (zero actions): 20,000 samples of each
    env, KS at p > 1e-3 (checked by mutation: the vector env's std 10 % larger
    fails it, D = 0.03, p ~ 5e-8)."""
    std = 2e-3
    kwargs = dict(measurement_noise_std=std, duration=50.0)
    vec = EHAVectorEnv(num_envs=20, **kwargs)
    vec.reset(seed=3)
    got = []
    zero = np.zeros((20, 1), np.float32)
    for _ in range(1000):
        *_, info = vec.step(zero)
        got.append(info["measured_position"] - info["position"])
    env = gym.make("EHA-v0", disable_env_checker=True, **kwargs)
    env.reset(seed=4)
    want = []
    for _ in range(20):
        env.reset()
        for _ in range(1000):
            *_, info = env.step(zero[0])
            want.append(info["measured_position"] - info["position"])
    _ks(np.concatenate(got), np.array(want), "noise")


# ------------------------------------------------------------------ replays
def _replay_options(rng, config, n):
    """The options of ``n`` episodes drawn from ``rng`` as the vector env documents,
    and their noise ``(steps + 1, n)`` (None without noise)."""
    schedule, reference = config.episode_spec(None)
    opts = [{} for _ in range(n)]
    if isinstance(schedule, RandomChangeSampler):
        x = rng.random((n, 3))
        for j in range(n):
            change = schedule.from_uniforms(*x[j].tolist())
            opts[j]["schedule"] = schedule.schedule_of(*change)
    elif callable(schedule):
        for j in range(n):
            opts[j]["schedule"] = schedule(rng)
    if reference.random:
        length = config.max_steps + 1 + config.preview_length
        for j in range(n):
            opts[j]["reference"] = reference.sample(length, config.dt, rng)
    std = config.measurement_noise_std
    noise = std * rng.standard_normal((config.max_steps + 1, n)) if std else None
    return opts, noise


def _check_env(i, got, want, where):
    """Env ``i``'s entries of the vector env's step or reset against a single env's."""
    o, r, te, tr, info = got
    wo, wr, wte, wtr, winfo = want
    np.testing.assert_array_equal(o[i], wo, err_msg=where)
    assert (r[i], te[i], tr[i]) == (wr, wte, wtr), where
    for key, value in info.items():
        if key.startswith("_"):
            continue
        if not info[f"_{key}"][i]:
            assert key not in winfo, (where, key)
            continue
        if isinstance(winfo[key], np.ndarray):
            np.testing.assert_array_equal(value[i], winfo[key], err_msg=where)
        else:
            assert value[i] == winfo[key], (where, key, value[i], winfo[key])
    assert set(winfo) <= {k for k in info if not k.startswith("_")}, where


def _replay(kwargs, steps, n=6, seed=21, bound=1.6):
    """The vector env (next-step autoreset) against single envs replaying its draws.

    With noise the single envs run without it: their measured positions and
    observations' measurement entries are replaced by what the replayed noise
    gives (the measurement ``y + noise(k)``, its scaled and clipped entry)."""
    vec = EHAVectorEnv(num_envs=n, **kwargs)
    quiet = {**kwargs, "measurement_noise_std": 0.0}
    singles = [gym.make("EHA-v0", disable_env_checker=True, **quiet) for _ in range(n)]
    config, h = vec.config, vec.config.history_length
    dtype = config.observation_dtype
    rng = np.random.default_rng(seed)  # as gymnasium seeds the vector env's
    noise = np.zeros((config.max_steps + 1, n))
    k = np.zeros(n, dtype=int)

    def measured(i, want):
        """A single env's step or reset as it reads with the replayed noise."""
        o, r, te, tr, info = want
        if not config.measurement_noise_std:
            return want
        ym = info["position"] + noise[k[i], i]
        o = o.copy()
        o[1] = np.clip(np.asarray(ym / 0.1, dtype), -10.0, 10.0)
        if k[i] > 0:  # the older measurements shift along
            o[2 : 1 + h] = last[i][1:h]
        return o, r, te, tr, {**info, "measured_position": ym}

    def start(idx):
        opts, drawn = _replay_options(rng, config, len(idx))
        if drawn is not None:
            noise[:, idx] = drawn
        k[idx] = 0
        out = [singles[i].reset(options=o) for i, o in zip(idx, opts, strict=True)]
        return [(o, 0.0, False, False, info) for o, info in out]

    obs, info = vec.reset(seed=seed)
    got = (obs, np.zeros(n), np.zeros(n, bool), np.zeros(n, bool), info)
    for i, want in enumerate(start(np.arange(n))):
        _check_env(i, got, measured(i, want), "reset")
    last = obs.copy()
    act_rng = np.random.default_rng(seed + 1)
    done = np.zeros(n, dtype=bool)
    ends = 0
    for t in range(steps):
        a = act_rng.uniform(-bound, bound, (n, 1)).astype(np.float32)
        got = vec.step(a)
        idx = np.flatnonzero(done)
        restarted = dict(zip(idx.tolist(), start(idx), strict=True))
        for i in range(n):
            if i in restarted:
                want = restarted[i]
            else:
                k[i] += 1
                want = singles[i].step(a[i])
            _check_env(i, got, measured(i, want), f"step {t} env {i}")
        done = got[2] | got[3]
        ends += int(done.sum())
        last = got[0].copy()
    return ends


REPLAYS = {
    # Per-env RandomChangeSampler schedules, a random reference, a preview.
    "sampler-randref": dict(
        duration=2.0,
        schedule=RandomChangeSampler(change_time_range=(0.3, 1.7), gain_range=(0.5, 3)),
        reference="random_steps",
        reference_kwargs={"min_hold": 0.1, "max_hold": 0.4, "high": 0.05},
        position_limit=0.06,
        preview_length=3,
    ),
    # A plain callable schedule, float32 observations, a longer history, noise.
    "callable-noise": dict(
        duration=2.5,
        schedule=lambda rng: paper_schedule(
            change_time=round(float(rng.uniform(0.3, 1.6)), 2)
        ),
        measurement_noise_std=5e-4,
        position_limit=0.08,
        history_length=5,
        observation_dtype=np.float32,
    ),
}


@pytest.mark.parametrize("name", sorted(REPLAYS))
def test_drawn_episodes_are_the_documented_draws_replayed(name):
    ends = _replay(REPLAYS[name], steps=200)
    assert ends >= 12  # several autoresets (new draws) per env
