"""Tests of baselines/optimal.py: the clairvoyant tracking QP and the oracle MPC.

Every optimum is checked against something the module does not compute: a
quasi-Newton solve (L-BFGS-B) of the directly simulated cost, a hand-solved
plant, an exhaustive grid, KKT-style perturbations built from the plant's own
difference equation, and replays through the env.
"""

from __future__ import annotations

import dataclasses
import itertools
from dataclasses import asdict

import numpy as np
import pytest
from scipy.optimize import minimize

from baselines.optimal import (
    DENSE_MAX_HORIZON,
    OracleMPCController,
    TrackingQPSolution,
    clairvoyant_optimum,
    solve_tracking_qp,
)
from baselines.optimal.condensed import CondensedQP
from eha_gym.core.task import RewardWeights

A_H = np.array([1.0, -1.841, 0.9311, -0.08952])
A_H2 = np.array([1.0, -1.952, 0.9821, -0.10952])
B_P = np.array([0.0, 0.01176, -0.01463, 0.00589])
A_STABLE = np.poly([0.9, 0.5, 0.2])
SOLVERS = ["clarabel", "dense"]
W0 = {"action_weight": 0.0, "action_rate_weight": 0.0}


# ----------------------------------------------------------------------------- helpers
def solve(A, B, r, solver, *, u_max=10.0, y_past=None, u_past=None, a_prev=0.0, **w):
    """solve_tracking_qp ("clarabel") or the MPC's CondensedQP ("dense")."""
    if solver == "clarabel":
        return solve_tracking_qp(A, B, r, u_max=u_max, y_past=y_past, u_past=u_past,
                                 a_prev=a_prev, **w)  # fmt: skip
    H, na, nb = len(r), len(A) - 1, len(B) - 1
    qp = CondensedQP.build(np.tile(A, (H, 1)), np.tile(B, (H, 1)), u_max,
                           dataclasses.replace(RewardWeights(), **w))  # fmt: skip
    yp = np.zeros(na) if y_past is None else np.asarray(y_past)
    up = np.zeros(max(nb - 1, 0)) if u_past is None else np.asarray(u_past)
    return qp.solve(np.asarray(r, dtype=float), yp, up, a_prev)


def simulate(A_seq, B_seq, a, u_max, y_past, u_past):
    """Plain ARX loop: y(k0+j+1) from rows j of A_seq, B_seq (written for the test)."""
    H = len(a)
    y_hist = list(y_past)  # y(k0), y(k0-1), ...
    u_hist = list(u_past)  # u(k0-1), u(k0-2), ...
    out = []
    for j in range(H):
        u_now = [u_max * a[j], *u_hist]
        y = 0.0
        for i in range(1, len(A_seq[j])):
            y -= A_seq[j][i] * y_hist[i - 1]
        for m in range(1, len(B_seq[j])):
            y += B_seq[j][m] * u_now[m - 1]
        out.append(y)
        y_hist = [y, *y_hist]
        u_hist = u_now
    return np.array(out)


def cost_of(a, y, r, a_prev=0.0, es=0.01, we=1.0, wa=0.01, wr=0.01):
    """The env's episode cost, term by term as in the brief."""
    a = np.asarray(a, dtype=float)
    prev = np.r_[a_prev, a[:-1]]
    terms = we * ((r - y) / es) ** 2 + wa * a**2 + wr * (a - prev) ** 2
    return float(np.sum(terms))


def plant_residual(A_seq, B_seq, y, u):
    """Per-step error of y(j) + sum a_i y(j-i) - sum b_l u(j+1-l), zero history."""
    N = len(y)
    yext, uext = np.r_[np.zeros(3), y], np.r_[np.zeros(3), u]
    j = np.arange(N)
    res = yext[3 + j].copy()
    for i in (1, 2, 3):
        res += A_seq[:, i] * yext[3 + j - i]
    for m in (1, 2, 3):
        res -= B_seq[:, m] * uext[3 + j + 1 - m]
    return res


def response_matrix(A_seq, B_seq, u_max, y_past, u_past):
    """y = M a + y_free, by simulating the free response and unit impulses."""
    H = len(A_seq)
    y_free = simulate(A_seq, B_seq, np.zeros(H), u_max, y_past, u_past)
    M = np.empty((H, H))
    zeros_y, zeros_u = np.zeros(len(y_past)), np.zeros(len(u_past))
    for m in range(H):
        e = np.zeros(H)
        e[m] = 1.0
        M[:, m] = simulate(A_seq, B_seq, e, u_max, zeros_y, zeros_u)
    return M, y_free


def square_reference(n, low=0.01, high=0.05, half=50):
    """r(0..n-1) of a square wave that starts high and switches every `half` samples."""
    k = np.arange(n)
    return np.where((k // half) % 2 == 0, high, low).astype(float)


def paper_rows(N=1000, change=500):
    """A rows producing y(1..N): H before sample `change`, H' from it."""
    k = np.arange(1, N + 1)
    A = np.where((k < change)[:, None], A_H, A_H2)
    return A, np.tile(B_P, (N, 1))


# ------------------------------------------------------------------------- pure QP
@pytest.mark.parametrize("solver", SOLVERS)
def test_matches_lbfgsb_on_stable_plant(solver):
    H, u_max = 15, 1.0
    rng = np.random.default_rng(3)
    r = np.r_[np.full(5, 0.04), np.full(5, -0.02), 0.01 * rng.standard_normal(5)]
    y_past, u_past, a_prev = (
        np.array([0.002, 0.001, -0.001]),
        np.array([0.3, -0.2]),
        0.4,
    )
    A_seq, B_seq = np.tile(A_STABLE, (H, 1)), np.tile(B_P, (H, 1))
    M, y_free = response_matrix(A_seq, B_seq, u_max, y_past, u_past)

    def f(a):
        y = M @ a + y_free
        e = (r - y) / 0.01
        da = np.diff(a, prepend=a_prev)
        val = e @ e + 0.01 * a @ a + 0.01 * da @ da
        gda = 0.02 * da
        grad = -2.0 / 0.01 * (M.T @ e) + 0.02 * a + gda - np.r_[gda[1:], 0.0]
        return val, grad

    ref = minimize(
        f,
        np.zeros(H),
        jac=True,
        method="L-BFGS-B",
        bounds=[(-1, 1)] * H,
        options={"ftol": 1e-16, "gtol": 1e-13, "maxiter": 10_000},
    )
    sol = solve(
        A_STABLE, B_P, r, solver, u_max=u_max, y_past=y_past, u_past=u_past,
        a_prev=a_prev,
    )  # fmt: skip
    assert np.any(np.abs(ref.x) > 1 - 1e-9), "case must exercise the bounds"
    direct = cost_of(
        sol.actions,
        simulate(A_seq, B_seq, sol.actions, u_max, y_past, u_past),
        r,
        a_prev,
    )
    assert sol.cost == pytest.approx(direct, rel=1e-12)
    assert sol.cost == pytest.approx(ref.fun, rel=1e-6)
    assert sol.cost <= ref.fun * (1 + 1e-9)
    np.testing.assert_allclose(sol.actions, ref.x, atol=1e-4)


@pytest.mark.parametrize("solver", SOLVERS)
def test_one_step_delay_plant_solved_by_hand(solver):
    # y(k+1) = b u(k), b u_max = 0.1 m: a = r / 0.1 where |r| <= 0.1, else sign(r)
    r = np.array([0.05, -0.03, 0.2, -0.15, 0.1])
    sol = solve([1.0], [0.0, 0.01], r, solver, u_max=10.0, **W0)
    np.testing.assert_allclose(sol.actions, [0.5, -0.3, 1.0, -1.0, 1.0], atol=1e-7)
    np.testing.assert_allclose(sol.positions, [0.05, -0.03, 0.1, -0.1, 0.1], atol=1e-9)
    # errors 0, 0, 0.1, -0.05, 0 m -> (10)^2 + (5)^2
    assert sol.cost == pytest.approx(125.0, rel=1e-7)
    trackable = solve([1.0], [0.0, 0.01], r[:2], solver, **W0)
    assert trackable.cost == pytest.approx(0.0, abs=1e-10)
    np.testing.assert_allclose(trackable.positions, r[:2], atol=1e-9)


@pytest.mark.parametrize("H, n", [(2, 201), (3, 101)])
def test_no_grid_point_beats_the_qp(H, n):
    u_max = 1.0
    r = np.array([0.03, -0.01, 0.02])[:H]
    A_seq, B_seq = np.tile(A_H, (H, 1)), np.tile(B_P, (H, 1))
    M, y_free = response_matrix(A_seq, B_seq, u_max, np.zeros(3), np.zeros(2))
    grid = np.linspace(-1.0, 1.0, n)
    pts = np.array(list(itertools.product(grid, repeat=H)))
    Y = pts @ M.T + y_free
    da = np.diff(pts, axis=1, prepend=0.0)
    costs = (
        (((r - Y) / 0.01) ** 2).sum(1) + 0.01 * (pts**2).sum(1) + 0.01 * (da**2).sum(1)
    )
    sol = solve_tracking_qp(A_H, B_P, r, u_max=u_max)
    assert np.any(np.abs(sol.actions) == 1.0), "case must exercise the bounds"
    assert sol.cost <= costs.min() + 1e-9
    # the grid point nearest the optimum is within h/2 per axis (and on the active
    # bounds exactly), so the grid cannot be worse than 1/2 lmax(Q) H (h/2)^2
    D = np.eye(H) - np.eye(H, k=-1)
    Q = 2 * (M.T @ M / 0.01**2 + 0.01 * np.eye(H) + 0.01 * D.T @ D)
    h = grid[1] - grid[0]
    assert (
        costs.min() - sol.cost <= 0.5 * np.linalg.eigvalsh(Q).max() * H * (h / 2) ** 2
    )


@pytest.mark.parametrize("u_max", [10.0, 1.0])
def test_long_horizon_paper_schedule(u_max):
    N = 1000
    A_seq, B_seq = paper_rows(N)
    r = square_reference(N + 1)[1:]
    sol = solve_tracking_qp(A_seq, B_seq, r, u_max=u_max)
    assert isinstance(sol, TrackingQPSolution)
    assert sol.solver == "clarabel" and sol.status == "Solved"
    a, y = np.asarray(sol.actions), np.asarray(sol.positions)
    assert a.shape == y.shape == (N,)
    assert np.all(np.abs(a) <= 1 + 1e-9)
    assert np.array_equal(a.astype(np.float32).astype(np.float64), a)
    np.testing.assert_array_equal(sol.voltages, a * u_max)
    assert sol.cost == pytest.approx(cost_of(a, y, r), rel=1e-12)
    # the returned positions obey the plant's difference equation at every step
    # (a forward re-simulation through the unstable H' would only show rounding
    # errors amplified by 1.22**500, so check the one-step equations instead)
    assert np.max(np.abs(plant_residual(A_seq, B_seq, y, a * u_max))) < 1e-14
    # before the change the plant is stable: a plain re-simulation agrees
    np.testing.assert_allclose(
        simulate(A_seq[:400], B_seq[:400], a[:400], u_max, np.zeros(3), np.zeros(2)),
        y[:400],
        atol=1e-10,
    )
    if u_max == 1.0:
        assert np.sum(np.abs(a) == 1.0) > 50, "case must exercise the bounds"

    # Local optimality: perturb along directions that satisfy the plant equations
    # exactly and have compact support: for a short random w, du = A(q) w and
    # dy = B(q) w obey A dy = B du (A and B commute where A is constant, so the
    # window must not straddle the change). Keep the directions that stay in the
    # box (near saturated actions, only the sign that moves them inward, if any).
    rng = np.random.default_rng(0)
    base = cost_of(a, y, r)
    L = 8
    starts = [k for k in range(N - L - 4) if not k <= 499 < k + L + 4]
    tried = 0
    for _ in range(120):
        start = int(rng.choice(starts))
        w = np.zeros(N)
        w[start : start + L] = rng.standard_normal(L) * 1e-3
        du = np.convolve(w, A_seq[start])[:N]  # du_j = sum_i A_i w_{j-i}
        dy = np.convolve(w, B_P)[1 : N + 1]  # dy_j = sum_l B_l w_{j+1-l}
        assert np.max(np.abs(plant_residual(A_seq, B_seq, dy, du))) < 1e-15
        da = du / u_max
        for eps in (1.0, -1.0, 0.1, -0.1, 0.01, -0.01):
            a2 = a + eps * da
            if np.any(np.abs(a2) > 1.0):
                continue
            tried += 1
            # tight: with u_max = 1 the cost is mostly unavoidable saturated error,
            # and a solution optimal for a 2x action_rate_weight only loses 1e-11
            assert cost_of(a2, y + eps * dy, r) >= base * (1 - 1e-13)
    assert tried >= 40


@pytest.mark.parametrize("A", [A_STABLE, A_H2], ids=["stable", "unstable"])
def test_solvers_agree_on_short_horizons(A):
    rng = np.random.default_rng(1)
    for _ in range(5):
        H = int(rng.integers(5, 30))
        r = 0.03 * rng.standard_normal(H)
        kw = dict(
            u_max=1.0,
            y_past=0.01 * rng.standard_normal(3),
            u_past=rng.uniform(-1, 1, 2),
            a_prev=float(rng.uniform(-1, 1)),
        )
        sols = [solve(A, B_P, r, s, **kw) for s in SOLVERS]
        costs = [s.cost for s in sols]
        assert max(costs) - min(costs) <= 1e-6 * max(costs)
        np.testing.assert_allclose(sols[1].actions, sols[0].actions, atol=1e-4)


def test_input_errors_name_the_bad_value():
    r = np.zeros(4)
    with pytest.raises(ValueError, match="monic"):
        solve_tracking_qp([2.0, 0.5], B_P, r)
    with pytest.raises(ValueError, match=r"B\[:, 0\] == 0"):
        solve_tracking_qp(A_H, [0.1, 0.01], r)
    with pytest.raises(ValueError, match="y_past must be 1-D with at least na = 3"):
        solve_tracking_qp(A_H, B_P, r, y_past=[0.0])
    with pytest.raises(ValueError, match="u_past must be 1-D with at least nb - 1 = 2"):
        solve_tracking_qp(A_H, B_P, r, u_past=[0.0])
    with pytest.raises(ValueError, match=r"A_seq must have shape \(H, n\+1\)"):
        solve_tracking_qp(np.tile(A_H, (3, 1)), B_P, r)
    with pytest.raises(ValueError, match="action_weight must be finite and >= 0"):
        solve_tracking_qp(A_H, B_P, r, action_weight=-1.0)
    with pytest.raises(ValueError, match="reference must be finite"):
        solve_tracking_qp(A_H, B_P, [0.0, np.nan])


# ------------------------------------------------------------------------- the env
gym = pytest.importorskip("gymnasium")
pytest.importorskip("eha_gym.env")
import eha_gym  # noqa: E402,F401


def run_actions(env, actions, seed=0, options=None):
    env.reset(seed=seed, options=options)
    total = 0.0
    for a in actions:
        _, _, terminated, truncated, info = env.step(np.array([a], dtype=np.float32))
        total += info["cost"]
        if terminated or truncated:
            break
    return total


def run_controller(env, ctrl, seed=0, options=None):
    obs, _ = env.reset(seed=seed, options=options)
    total, start, positions = 0.0, True, []
    while True:
        action, _ = ctrl.predict(obs, episode_start=start)
        start = False
        obs, _, terminated, truncated, info = env.step(action)
        total += info["cost"]
        positions.append(info["position"])
        if terminated or truncated:
            return total, np.array(positions)


@pytest.mark.parametrize("u_max", [10.0, 1.0])
def test_clairvoyant_optimum_bounds_and_replays(u_max):
    env = gym.make("EHA-v0", u_max=u_max)
    opt = clairvoyant_optimum(env, seed=0)
    N = env.unwrapped.max_steps
    assert opt.actions.shape == (N,)
    zero = run_actions(env, np.zeros(N))
    rng = np.random.default_rng(0)
    rand = [run_actions(env, rng.uniform(-1, 1, N)) for _ in range(3)]
    assert opt.cost <= zero and opt.cost <= min(rand)
    # open-loop replay through the env, float32 actions, through the unstable H'
    replay = run_actions(env, opt.actions)
    assert replay == pytest.approx(opt.cost, rel=1e-9)


def test_clairvoyant_optimum_leaves_the_callers_env_alone():
    env, twin = gym.make("EHA-v0"), gym.make("EHA-v0")
    for e in (env, twin):
        e.reset(seed=5)
        for _ in range(10):
            e.step(np.array([0.1], np.float32))
    clairvoyant_optimum(env, seed=0, options={"change_time": 10.0})
    a = np.array([-0.2], np.float32)
    (obs1, r1, *_), (obs2, r2, *_) = env.step(a), twin.step(a)
    np.testing.assert_array_equal(obs1, obs2)
    assert r1 == r2


def test_clairvoyant_optimum_follows_the_options():
    env = gym.make("EHA-v0")
    opts = {"reference": np.full(2000, 0.02), "change_time": 10.0}
    opt = clairvoyant_optimum(env, seed=0, options=opts)
    assert run_actions(env, opt.actions, options=opts) == pytest.approx(
        opt.cost, rel=1e-9
    )
    assert opt.cost < clairvoyant_optimum(env, seed=0).cost


def test_clairvoyant_optimum_rejects_non_arx_and_bad_kwargs():
    class PhysicsEnv:
        max_steps, dt, u_max = 10, 0.05, 10.0

        def reset(self, *, seed=None, options=None):
            return None, {}

        def plant_polynomials(self):
            raise NotImplementedError("physics plant")

    with pytest.raises(ValueError, match="needs an ARX plant"):
        clairvoyant_optimum(PhysicsEnv())


# ------------------------------------------------------------------------- the MPC
def test_oracle_mpc_reaches_a_constant_reference_without_offset():
    env = gym.make("EHA-v0", preview_length=5)
    opts = {"reference": np.full(2000, 0.03)}
    _, y = run_controller(env, OracleMPCController(env=env), options=opts)
    # y[k] is y(k+1); both before (H) and after (H') the change at sample 500
    assert np.max(np.abs(y[400:499] - 0.03)) < 1e-6
    assert np.max(np.abs(y[900:] - 0.03)) < 1e-6


def _record_solves(monkeypatch):
    """Record (horizon, solver used) of every QP the MPC solves."""
    solves = []

    solve = OracleMPCController._solve

    def spy(self, A, B, reference, *args):
        sol = solve(self, A, B, reference, *args)
        solves.append((len(reference), sol.solver))
        return sol

    monkeypatch.setattr(OracleMPCController, "_solve", spy)
    return solves


def _old_step_solve(self, A, B, reference, y_past, u_past, a_prev, x0):
    """The MPC's step before the condensed cache: solve_tracking_qp every step."""
    return solve_tracking_qp(
        A, B, reference, u_max=self.u_max, **asdict(self.weights), y_past=y_past,
        u_past=u_past, a_prev=a_prev,
    )  # fmt: skip


def _qp_case(rng, rows, big):
    """Rows of a random window of the paper's schedule, a past and a reference."""
    A = np.array([A_H if j < rows else A_H2 for j in range(10)])
    B = np.tile(B_P, (10, 1))
    scale = 0.3 if big else 0.003  # m: saturating steps, or small ones
    ref = np.full(10, rng.uniform(-scale, scale))
    return A, B, ref, rng.normal(0, 1e-3, 3), rng.normal(0, 1.0, 2), rng.uniform(-1, 1)


def test_condensed_qp_matches_solve_tracking_qp():
    rng = np.random.default_rng(7)
    w = RewardWeights()
    statuses = set()
    for case in range(40):
        A, B, ref, yp, up, ap = _qp_case(rng, case % 11, big=case % 2 == 1)
        x0 = None if case % 3 == 0 else rng.uniform(-1, 1, 10)
        qp = CondensedQP.build(A, B, 10.0, w)
        new = qp.solve(ref, yp, up, ap, x0)
        old = solve_tracking_qp(A, B, ref, y_past=yp, u_past=up, a_prev=ap)
        statuses.add(new.status)
        np.testing.assert_allclose(new.actions, old.actions, rtol=0, atol=1e-9)
        assert new.objective == pytest.approx(old.objective, rel=1e-9, abs=1e-12)
        assert new.cost == pytest.approx(old.cost, rel=1e-9, abs=1e-12)
        assert new.replay == old.replay
        np.testing.assert_allclose(new.positions, old.positions, rtol=1e-9, atol=1e-15)
    assert statuses == {"closed-form", "solved"}  # both paths were compared
    # The comparison has teeth: a Hessian wrong by 1e-6 relative is caught.
    A, B, ref, yp, up, ap = _qp_case(rng, 4, big=False)
    qp = CondensedQP.build(A, B, 10.0, w)
    bad = dataclasses.replace(qp, gain=qp.gain * (1 + 1e-6))
    old = solve_tracking_qp(A, B, ref, y_past=yp, u_past=up, a_prev=ap)
    got = bad.solve(ref, yp, up, ap)
    assert got.status == "closed-form"
    assert np.max(np.abs(got.actions - old.actions)) > 1e-9


@pytest.mark.parametrize("preview", [0, 10])
def test_oracle_mpc_episode_equals_the_per_step_qp(preview, monkeypatch):
    env = gym.make("EHA-v0", preview_length=preview)
    fast = [run_controller(env, OracleMPCController(env=env), seed=s) for s in (0, 1)]
    monkeypatch.setattr(OracleMPCController, "_solve", _old_step_solve)
    for seed, (cost, y) in enumerate(fast):
        cost_old, y_old = run_controller(env, OracleMPCController(env=env), seed=seed)
        assert cost == pytest.approx(cost_old, rel=1e-9)
        np.testing.assert_allclose(y, y_old, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("preview", [0, 10])
def test_oracle_mpc_cost_is_above_the_clairvoyant_optimum(preview, monkeypatch):
    env = gym.make("EHA-v0", preview_length=preview)
    opt = clairvoyant_optimum(env, seed=0)
    mpc = OracleMPCController(env=env)
    assert mpc.horizon == max(preview, 10)
    solves = _record_solves(monkeypatch)
    cost, _ = run_controller(env, mpc)
    # What keeps the episode cheap, counted instead of timed: one QP a step, each on
    # the condensed (dense) path with the controller's horizon, cut only at the end.
    N = env.unwrapped.max_steps
    H = mpc.horizon
    assert H <= DENSE_MAX_HORIZON
    assert solves == [(min(H, N - k), "dense") for k in range(N)]
    assert cost >= opt.cost * (1 - 1e-9)
    if preview == 10:  # it sees every step coming: close to the bound
        assert cost <= 1.01 * opt.cost
    # a second episode through the same controller gives the same cost
    assert run_controller(env, mpc)[0] == pytest.approx(cost, rel=1e-12)


def test_oracle_mpc_under_evaluate_policy():
    sb3_eval = pytest.importorskip("stable_baselines3.common.evaluation")
    env = gym.make("EHA-v0", preview_length=10, reward="cost")
    cost_env, _ = run_controller(env, OracleMPCController(env=env))
    # SB3's loop: DummyVecEnv, batched observations, episode_start flags; its
    # float32 reward buffer limits the agreement to ~1e-6 (Monitor rounds to 1e-6)
    mpc = OracleMPCController(env=env)
    mean, _ = sb3_eval.evaluate_policy(mpc, env, n_eval_episodes=1, warn=False)
    assert -mean == pytest.approx(cost_env, rel=1e-5)


def test_oracle_mpc_input_errors():
    env = gym.make("EHA-v0")
    with pytest.raises(ValueError, match="horizon must be a positive integer"):
        OracleMPCController(env=env, horizon=0)
    mpc = OracleMPCController(env=env)
    obs, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match="batch of 2"):
        mpc.predict(np.stack([obs, obs]))
    action, _ = mpc.predict(obs[None, :], episode_start=np.array([True]))
    assert action.shape == (1, 1) and action.dtype == np.float32
