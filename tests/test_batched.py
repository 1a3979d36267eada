"""Fast paths of the scripted controllers and their batched versions (issue: Throughput).

Every comparison is with an independent computation: the general
``design_pole_placement`` and ``np.linalg.cond``, a reference self-tuning loop written
here from the library's primitives (RLS, detector, design, the RST law by hand), and
N single controllers on N single envs.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from _compare import lockstep

import eha_gym  # noqa: F401
from baselines.control.fixed import (
    BatchedFixedPolePlacementController,
    BatchedOracleController,
    FixedPolePlacementController,
    OracleController,
)
from baselines.control.parts import RLS, Cusum, Guards, RobustCusum
from baselines.control.presets import preset
from baselines.control.self_tuning import (
    BatchedSelfTuningController,
    SelfTuningController,
)
from baselines.design.pole_placement import NotCoprimeError, design_pole_placement
from baselines.design.polynomials import sylvester_matrix
from baselines.design.sylvester import SylvesterDesigner
from baselines.estimation.batched_detection import BatchedInnovationDetector
from baselines.estimation.change_detection import InnovationDetector
from baselines.estimation.rls import RecursiveLeastSquares
from eha_gym import paper_models

H, H2 = paper_models()
T_PAPER = np.array([1.0, -0.8])
T_TWO = np.convolve([1.0, -0.6], [1.0, -0.3])


def _random_estimates(rng: np.random.Generator, n: int) -> np.ndarray:
    """Estimates near the paper's models: A's roots in (0, 1.1), B's zeros anywhere."""
    out = []
    while len(out) < n:
        a = np.poly(rng.uniform(0.0, 1.1, 3))
        b = rng.uniform(-0.02, 0.02, 3)
        if abs(b.sum()) > 1e-4:
            out.append(np.r_[a[1:], b])
    return np.array(out)


# ----------------------------------------------------------------- fast re-design
@pytest.mark.parametrize("integral", [False, True])
@pytest.mark.parametrize("T", [T_PAPER, T_TWO], ids=["paper", "two-poles"])
def test_fast_design_equals_general_design(integral, T):
    rng = np.random.default_rng(0)
    fast = SylvesterDesigner(T, integral, 1e8)
    n_ok = 0
    for th in _random_estimates(rng, 300):
        A, B = np.r_[1.0, th[:3]], np.r_[0.0, th[3:]]
        try:
            ref = design_pole_placement(A, B, T, integral=integral, cond_max=1e8)
        except NotCoprimeError:
            assert fast.solve(th.tolist()) is None
            continue
        got = fast.solve(th.tolist())
        assert got is not None
        F, G, Kf = got
        scale = max(1.0, float(np.max(np.abs(ref.G))))
        np.testing.assert_allclose(F, ref.F, rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(G, ref.G, rtol=0, atol=1e-12 * scale)
        assert Kf == pytest.approx(ref.Kf, rel=1e-14)
        n_ok += 1
    assert n_ok > 250


def test_fast_design_certificate_never_accepts_an_ill_conditioned_matrix():
    """Walk the estimate onto a common factor; every decision is cond(M) <= cond_max."""
    cond_max = 1e6
    A_c = np.convolve([1.0, -0.5], [1.0, -1.2, 0.4])
    B_c = np.convolve([1.0, -0.5], [0.01, 0.004])
    good, bad = np.r_[H.A[1:], H.B[1:]], np.r_[A_c[1:], B_c]

    def cond(s: float) -> float:
        th = (1 - s) * good + s * bad
        M = sylvester_matrix(np.r_[1.0, th[:3]], np.r_[0.0, th[3:]], 2, 2)
        return float(np.linalg.cond(M))

    lo, hi = 0.0, 1.0  # bisect for cond = cond_max
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if cond(mid) <= cond_max else (lo, mid)
    # Fine steps across the boundary and back: small moves are what the certificate
    # (Weyl's inequality from a reference) is for.
    walk = np.r_[np.linspace(lo - 2e-4, lo + 2e-4, 801), np.linspace(lo + 2e-4, 0, 200)]
    fast = SylvesterDesigner(T_PAPER, False, cond_max)
    n_acc = n_rej = 0
    for s in walk:
        th = (1 - s) * good + s * bad
        expected = cond(s) <= cond_max
        assert (fast.solve(th.tolist()) is not None) == expected, (s, cond(s))
        n_acc += expected
        n_rej += not expected
    assert n_rej > 100 and n_acc > 100


# ------------------------------------------------ single controller vs reference loop
def _reference_stc_actions(env: gym.Env, seed: int) -> tuple[list[float], list[int]]:
    """The self-tuning loop of the paper from the library's primitives, by hand."""
    ys, bf = 0.01, 100.0
    theta0 = np.r_[H.A[1:], H.B[1:] * bf]
    rls = RecursiveLeastSquares(
        theta0, 10.0, 0.99, windup_guard="trace", error_clip=0.2
    )
    det = InnovationDetector(sigma_floor=2e-3, dt=0.05)
    d = design_pole_placement(H.A, H.B, T_PAPER)
    F, G, Kf = d.F, d.G, d.Kf
    obs, _ = env.reset(seed=seed)
    actions, resets = [], []
    for k in range(1000):
        r, y, u = obs[0] * 0.1, obs[1:5] * 0.1, obs[5:9] * 10.0
        phi = np.array([-y[1] / ys, -y[2] / ys, -y[3] / ys, u[0], u[1], u[2]])
        if k > 0 and phi.any():
            P = rls.covariance
            eps = rls.update(phi, y[0] / ys)
            if det.update(k, eps, phi, P):
                rls.reset(covariance=10.0)
                resets.append(k)
            th = rls.theta
            th[3:] /= bf
            try:
                d = design_pole_placement(
                    np.r_[1.0, th[:3]], np.r_[0.0, th[3:]], T_PAPER, cond_max=1e8
                )
                F, G, Kf = d.F, d.G, d.Kf
            except ValueError:
                pass
        # Deadbeat anti-windup: v = Kf r - G y - sum f_i u(k-i) on applied commands.
        v = Kf * r - G @ y[:3] - F[1:] @ u[:2]
        a = float(np.clip(v, -10.0, 10.0)) / 10.0
        actions.append(a)
        obs, *_ = env.step(np.array([a]))
    return actions, resets


@pytest.mark.parametrize("env_id,seed", [("EHA-v0", 0), ("EHA-Random-v0", 3)])
def test_fast_self_tuning_equals_reference_loop(env_id, seed):
    env = gym.make(env_id)
    ref, ref_resets = _reference_stc_actions(env, seed)
    ctrl = SelfTuningController.paper(env=env)
    obs, _ = env.reset(seed=seed)
    got = []
    for k in range(1000):
        a, _ = ctrl.predict(obs, episode_start=np.array([k == 0]))
        got.append(float(a[0]))
        obs, *_ = env.step(a)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)
    assert [e.k for e in ctrl.reset_events] == ref_resets and ref_resets
    assert ctrl.designer.n_svd < 300  # the certificate spared most samples an SVD
    # The lazily built design is the one in use, with design_pole_placement's cond.
    th = ctrl.theta
    d = design_pole_placement(np.r_[1.0, th[:3]], np.r_[0.0, th[3:]], T_PAPER)
    np.testing.assert_allclose(ctrl.design.G, d.G, rtol=1e-12)
    assert ctrl.design.condition_number == pytest.approx(d.condition_number, rel=1e-9)
    # History: one record per sample; trace(P) never above its reset level.
    assert len(ctrl.history.theta) == len(ctrl.history.trace) == 1000
    assert max(ctrl.history.trace) <= 60.0 + 1e-9


def test_rls_state_stays_consistent_through_the_public_api():
    ctrl = SelfTuningController.paper()
    env = gym.make("EHA-v0")
    obs, _ = env.reset(seed=0)
    for k in range(50):
        a, _ = ctrl.predict(obs, episode_start=np.array([k == 0]))
        obs, *_ = env.step(a)
    P = ctrl.rls.covariance
    np.testing.assert_array_equal(P, P.T)
    assert np.trace(P) == pytest.approx(ctrl.history.trace[-1], rel=1e-14)
    np.testing.assert_allclose(ctrl.rls.theta[3:] / 100.0, ctrl.theta[3:], rtol=1e-15)
    assert ctrl.rls.n_updates == 49


# ------------------------------------------------------- batched vs N single ones
def _lockstep(single_cls, batched_cls, env_id, seeds, restart=None, **kw):
    """Step N single envs with N single controllers; feed the batch the same obs."""
    envs = [gym.make(env_id).unwrapped for _ in seeds]
    singles = [single_cls(env=e, **kw) for e in envs]
    batch = batched_cls(len(seeds), env=envs[0], **kw)
    on_restart = None
    if batched_cls is BatchedOracleController:
        for e, s in zip(envs, seeds, strict=True):
            e.reset(seed=s)
        batch.set_schedules([e.schedule for e in envs])

        def on_restart(i, starts):
            batch.set_schedules(envs[i].schedule, mask=starts)

    worst = lockstep(
        envs, seeds, singles, batch, restart=restart, on_restart=on_restart
    )
    return worst, singles, batch


def test_batched_delayed_oracle_equals_single_ones_across_the_change():
    worst, _, batch = _lockstep(
        OracleController, BatchedOracleController, "EHA-Random-v0", [10, 11, 12],
        restart=(300, 1, 99), delay=6,
    )  # fmt: skip
    assert batch.delay == 6
    assert worst <= 1e-12


@pytest.mark.parametrize(
    "single_cls,batched_cls",
    [
        (FixedPolePlacementController, BatchedFixedPolePlacementController),
        (OracleController, BatchedOracleController),
        (SelfTuningController, BatchedSelfTuningController),
    ],
)
def test_batched_equals_single_controllers_across_the_change(single_cls, batched_cls):
    paper = {"supervisor": None} if batched_cls is BatchedSelfTuningController else {}
    worst, singles, batch = _lockstep(
        single_cls, batched_cls, "EHA-Random-v0", [10, 11, 12, 13],
        restart=(300, 2, 99), **paper,
    )  # fmt: skip
    assert worst <= 1e-12
    if batched_cls is BatchedSelfTuningController:
        single_events = sorted(
            (i, e.k) for i, c in enumerate(singles) for e in c.reset_events
        )
        batch_events = sorted((i, k) for i, k, *_ in batch.detector.events)
        assert batch_events == single_events
        # Every row that ran a whole episode saw its change (row 2 restarted at 300).
        assert {0, 1, 3} <= {i for i, _ in single_events}
        np.testing.assert_allclose(
            batch.theta, [c.theta for c in singles], rtol=0, atol=1e-12
        )


def test_batched_equals_single_with_the_robust_settings():
    """SelfTuningController.preset('robust')'s settings run in the batched kernel too."""
    kw = preset("robust")
    worst, singles, batch = _lockstep(
        SelfTuningController, BatchedSelfTuningController, "EHA-Random-v0",
        [10, 11], **kw,
    )  # fmt: skip
    assert worst <= 1e-12
    assert singles[0].reset_covariance == batch.reset_covariance == 100.0
    assert any(c.reset_events for c in singles)  # a reset to 100 was exercised
    np.testing.assert_allclose(
        batch.theta, [c.theta for c in singles], rtol=0, atol=1e-12
    )


def test_batched_self_tuning_with_integral_action_and_tuned_law():
    from baselines.control.tuning import TUNED_ANTI_WINDUP

    worst, *_ = _lockstep(
        SelfTuningController,
        BatchedSelfTuningController,
        "EHA-v0",
        [0, 1],
        integral=True,
        anti_windup=np.array([1.0, -0.5, 0.0, 0.0]),
        supervisor=None,
    )
    assert worst <= 1e-12
    worst, *_ = _lockstep(
        SelfTuningController,
        BatchedSelfTuningController,
        "EHA-v0",
        [0],
        T=T_TWO,
        anti_windup=np.array(TUNED_ANTI_WINDUP),
        supervisor=None,
    )
    assert worst <= 1e-12


def test_batched_detector_equals_single_detectors():
    rng = np.random.default_rng(1)
    N, n = 5, 400
    e = 0.01 * rng.standard_normal((n, N))
    for i in range(N):  # a jump at a different sample in each row, one row without
        if i:
            e[100 + 50 * i :, i] += 0.2 * i
    batch = BatchedInnovationDetector(N, sigma_floor=2e-3)
    singles = [InnovationDetector(sigma_floor=2e-3) for _ in range(N)]
    fired_b, fired_s = [], []
    every = np.ones(N, dtype=bool)
    for k in range(n):
        f = batch.update(np.full(N, k), e[k], every)
        fired_b += [(i, k) for i in np.flatnonzero(f)]
        fired_s += [
            (i, k) for i in range(N) if singles[i].update(k, e[k, i], [0.0], None)
        ]
    assert fired_b == fired_s
    assert {i for i, _ in fired_b} == {1, 2, 3, 4}


def test_batched_predict_protocol_and_errors():
    ctrl = BatchedSelfTuningController(3, supervisor=None)
    a, state = ctrl.predict(np.zeros((3, 9)), state="s")
    assert a.shape == (3, 1) and state == "s"
    with pytest.raises(ValueError, match=r"shape \(3, 9\)"):
        ctrl.predict(np.zeros((2, 9)))
    obs = np.zeros((3, 9))
    obs[1, 2] = np.nan
    with pytest.raises(ValueError, match=r"rows \[1\] are not"):
        ctrl.predict(obs)
    with pytest.raises(ValueError, match=r"episode_start must have shape \(3,\)"):
        ctrl.predict(np.zeros((3, 9)), episode_start=np.ones(2, bool))
    with pytest.raises(ValueError, match=r"Innovation, RobustCusum or None; got det"):
        BatchedSelfTuningController(2, detector=Cusum())
    with pytest.raises(ValueError, match="n_envs must be an integer >= 1"):
        BatchedFixedPolePlacementController(0)
    with pytest.raises(ValueError, match="got 1 schedules for 2 selected rows"):
        BatchedOracleController(2).set_schedules([eha_gym.paper_schedule()])


def test_batched_self_tuning_on_the_native_vector_env():
    pytest.importorskip("eha_gym.vector_env")
    N = 3
    envs = gym.make_vec("EHA-v0", num_envs=N, vectorization_mode="vector_entry_point")
    batch = BatchedSelfTuningController(N, env=envs, supervisor=None)
    single_env = gym.make("EHA-v0")
    single = SelfTuningController.paper(env=single_env)
    obs, _ = envs.reset(seed=0)
    obs1, _ = single_env.reset(seed=0)
    start = np.ones(N, dtype=bool)
    for k in range(600):
        a, _ = batch.predict(obs, episode_start=start)
        a1, _ = single.predict(obs1, episode_start=np.array([k == 0]))
        assert abs(a[0, 0] - a1[0]) <= 1e-12
        obs, *_ = envs.step(a.astype(np.float32))
        obs1, *_ = single_env.step(a1.astype(np.float32))
        start[:] = False
    assert sorted(i for i, *_ in batch.detector.events) == [0, 1, 2]


def _lockstep_spiky(seeds, restart, **kw):
    """As _lockstep on EHA-v0 with 50 um noise and SensorSpikes (wrapped envs)."""
    from eha_gym.faults import SensorSpikes

    envs = [SensorSpikes(gym.make("EHA-v0", measurement_noise_std=5e-5)) for _ in seeds]
    singles = [SelfTuningController(env=e, **kw) for e in envs]
    batch = BatchedSelfTuningController(len(seeds), env=envs[0], **kw)
    worst = lockstep(envs, seeds, singles, batch, restart=restart, renew=True)
    return worst, singles, batch


@pytest.mark.parametrize(
    "settings",
    [
        {"detector": RobustCusum()},
        preset("rig"),
        # (the batched kernel has no outlier gate: it refuses it by name)
        {**preset("spikes"), "guards": Guards()},
    ],
    ids=["robust-cusum", "rig", "spikes-without-outlier-gate"],
)
def test_batched_equals_single_with_robust_cusum_and_the_change_clip(settings):
    """robust-cusum and change_error_clip run in the batched controller as alone.

    Under sensor noise and spikes, with a restart in one row; the loose clip after
    a detected change must start, count and end as in the single controller.
    """
    worst, singles, batch = _lockstep_spiky([0, 1, 3, 5], (400, 2, 7), **settings)
    assert worst <= 1e-12, f"largest action difference {worst:.3g} V, allowed 1e-12"
    single_events = sorted(
        (i, e.k) for i, c in enumerate(singles) for e in c.reset_events
    )
    batch_events = sorted((i, k) for i, k, *_ in batch.detector.events)
    assert batch_events == single_events
    assert len(single_events) >= 3, f"too few resets to test: {single_events}"
    np.testing.assert_allclose(
        batch.theta, [c.theta for c in singles], rtol=0, atol=1e-12
    )
    if settings.get("estimator", RLS()).change_error_clip is not None:
        clips = [c.rls.error_clip for c in singles]
        np.testing.assert_array_equal(batch.rls.error_clip, clips)
        np.testing.assert_array_equal(
            batch._loose_left, [c._loose_left for c in singles]
        )


def test_batched_rejects_a_detector_it_has_not_by_name():
    with pytest.raises(
        ValueError,
        match=r"runs the detector Innovation, RobustCusum or None; got "
        r"detector=Cusum\(nu=0.5",
    ):
        BatchedSelfTuningController(2, detector=Cusum())
    with pytest.raises(ValueError, match="detector must be one of Innovation, Cusum"):
        BatchedSelfTuningController(2, detector="cusum")
