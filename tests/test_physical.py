"""Tests of the physics-based plant (eha_gym.core.physical).

Independent references: scipy's Radau integrator, central finite differences of the
nonlinear derivatives, hand-derived creep and flow-gain formulas, and a batch least
squares ARX fit written here (not the module's).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from eha_gym.core.physical import (
    CONVERGENCE_TOLERANCE,
    DEFAULT_SUBSTEPS,
    NX,
    PhysicalParams,
    PhysicalPlant,
    default_physical_schedule,
    derivatives,
    identification_experiment,
    initial_state,
    jacobian,
    linearize,
    merritt_model,
    reference_arx,
    step_batch,
)

H = np.array([-1.841, 0.9311, -0.08952, 0.01176, -0.01463, 0.00589])
H_PRIME = np.array([-1.952, 0.9821, -0.10952, 0.01176, -0.01463, 0.00589])
H_POLES = np.array([0.9976, 0.7185, 0.1249])


def own_arx3(u: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Batch LS on phi(k) = [-y(k-1), -y(k-2), -y(k-3), u(k-1), u(k-2), u(k-3), 1]."""
    rows, target = [], []
    for k in range(3, len(y)):
        rows.append(
            [-y[k - 1], -y[k - 2], -y[k - 3], u[k - 1], u[k - 2], u[k - 3], 1.0]
        )
        target.append(y[k])
    sol, *_ = np.linalg.lstsq(np.array(rows), np.array(target), rcond=None)
    return sol[:6]


def poles(theta: np.ndarray) -> np.ndarray:
    r = np.roots(np.r_[1.0, theta[:3]])
    return r[np.argsort(-r.real)]


def random_commands(seed: int, n: int, amplitude: float) -> np.ndarray:
    rng = np.random.default_rng(seed)
    holds = rng.integers(1, 5, size=n)
    return np.repeat(rng.uniform(-amplitude, amplitude, size=n), holds)[:n]


def closed_loop_positions(
    p: PhysicalParams, cmd: np.ndarray, substeps: int
) -> np.ndarray:
    plant = PhysicalPlant(p, substeps=substeps)
    y = [plant.reset(np.random.default_rng(0))]
    for c in cmd:
        u = float(np.clip(c - 30.0 * (y[-1] - 0.075), -10.0, 10.0))
        y.append(plant.step(u))
    return np.array(y)


# ------------------------------------------------------------------ integration


def test_halving_substep_changes_50s_trajectory_below_tolerance() -> None:
    p = PhysicalParams()
    cmd = random_commands(0, 1000, 1.0)
    y1 = closed_loop_positions(p, cmd, DEFAULT_SUBSTEPS)
    y2 = closed_loop_positions(p, cmd, 2 * DEFAULT_SUBSTEPS)
    y4 = closed_loop_positions(p, cmd, 4 * DEFAULT_SUBSTEPS)
    # the trajectory moves (tens of mm), stays off the stops, and converges
    assert np.ptp(y1) > 0.03 and y1.min() > 0.0 and y1.max() < 0.15
    d12 = np.max(np.abs(y1 - y2))
    d24 = np.max(np.abs(y2 - y4))
    assert d12 < CONVERGENCE_TOLERANCE
    assert d24 < d12 / 2.0  # second order: ~ d12 / 4


@pytest.mark.usefixtures("kernel")
def test_ros2_matches_radau_reference() -> None:
    p = PhysicalParams()
    x = initial_state(p, 0.075)
    xr = x.copy()
    atol = np.array([1e-12, 1e-10, 1e-2, 1e-2, 1e-12, 1e-12])
    for k in range(20):
        u = 0.5 * math.sin(0.6 * k)
        x = step_batch(p, x, u)
        sol = solve_ivp(
            lambda t, z, u=u: derivatives(p, z, u),
            (0.0, 0.05),
            xr,
            method="Radau",
            rtol=1e-10,
            atol=atol,
        )
        xr = sol.y[:, -1]
        assert abs(x[0] - xr[0]) < 5e-5, k
        assert abs(x[2] - xr[2]) < 5e4 and abs(x[3] - xr[3]) < 5e4, k
        np.testing.assert_allclose(x[4:], xr[4:], atol=1e-9)


@pytest.mark.usefixtures("kernel")
def test_end_stops_and_pressure_bounds_under_random_commands() -> None:
    p = PhysicalParams()
    plant = PhysicalPlant(p)
    plant.reset(np.random.default_rng(0))
    cmd = random_commands(7, 2000, 10.0)
    ys, pas, pbs = [], [], []
    for u in cmd:
        ys.append(plant.step(float(u)))
        info = plant.state_info()
        pas.append(info["pressure_a"])
        pbs.append(info["pressure_b"])
    ys, pas, pbs = np.array(ys), np.array(pas), np.array(pbs)
    assert (
        np.all(np.isfinite(ys))
        and np.all(np.isfinite(pas))
        and np.all(np.isfinite(pbs))
    )
    assert ys.min() >= 0.0 and ys.max() <= 0.15
    # the commands are strong enough to reach both stops (else the test proves little)
    assert np.any(ys == 0.0) and np.any(ys == 0.15)
    for pr in (pas, pbs):
        assert pr.min() >= p.tank_pressure and pr.max() <= p.supply_pressure
    # same in the batched path
    x = np.stack([initial_state(p, 0.075)] * 3)
    for k in range(300):
        x = step_batch(p, x, cmd[k : k + 3] if k + 3 <= len(cmd) else cmd[:3])
        assert np.all((x[:, 0] >= 0.0) & (x[:, 0] <= 0.15))
        assert np.all((x[:, 2:4] >= p.tank_pressure) & (x[:, 2:4] <= p.supply_pressure))


def test_zero_command_at_rest_drifts_only_by_leakage_creep() -> None:
    p = PhysicalParams()
    plant = PhysicalPlant(p)
    y0 = plant.reset(np.random.default_rng(0))
    for _ in range(1000):
        y = plant.step(0.0)
    x0 = initial_state(p, 0.075)
    # creep by hand: (A_a - A_b) v = -C_e (p_a + p_b), pressures of the resting state
    creep = p.external_leakage * (x0[2] + x0[3]) / (p.piston_area - p.annulus_area)
    drift = y0 - y
    assert 0.0 < drift < 1e-3  # documented bound: 1 mm in 50 s
    assert drift == pytest.approx(creep * 50.0, rel=0.1)
    # without a static load, rest is an exact equilibrium
    q = replace(p, gravity=0.0)
    plant = PhysicalPlant(q)
    plant.reset(np.random.default_rng(0))
    for _ in range(1000):
        y = plant.step(0.0)
    assert abs(y - 0.075) < 1e-12


# ------------------------------------------------------------------ linearisation


def moving_operating_points(
    cases: tuple[tuple[float, float], ...] = (
        (0.8, 0.04),
        (-0.8, 0.11),
        (2.0, 0.03),
        (-1.5, 0.12),
    ),
) -> list[tuple[np.ndarray, float]]:
    p = PhysicalParams()
    ops = []
    for u, y0 in cases:
        x = initial_state(p, y0)
        for _ in range(4):  # 0.2 s: steady motion, still mid-stroke
            x = step_batch(p, x, u)
        assert 0.02 < x[0] < 0.13 and abs(x[1]) > 0.04
        ops.append((x, u))
    return ops


# small spool openings: the valve's K_c is small, Merritt's assumptions hold
SMALL_OPENINGS = ((0.3, 0.06), (-0.3, 0.09), (0.5, 0.06), (-0.5, 0.09))


@pytest.mark.parametrize("index", range(4))
def test_jacobian_matches_central_differences(index: int) -> None:
    p = PhysicalParams()
    x, u = moving_operating_points()[index]
    A, B = jacobian(p, x, u)
    scale = np.array([1e-3, 1e-3, 1e5, 1e5, 1e-3, 1e-3])
    eps = 1e-4 * scale
    for j in range(NX):
        dx = np.zeros(NX)
        dx[j] = eps[j]
        fd = (derivatives(p, x + dx, u) - derivatives(p, x - dx, u)) / (2 * eps[j])
        tol = 1e-5 * np.max(np.abs(A * scale[None, :]), axis=1) / scale[j] + 1e-12
        assert np.all(np.abs(A[:, j] - fd) <= tol), (j, A[:, j], fd)
    du = 1e-4
    fd_u = (derivatives(p, x, u + du) - derivatives(p, x, u - du)) / (2 * du)
    np.testing.assert_allclose(B[:, 0], fd_u, rtol=1e-6, atol=1e-12)
    A2, B2, C, D = linearize(p, x, u)
    np.testing.assert_array_equal(A2, A)
    np.testing.assert_array_equal(C, [[1.0, 0, 0, 0, 0, 0]])
    assert D.shape == (1, 1) and D[0, 0] == 0.0


@pytest.mark.parametrize("index", range(4))
def test_merritt_omega_matches_hydraulic_eigenvalue(index: int) -> None:
    p = PhysicalParams()
    x, u = moving_operating_points(SMALL_OPENINGS)[index]
    A, _, _, _ = linearize(p, x, u)
    lam = np.linalg.eigvals(A)
    pair = lam[np.abs(lam.imag) > 1.0]
    assert pair.size == 2  # the hydraulic mode is an underdamped pair
    m = merritt_model(p, x, u)
    assert np.abs(pair[0]) == pytest.approx(m.omega_n, rel=0.03)
    # damping of the pair versus Merritt's xi
    xi_eig = -pair[0].real / abs(pair[0])
    assert xi_eig == pytest.approx(m.xi, rel=0.15)
    # flow gain by hand (regRoot ~ sqrt far from zero drop): s > 0 opens P->A, B->T
    s_pos = x[4] > 0
    Kv = p.flow_coefficient
    if s_pos:
        kq = 0.5 * Kv * (math.sqrt(p.supply_pressure - x[2]) + math.sqrt(x[3]))
    else:
        kq = 0.5 * Kv * (math.sqrt(x[2]) + math.sqrt(p.supply_pressure - x[3]))
    assert m.K_q == pytest.approx(kq / p.rated_voltage, rel=0.01)


# ------------------------------------------------------------------ calibration


def test_identified_arx_poles_close_to_H() -> None:
    p = PhysicalParams()
    u, y = identification_experiment(p)
    assert y.min() > 0.02 and y.max() < 0.13  # stays off the end stops
    theta = own_arx3(u, y)
    z = poles(theta)
    assert np.all(np.abs(z.imag) < 1e-12)  # three real poles, like H
    # documented distance to H's poles 0.9976, 0.7185, 0.1249
    assert abs(z[0].real - H_POLES[0]) < 0.002
    assert abs(z[1].real - H_POLES[1]) < 0.01
    assert abs(z[2].real - H_POLES[2]) < 0.02
    # near-integrator gain per volt, as H's 0.243 m/s/V
    gain = theta[3:].sum() / ((1 - z[1].real) * (1 - z[2].real)) / 0.05
    assert gain == pytest.approx(0.243, rel=0.05)
    # the module's reference model is this same identification
    np.testing.assert_allclose(reference_arx(p), theta, rtol=1e-8, atol=1e-12)
    plant = PhysicalPlant(p)
    np.testing.assert_allclose(plant.theta, theta, rtol=1e-8, atol=1e-12)


@pytest.mark.parametrize("seed", [1, 2])
def test_identified_poles_robust_to_excitation_seed(seed: int) -> None:
    u, y = identification_experiment(PhysicalParams(), seed=seed)
    z = poles(own_arx3(u, y)).real
    assert np.all(np.abs(z - H_POLES) < [0.003, 0.01, 0.03])


def test_default_change_moves_model_about_as_much_as_H_to_H_prime() -> None:
    sched = default_physical_schedule()
    assert [t for t, _ in sched] == [0.0, 25.0]
    (_, p0), (_, p1) = sched
    assert p1.mass == pytest.approx(0.5 * p0.mass)
    ref = np.linalg.norm(H_PRIME - H) / np.linalg.norm(H)  # 6.0 %
    th0 = own_arx3(*identification_experiment(p0))
    th1 = own_arx3(*identification_experiment(p1))
    rel = np.linalg.norm(th1 - th0) / np.linalg.norm(th0)
    assert 0.5 * ref < rel < 1.5 * ref


def test_plant_schedule_switches_at_the_new_sample_time() -> None:
    sched = default_physical_schedule()
    plant = PhysicalPlant(sched)
    plant.reset(np.random.default_rng(0))
    assert plant.position_limits == (0.0, 0.15)
    for _ in range(499):
        plant.step(0.0)
    assert plant.params is sched[0][1]
    plant.step(0.0)  # y(500) at t = 25 s is computed with the changed params
    assert plant.params is sched[1][1]
    assert not np.allclose(plant.theta, reference_arx(sched[0][1]))
    plant.reset(np.random.default_rng(0))
    assert plant.params is sched[0][1] and plant.time == 0.0


# ------------------------------------------------------------------ batch


@pytest.mark.usefixtures("kernel")
def test_step_batch_equals_single_plants() -> None:
    p = PhysicalParams()
    q = replace(p, mass=50.0)
    n = 4
    cmds = np.stack([random_commands(s, 40, 3.0) for s in range(n)], axis=1)
    plants = [PhysicalPlant(p) for _ in range(n)]
    for pl in plants:
        pl.reset(np.random.default_rng(0))
    x = np.stack([initial_state(p, 0.075)] * n)
    xm = x.copy()
    for k in range(40):
        ys = [pl.step(float(cmds[k, i])) for i, pl in enumerate(plants)]
        x = step_batch(p, x, cmds[k])
        np.testing.assert_allclose(x[:, 0], ys, rtol=0, atol=1e-13)
        for i, pl in enumerate(plants):
            np.testing.assert_allclose(x[i], pl.state, rtol=1e-11, atol=1e-9)
        # per-row parameters: rows 1 and 3 use q
        xm_new = step_batch([p, q, p, q], xm, cmds[k])
        for i in range(n):
            single = step_batch(q if i % 2 else p, xm[i], cmds[k, i])
            np.testing.assert_allclose(xm_new[i], single, rtol=1e-12, atol=1e-9)
        xm = xm_new


def test_derivatives_shapes_and_rest() -> None:
    p = replace(PhysicalParams(), gravity=0.0)
    x0 = initial_state(p, 0.075)
    assert np.all(derivatives(p, x0, 0.0) == 0.0)
    batch = np.stack([x0] * 5).reshape(5, NX)
    assert derivatives(p, batch, np.zeros(5)).shape == (5, NX)
    assert derivatives(p, batch[None], np.zeros((1, 5))).shape == (1, 5, NX)


# ------------------------------------------------------------------ validation


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"rod_diameter": 0.05}, r"rod_diameter must be smaller than bore_diameter"),
        (
            {"bore_diameter": -0.04},
            r"bore_diameter must be a finite positive number, got -0.04",
        ),
        ({"mass": 0.0}, r"mass must be a finite positive number, got 0.0"),
        ({"bulk_modulus": float("nan")}, r"bulk_modulus must be a finite positive"),
        (
            {"internal_leakage": -1e-12},
            r"internal_leakage must be a finite non-negative",
        ),
        ({"tank_pressure": 5e6}, r"tank_pressure must be below supply_pressure"),
        (
            {"spring_neutral_position": 0.2},
            r"spring_neutral_position must lie in \[0, stroke",
        ),
        ({"gravity": float("inf")}, r"gravity must be finite"),
        ({"tau_spool": "fast"}, r"tau_spool must be a real number, got 'fast'"),
    ],
)
def test_params_validation(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        PhysicalParams(**kwargs)


@pytest.mark.usefixtures("kernel")
def test_api_errors() -> None:
    p = PhysicalParams()
    with pytest.raises(
        ValueError, match=r"position must lie in \[0, stroke=0.15\] m, got 0.2"
    ):
        initial_state(p, 0.2)
    with pytest.raises(ValueError, match=r"above supply_pressure"):
        initial_state(replace(p, mass=1000.0), 0.075)
    plant = PhysicalPlant(p)
    plant.reset(np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"u must be a finite valve voltage, got nan"):
        plant.step(float("nan"))
    with pytest.raises(
        ValueError, match=r"x must have shape \(\.\.\., 6\), got \(3, 5\)"
    ):
        step_batch(p, np.zeros((3, 5)), np.zeros(3))
    with pytest.raises(ValueError, match=r"substeps must be an integer >= 1, got 0"):
        step_batch(p, initial_state(p), 0.0, substeps=0)
    with pytest.raises(ValueError, match=r"schedule must start at time 0.0, got 1.0"):
        PhysicalPlant([(1.0, p)])
    with pytest.raises(
        ValueError, match=r"schedule times must be finite and increasing"
    ):
        PhysicalPlant([(0.0, p), (5.0, p), (5.0, p)])
    with pytest.raises(ValueError, match=r"is not a PhysicalParams"):
        PhysicalPlant([(0.0, p), (5.0, "p")])  # type: ignore[list-item]


# ------------------------------------------------- shared numerics (eha_gym.core.rig)


def test_rig_3x3_solve_matches_numpy_on_a_batch() -> None:
    """inverse3/solve3 (the one W solve of v0's and v1's ROS2) against LAPACK.

    Mutations that fail it: a cofactor with the wrong sign (m12 = w12 w33 - w13 w32),
    or idet from a row other than the first.
    """
    from eha_gym.core import rig

    gen = np.random.default_rng(5)
    w = gen.normal(size=(50, 3, 3)) + 3.0 * np.eye(3)
    r = gen.normal(size=(50, 3))
    m = rig.inverse3(*(w[:, i, j] for i in range(3) for j in range(3)))
    got = np.stack(rig.solve3(m, r[:, 0], r[:, 1], r[:, 2]), axis=-1)
    np.testing.assert_allclose(
        got, np.linalg.solve(w, r[..., None])[..., 0], rtol=1e-12
    )


def test_rig_ros2_update_and_identification_loop_inputs() -> None:
    """ros2_update is x + h (1.5 k1 + 0.5 k2); the loop names a bad n_samples/hold."""
    from eha_gym.core import rig

    k1, k2 = (4.0, 0.0, 2.0, 0.0), (0.0, 8.0, 0.0, -4.0)
    assert rig.ros2_update((1.0, 2.0, 0.0, 1.0), k1, k2, 0.5) == (4.0, 4.0, 1.5, 0.0)
    plant = PhysicalPlant(PhysicalParams())
    with pytest.raises(ValueError, match=r"n_samples must be >= 4, got 3"):
        rig.identification_loop(plant, (3, 0.7, 2, 0), 0.075, 30.0, 10.0)
    with pytest.raises(ValueError, match=r"hold must be >= 1, got 0"):
        rig.identification_loop(plant, (10, 0.7, 0, 0), 0.075, 30.0, 10.0)


def test_v0_and_v1_share_one_solver_and_backend() -> None:
    """Issue 12: one implementation of the ROS2 solve, backend and checks."""
    from eha_gym.core import hydraulics, physical, rig

    for mod in (physical, hydraulics):
        src = open(mod.__file__, encoding="utf-8").read()
        assert "m11 = w22 * w33" not in src  # the cofactor solve lives in rig only
        assert "def _check_substeps" not in src and "def _where_scalar" not in src
    assert physical.PhysicalPlant.time is rig.RigPlant.time
    assert hydraulics.HydraulicPlant.time is rig.RigPlant.time
