"""The default SelfTuningController batched: rows equal to single controllers, to the bit.

Every comparison steps N single-episode ``SelfTuningController()`` (the supervisor
over ``triggered_reid``, ``triggered`` and ``spikes``, or one that switches more often, over
``mm`` and ``rig_fast_mm``) on their own envs and feeds the batched twin the
same observations: each row's commands, covariance resets, supervisor switches,
held-model switches, estimates and failed re-designs must be equal to the single
controller's exactly (the batched rows run the single controller's floating-point
operations in the same order).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from _compare import lockstep

import eha_gym  # noqa: F401
from baselines.benchmark.stress import draw_episode, make_env
from baselines.control.presets import preset
from baselines.control.self_tuning import (
    BatchedSelfTuningController,
    SelfTuningController,
)
from baselines.control.supervision import Supervisor
from baselines.estimation.batched_detection import BatchedInnovationDetector
from baselines.estimation.change_detection import InnovationDetector
from baselines.estimation.robust_detection import (
    BatchedRobustCusumDetector,
    RobustCusumDetector,
)


def _lockstep(envs, seeds, restart=None, steps=1000, **kw):
    """Run singles and the batch on the same observations; return both.

    ``restart = (k, row, seed)``: a new episode in that row only at sample k. A row
    whose episode ends starts another (seed ``100 + k``).
    """
    singles = [SelfTuningController(env=e, **kw) for e in envs]
    batch = BatchedSelfTuningController(len(envs), env=envs[0], **kw)
    lockstep(envs, seeds, singles, batch, steps=steps, restart=restart, renew=True,
             exact=True)  # fmt: skip
    _assert_same_state(singles, batch)
    return singles, batch


def _assert_same_state(singles, batch):
    """Resets, switches (supervisor and held models), estimates, design events."""
    want = sorted(
        (i, e.k, e.time, e.statistic, e.reason)
        for i, c in enumerate(singles)
        for e in c.reset_events
    )
    assert sorted(batch.detector.events) == want
    assert batch.switches == [c.switches for c in singles]
    np.testing.assert_array_equal(batch.active, [c._switching.active for c in singles])
    for j, cand in enumerate(batch.candidates):
        if cand.supervisor is not None:
            held = [c.candidates[j].supervisor.switches for c in singles]
            assert cand.supervisor.switches == held, f"candidate {j}"
        if cand._gate is not None:
            replaced = [c.candidates[j].replaced_samples for c in singles]
            assert cand._gate.replaced == replaced, f"candidate {j}"
        np.testing.assert_array_equal(
            cand.theta, [c.candidates[j].theta for c in singles]
        )
    np.testing.assert_array_equal(batch.theta, [c.theta for c in singles])
    want_design = sorted(
        (i, e.k, e.reason) for i, c in enumerate(singles) for e in c.design_events
    )
    assert sorted((i, e.k, e.reason) for i, e in batch.design_events) == want_design


#: A supervisor that switches often on noisy episodes (both ways).
SWITCHING = Supervisor(candidates=("mm", "rig_fast_mm"))


def _n_switches(singles):
    return sum(len(c.switches) for c in singles)


def test_paper_and_random_episodes_with_a_restart_in_one_row():
    """EHA-v0 and EHA-Random-v0 seeds; row 2 starts a new episode at sample 300."""
    envs = [gym.make("EHA-v0").unwrapped for _ in range(2)]
    envs += [gym.make("EHA-Random-v0").unwrapped for _ in range(4)]
    singles, _ = _lockstep(envs, [0, 1, 5, 6, 7, 13], restart=(300, 2, 99))
    # Every row that ran a whole episode saw its change detected and a held model
    # switched back.
    for i, c in enumerate(singles):
        if i != 2:
            assert any(cand.supervisor.switches for cand in c.candidates), f"row {i}"


def test_noisy_episodes_where_the_supervisor_switches():
    """The stress suite's noise family (50 um sensor noise): both ways switched."""
    episodes = [draw_episode("noise", s) for s in (1004, 1005, 1006, 1007)]
    envs = [make_env(e) for e in episodes]
    singles, _ = _lockstep(envs, [e.seed for e in episodes], supervisor=SWITCHING)
    assert _n_switches(singles) >= 5, [c.switches for c in singles]
    assert {k for c in singles for _, k in c.switches} == {0, 1}


@pytest.mark.slow
def test_stress_arx_families_where_the_supervisor_switches():
    """More noisy episodes and the other ARX families (slow: ~30 s)."""
    fams = [("noise", s) for s in (1010, 1011)] + [
        (f, 1000 + n)
        for n, f in enumerate(("at_step", "two_changes", "three_changes", "random"))
    ]
    episodes = [draw_episode(f, s) for f, s in fams]
    envs = [make_env(e) for e in episodes]
    singles, _ = _lockstep(envs, [e.seed for e in episodes], supervisor=SWITCHING)
    assert _n_switches(singles) >= 4


def test_physical_plant_episodes():
    """EHA-Physical-v1 seeds 0 and 1 (the nonlinear rig; seed 1 switches at 561)."""
    envs = [gym.make("EHA-Physical-v1").unwrapped for _ in range(2)]
    singles, _ = _lockstep(envs, [0, 1], supervisor=SWITCHING)
    assert _n_switches(singles) >= 1
    _lockstep(envs, [0, 1])  # the default


@pytest.mark.parametrize("name", ["mm", "rig_fast_mm", "mm_reid"])
def test_one_loop_with_multiple_models_equals_single(name):
    """The candidates alone: held model, trust test and switch back on columns."""
    envs = [gym.make("EHA-Random-v0").unwrapped for _ in range(4)]
    kw = preset(name)
    singles = [SelfTuningController(env=e, **kw) for e in envs]
    batch = BatchedSelfTuningController(4, env=envs[0], **kw)
    obs = [e.reset(seed=s)[0] for e, s in zip(envs, (20, 21, 22, 23), strict=True)]
    start = np.ones(4, dtype=bool)
    for _ in range(1000):
        got, _ = batch.predict(np.array(obs), episode_start=start)
        for i, (e, c) in enumerate(zip(envs, singles, strict=True)):
            a, _ = c.predict(obs[i], episode_start=np.array([start[i]]))
            assert a[0] == got[i, 0]
            obs[i] = e.step(a)[0]
        start[:] = False
    assert batch.supervisor.switches == [c.supervisor.switches for c in singles]
    assert any(c.supervisor.switches for c in singles)
    np.testing.assert_array_equal(batch.theta, [c.theta for c in singles])
    np.testing.assert_array_equal(
        batch._design_theta.T, [c._design_theta for c in singles]
    )


def test_single_controller_predicts_a_batch_through_the_vectorised_twin():
    ctrl = SelfTuningController()
    a, _ = ctrl.predict(np.zeros((3, ctrl.layout.size)))
    assert a.shape == (3, 1)
    twin = ctrl._batched[3]
    assert [type(c) for c in twin.candidates] == [BatchedSelfTuningController] * 3
    assert twin.active.tolist() == [0, 0, 0] and twin.switches == [[], [], []]


@pytest.mark.parametrize("kw", [{}, {"sigma_floor": 2e-3}, {"window": 7, "warmup": 3}])
def test_batched_robust_cusum_equals_single_detectors(kw):
    """Outliers, mean shifts, alternating-sign changes, a reset of two rows."""
    rng = np.random.default_rng(2)
    N, n = 8, 1200
    e = rng.standard_normal((n, N)) * rng.uniform(0.1, 2.0, N)
    for i in range(N):
        e[200 + 60 * i :, i] += (0.5 + 0.2 * i) * (-1) ** i
        e[rng.integers(0, n, 20), i] += 50.0
        e[700 + 30 * i :: 2, i] *= 4.0
    batch = BatchedRobustCusumDetector(N, **kw)
    singles = [RobustCusumDetector(**kw) for _ in range(N)]
    got, want = [], []
    for k in range(n):
        rows = rng.random(N) < 0.9
        if k == 900:
            batch.reset(np.isin(np.arange(N), [1, 4]))
            singles[1].reset()
            singles[4].reset()
        got += [(i, k) for i in np.flatnonzero(batch.update(np.full(N, k), e[k], rows))]
        want += [
            (i, k)
            for i in range(N)
            if rows[i] and singles[i].update(k, e[k, i], np.zeros(0), None)
        ]
    assert got == want and len(got) > 50
    events = sorted(
        (i, x.k, x.time, x.statistic, x.reason)
        for i, d in enumerate(singles)
        for x in d.events
    )
    assert sorted(batch.events) == events


def test_batched_robust_cusum_bad_input():
    det = BatchedRobustCusumDetector(2)
    with pytest.raises(ValueError, match=r"eps must be finite, got \[nan\]"):
        det.update(np.zeros(2, np.int64), np.array([0.0, np.nan]), np.ones(2, bool))
    with pytest.raises(ValueError, match="n_envs must be an integer >= 1, got 0"):
        BatchedRobustCusumDetector(0)
    with pytest.raises(ValueError, match="window must be an integer >= 3"):
        BatchedRobustCusumDetector(2, window=2)


def test_batched_innovation_onsets_equal_single_detectors():
    """The estimated change time of every alarm, threshold and n-of-m window alike."""
    rng = np.random.default_rng(3)
    N, n = 16, 1500
    e = rng.standard_normal((n, N)) * rng.uniform(0.1, 2.0, N)
    for i in range(N):
        e[200 + 60 * i :, i] *= 3.2  # the window's changes (3 of 10 above 3 sigma)
        e[900 + 30 * i :, i] *= 3.0
        e[rng.integers(0, n, 10), i] += 50.0  # the threshold's
    batch = BatchedInnovationDetector(N)
    singles = [InnovationDetector() for _ in range(N)]
    got, want = [], []
    for k in range(n):
        rows = rng.random(N) < 0.9
        fired = batch.update(np.full(N, k), e[k], rows)
        got += [(i, k, int(batch.onset[i])) for i in np.flatnonzero(fired)]
        for i in range(N):
            if rows[i] and singles[i].update(k, e[k, i], np.zeros(0), None):
                want.append((i, k, singles[i].onset))
    assert got == want
    assert sum(k != onset for _, k, onset in got) >= 8  # window alarms among them


def test_supervisor_over_a_re_identifying_member_equals_single():
    """mm_reid (buffer replays from the onset) beside rig_fast_mm, noisy episodes."""
    episodes = [draw_episode("noise", s) for s in (1004, 1005, 1006, 1007)]
    envs = [make_env(e) for e in episodes]
    sup = Supervisor(candidates=("mm_reid", "rig_fast_mm"))
    singles, _ = _lockstep(envs, [e.seed for e in episodes], supervisor=sup)
    onsets = [c.candidates[0].detector.onset for c in singles]
    assert all(o is not None for o in onsets), onsets


def test_supervisor_with_a_gated_member_on_spiky_episodes_equals_single():
    """spikes (outlier gate, robust CUSUM) beside the triggered loops, with spikes."""
    from baselines.benchmark.reliability import _spiky_env
    from baselines.estimation.outliers import OutlierGate

    envs = [_spiky_env(None) for _ in range(4)]
    sup = Supervisor(candidates=("triggered_reid", "triggered", "spikes"))
    singles, _ = _lockstep(envs, [3, 4, 5, 6], supervisor=sup)
    replaced = [c.candidates[2].replaced_samples for c in singles]
    assert sum(map(len, replaced)) >= 20, replaced  # the gate acted in every row
    assert all(replaced), replaced
    # seed 3's first spike (sample 7) comes before the gate's scale is learned
    assert replaced[0][0] < OutlierGate().min_samples, replaced
