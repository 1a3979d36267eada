"""Tests of the v1 rig (eha_gym.core.hydraulics, EHA-Physical-v1).

Every expected value is derived by hand from the physics (force balances, orifice and
continuity laws, the play operator, the rate-limited lag) or computed by an
independent method (scipy's root finder for the pressure law, a 400-sub-step
reference run), never copied from the code's output.
"""

from __future__ import annotations

import math
import re
from dataclasses import fields, replace

import gymnasium as gym
import numpy as np
import pytest
from scipy.optimize import brentq

import eha_gym
from eha_gym.core.hydraulics import (
    ACCURACY,
    DEFAULT_SUBSTEPS,
    RANGES,
    HydraulicParams,
    HydraulicPlant,
    PlantFailure,
    chamber_pressures,
    initial_state,
    normalise_schedule,
    oil_volumes,
    reference_arx,
    step_batch,
)

P0 = 101_325.0
NOM = HydraulicParams()
# a leak-free, overlapped valve: at |u| below the lap no oil enters or leaves
SEALED = replace(NOM, lap=0.2, null_leakage=0.0, internal_leakage=0.0, hysteresis=0.0)


def settle(p: HydraulicParams, u: float, n: int, x0: np.ndarray | None = None):
    plant = HydraulicPlant(p)
    plant.reset()
    if x0 is not None:
        plant._state = tuple(float(e) for e in x0)
    for _ in range(n):
        plant.step(u)
    return plant


def net_force(p: HydraulicParams, plant: HydraulicPlant) -> float:
    i = plant.state_info()
    return i["pressure_a"] * p.piston_area - i["pressure_b"] * p.annulus_area


# ------------------------------------------------------------------ parameters


def test_every_default_lies_in_its_stated_range() -> None:
    names = {f.name for f in fields(HydraulicParams)}
    assert names == set(RANGES), names ^ set(RANGES)
    for f in fields(HydraulicParams):
        lo, hi = RANGES[f.name]
        assert lo <= getattr(NOM, f.name) <= hi, f.name


def test_no_calibration_spring_or_slow_amplifier() -> None:
    names = {f.name for f in fields(HydraulicParams)}
    assert not {"spring_stiffness", "tau_amplifier"} & names
    assert NOM.valve_time_constant <= 0.05  # without spool feedback: <= 150 ms
    assert RANGES["sensor_time_constant"][1] <= 0.032  # a corner at >= 5 Hz
    assert NOM.sensor_time_constant <= 0.032


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"mass": 0.0}, "mass must be positive"),
        ({"lap": 0.7}, "lap must lie in"),
        ({"static_friction": 10.0}, "static_friction must be >= coulomb"),
        ({"bulk_modulus": math.nan}, "bulk_modulus must be finite"),
        ({"air_fraction": -0.1}, "air_fraction must be >= 0"),
        ({"rod_diameter": 0.05}, "rod_diameter must be smaller"),
    ],
)
def test_bad_parameters_are_named(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        HydraulicParams(**kwargs)


def test_bad_schedule_entries_are_named() -> None:
    with pytest.raises(ValueError, match="start at time 0.0"):
        normalise_schedule([(1.0, NOM)])
    with pytest.raises(ValueError, match="not HydraulicParams"):
        normalise_schedule([(0.0, "nominal")])
    with pytest.raises(ValueError, match="ramp"):
        normalise_schedule([(0.0, NOM), (1.0, NOM, -1.0)])
    with pytest.raises(ValueError, match="each ramp must end"):
        normalise_schedule([(0.0, NOM), (1.0, NOM, 5.0), (2.0, NOM)])


# ------------------------------------------------------------------ pressure law


def test_pressure_law_matches_an_independent_root() -> None:
    """P solves V exp(Phi(P)) = m with Phi of the docstring; scipy finds the root."""
    p = NOM
    for pa in (-0.9e5, 0.0, 3e5, 2e6, 1.5e7):
        m, _ = oil_volumes(p, 0.075, pa, 0.0)
        V = p.dead_volume_a + p.piston_area * 0.075

        def g(P: float, V: float = V, m: float = m) -> float:
            phi = (P - P0) / p.bulk_modulus + p.air_fraction * P0 * (1 / P0 - 1 / P)
            return V * math.exp(phi) - m

        P = brentq(g, 1.0, 1e9, xtol=1e-9, rtol=1e-14)
        x = initial_state(p)
        x[2] = m
        got = chamber_pressures(p, x)[0]
        assert got == pytest.approx(P - P0, abs=1e-3)


def test_effective_bulk_modulus_falls_with_entrained_air_at_low_pressure() -> None:
    """1/beta_eff = 1/beta + x0 P0 / P^2: at 1 bar gauge with 0.5 % air,
    1 / (1e-9 + 0.005 * 101325 / 201325^2) = 7.41e7 Pa (1/13 of the oil's)."""
    p = NOM
    V = p.dead_volume_a + p.piston_area * 0.075
    m1, _ = oil_volumes(p, 0.075, 1e5, 0.0)
    m2, _ = oil_volumes(p, 0.075, 1e5 + 10.0, 0.0)
    beta_num = 10.0 / math.log(m2 / m1)
    P = 1e5 + P0
    beta_hand = 1.0 / (1.0 / p.bulk_modulus + p.air_fraction * P0 / P**2)
    assert beta_num == pytest.approx(beta_hand, rel=1e-4)
    assert 7.3e7 < beta_hand < 7.5e7
    del V


def test_oil_in_sealed_chambers_is_conserved_while_the_rod_oscillates() -> None:
    """Valve closed, no leakage: m_a and m_b constant; the mode rings on the oil."""
    x0 = initial_state(SEALED)
    x0[1] = 0.05  # a 50 mm/s kick
    plant = settle(SEALED, 0.0, 4, x0)
    m0 = x0[2:4]
    drift = np.abs(plant.state[2:4] - m0) / m0
    assert np.all(drift <= ACCURACY["oil"])
    assert abs(plant.state[0] - 0.075) < 1e-3  # held by the oil springs


def test_cavitation_floor_without_air_keeps_the_oil() -> None:
    """Air-free oil pulled apart: pressure at P_vap (abs), oil volume untouched."""
    p = replace(SEALED, air_fraction=0.0, load_force=-5000.0, gravity=0.0)
    plant = settle(p, 0.0, 20)
    i = plant.state_info()
    assert i["pressure_a"] == pytest.approx(p.vapour_pressure - P0, abs=1.0)
    m0 = initial_state(p)[2]
    assert plant.state[2] == pytest.approx(m0, rel=1e-12)
    # the cap chamber has grown beyond the oil it holds: a vapour void
    Va = p.dead_volume_a + p.piston_area * plant.state[0]
    assert Va > m0


def test_rod_side_intensifies_above_supply() -> None:
    """Valve closed, 5 kN pulling the rod out: p_b A_b = p_a A_a + F_ext - W > P_s A_b."""
    p = replace(SEALED, load_force=-5000.0)
    plant = settle(p, 0.0, 40)
    i = plant.state_info()
    assert i["pressure_b"] > p.supply_pressure
    W = p.mass * p.gravity + p.load_force
    assert net_force(p, plant) == pytest.approx(W, abs=p.static_friction + 1.0)


def test_cross_port_relief_bounds_the_pressure_difference() -> None:
    """7.5 kN pull less the 981 N weight: p_b - p_a would exceed 80 bar; the relief
    opens there and passes the rod-side oil, A_b v = G_r (p_b - p_a - P_r) (no other
    path: valve sealed)."""
    p = replace(SEALED, load_force=-7500.0)
    plant = settle(p, 0.0, 3)
    i = plant.state_info()
    dp = i["pressure_b"] - i["pressure_a"]
    assert p.relief_pressure < dp < p.relief_pressure + 5e5
    v_hand = p.relief_conductance * (dp - p.relief_pressure) / p.annulus_area
    assert i["velocity"] == pytest.approx(v_hand, rel=0.03)
    assert i["velocity"] > 1e-2


def test_initial_state_is_the_null_creep_of_the_leakage_bridge() -> None:
    """Chamber balances A_a v = G_n (P_s - 2 p_a) - C_i (p_a - p_b), -A_b v =
    G_n (P_s - 2 p_b) + C_i (p_a - p_b) and the force balance with friction; a
    20 kg load, lighter than the 982 N of equal pressures on the area ratio."""
    p = replace(NOM, mass=20.0)
    x = initial_state(p)
    pa, pb = chamber_pressures(p, x)
    v = x[1]
    Gn, Ci, Ps = p.null_leakage, p.internal_leakage, p.supply_pressure
    assert p.piston_area * v == pytest.approx(
        Gn * (Ps - 2 * pa) - Ci * (pa - pb), rel=1e-6
    )
    assert -p.annulus_area * v == pytest.approx(
        Gn * (Ps - 2 * pb) + Ci * (pa - pb), rel=1e-6
    )
    ff = (
        p.coulomb_friction
        + (p.static_friction - p.coulomb_friction)
        * math.exp(-((v / p.stribeck_velocity) ** 2))
    ) * math.tanh(v / p.friction_velocity)
    W = p.mass * p.gravity
    F = pa * p.piston_area - pb * p.annulus_area
    assert F == pytest.approx(W + p.viscous_friction * v + ff, rel=1e-6)
    assert v > 0.0  # equal pressures push a single-rod cylinder out
    plant = settle(p, 0.0, 1)
    assert plant.state_info()["velocity"] == pytest.approx(v, rel=0.01)


# ------------------------------------------------------------------ end stops


@pytest.mark.parametrize("u", [1.0, -1.0])
def test_slow_approach_rests_on_the_stop_with_contact_compliance(u: float) -> None:
    """+-1 V into a stop: penetration = |p_a A_a - p_b A_b - W| / k_s."""
    plant = settle(NOM, u, 80)
    y = plant.state[0]
    depth = y - NOM.stroke if u > 0 else -y
    assert depth > 0.0
    F = net_force(NOM, plant) - NOM.mass * NOM.gravity
    assert depth == pytest.approx(abs(F) / NOM.stop_stiffness, rel=0.02)


@pytest.mark.parametrize(
    ("params", "u", "reason"),
    [
        (NOM, 10.0, "end_stop_impact"),  # full voltage into the top stop
        # a rating below the 40 bar a slow approach builds on the stop
        (replace(NOM, pressure_rating=3.0e6), 1.0, "overpressure"),
    ],
)
def test_failures_end_with_a_reason(params: HydraulicParams, u: float, reason: str):
    plant = HydraulicPlant(params)
    plant.reset()
    with pytest.raises(PlantFailure) as info:
        for _ in range(100):
            plant.step(u)
    assert info.value.reason == reason


# ------------------------------------------------------------------ numerics


def test_default_substeps_match_400_substeps_to_the_stated_accuracy() -> None:
    rng = np.random.default_rng(0)
    n = 120
    cmd = np.repeat(rng.uniform(-3, 3, size=n), rng.integers(1, 5, size=n))[:n]

    def run(sub: int) -> tuple[np.ndarray, np.ndarray]:
        plant = HydraulicPlant(NOM, substeps=sub)
        y = [plant.reset()]
        P = [chamber_pressures(NOM, plant.state)]
        for c in cmd:
            y.append(plant.step(float(np.clip(c - 30 * (y[-1] - 0.075), -10, 10))))
            P.append(chamber_pressures(NOM, plant.state))
        return np.array(y), np.array(P)

    y1, p1 = run(DEFAULT_SUBSTEPS)
    y2, p2 = run(400)
    assert np.max(np.abs(y1 - y2)) <= ACCURACY["position"]
    assert np.max(np.abs(p1 - p2)) <= ACCURACY["pressure"]


def test_batch_and_single_plant_are_the_same_physics() -> None:
    # step_batch's rows and the single plants: the same function on the same
    # floats, compiled or not, so the same bits.
    ps = [NOM, replace(NOM, supply_pressure=2.5e6), replace(NOM, lap=0.05)]
    x = np.stack([initial_state(p) for p in ps])
    us = np.array([2.0, -3.0, 0.4])
    for _ in range(5):
        x = step_batch(ps, x, us)
    for i, p in enumerate(ps):
        plant = HydraulicPlant(p)
        plant.reset()
        for _ in range(5):
            plant.step(us[i])
        np.testing.assert_array_equal(plant.state, x[i])


@pytest.mark.parametrize("per_row", [False, True])
def test_batch_redoes_a_contact_sub_step_only_for_the_rows_entering_it(per_row):
    # Row 0 runs into the top stop at full voltage (the error control shortens
    # its steps entering the contact); rows 1 and 2 stay clear of the stops in
    # the same periods and must step as their own single plants, which shorten
    # fewer or none.
    params = [NOM, NOM, NOM] if per_row else NOM
    x = np.stack([initial_state(NOM, y) for y in (0.14, 0.075, 0.07)])
    us = np.array([10.0, 2.0, -1.0])
    plants = []
    for i in range(3):
        plant = HydraulicPlant(NOM)
        plant.reset()
        plant._state = tuple(float(e) for e in x[i])
        plants.append(plant)
    impacts = 0
    for _ in range(3):
        x = step_batch(params, x, us)
        for i, plant in enumerate(plants):
            try:
                plant.step(us[i])
            except PlantFailure:
                impacts += i == 0
            np.testing.assert_array_equal(plant.state, x[i])
    assert impacts >= 1 and 0.0 < x[0, 0] - NOM.stroke < 1e-3  # row 0 at the stop


# ------------------------------------------------------------------ faults


def steady_velocity(p: HydraulicParams, u: float, n: int = 8) -> float:
    return settle(p, u, n).state_info()["velocity"]


def test_null_shift_moves_the_zero_velocity_command() -> None:
    """Critical centre, no leakage, no load: v = 0 exactly where the spool is centred."""
    base = replace(NOM, null_leakage=0.0, internal_leakage=0.0, gravity=0.0)
    base = replace(base, hysteresis=0.0, coulomb_friction=0.0, static_friction=0.0)
    shifted = replace(base, null_shift=0.8)
    assert abs(steady_velocity(shifted, 0.8)) < 1e-9
    assert steady_velocity(shifted, 0.0) < -5e-3  # 0 V is now 0.8 V "retract"
    assert steady_velocity(shifted, 1.3) > 5e-3
    assert abs(steady_velocity(base, 0.0)) < 1e-9


def test_dead_band_gives_zero_flow_below_the_lap() -> None:
    """Overlap d: no edge opens for |u| < d u_rated (1.5 V for d = 0.15)."""
    p = replace(SEALED, lap=0.15)
    for u in (1.4, -1.4):
        plant = settle(p, u, 10)
        np.testing.assert_allclose(plant.state[2:4], initial_state(p)[2:4], rtol=1e-14)
    assert steady_velocity(p, 2.0) > 5e-3
    assert steady_velocity(p, -2.0) < -5e-3


def test_hysteresis_leaves_the_spool_half_a_width_behind() -> None:
    """Play operator of width w: approached from above the spool settles at c + w/2."""
    p = replace(NOM, hysteresis=0.04)
    plant = HydraulicPlant(p)
    plant.reset()
    for u in (5.0, 5.0) + (2.0,) * 20:
        plant.step(u)
    assert plant.state[4] == pytest.approx(0.2 + 0.02, abs=1e-6)
    plant.reset()
    for u in (-5.0, -5.0) + (2.0,) * 20:
        plant.step(u)
    assert plant.state[4] == pytest.approx(0.2 - 0.02, abs=1e-6)


def test_spool_rate_limit_follows_the_piecewise_exact_lag() -> None:
    """s' = clip((1 - s)/tau, -R, R) from s = 0: linear until 1 - s = R tau, then
    exponential: s(t) = 1 - R tau exp(-(t - t1)/tau), t1 = (1 - R tau)/R."""
    R, tau = 20.0, NOM.valve_time_constant
    p = replace(NOM, spool_rate_limit=R, hysteresis=0.0)
    plant = HydraulicPlant(p)
    plant.reset()
    plant.step(10.0)  # 50 ms: t1 = (1 - 0.48)/20 = 26 ms
    t1 = (1.0 - R * tau) / R
    assert plant.state[4] == pytest.approx(1.0 - R * tau * math.exp(-(0.05 - t1) / tau))
    fast = HydraulicPlant(replace(p, spool_rate_limit=1000.0))
    fast.reset()
    fast.step(10.0)
    assert fast.state[4] == pytest.approx(1.0 - math.exp(-0.05 / tau))


def test_stribeck_friction_in_the_steady_force_of_a_moving_rod() -> None:
    """Steady extension: p_a A_a - p_b A_b = W + B v + F_c + (F_s - F_c) e^-(v/vs)^2."""
    for fs in (NOM.coulomb_friction, 3.0 * NOM.coulomb_friction):
        p = replace(NOM, static_friction=fs, viscous_friction=200.0)
        plant = settle(p, 0.6, 8)
        v = plant.state_info()["velocity"]
        assert v > 10 * p.friction_velocity
        ff = p.coulomb_friction + (fs - p.coulomb_friction) * math.exp(
            -((v / p.stribeck_velocity) ** 2)
        )
        expected = p.mass * p.gravity + p.viscous_friction * v + ff
        assert net_force(p, plant) == pytest.approx(expected, abs=2.0)


def test_stiction_holds_the_rod_below_breakaway() -> None:
    """Horizontal rig, chambers vented (wide underlap, 0.1 bar supply): a load F below
    breakaway creeps at v = v_eps atanh(F / F_s) (B v < 0.5 N); 3 F_s slides it."""
    # (the start's pressures are not those of the vented chambers: the first
    # sub-steps' transient of the 5 kg rod is beside the point, and above 160 bar)
    vent = replace(
        NOM,
        gravity=0.0,
        lap=-0.5,
        null_leakage=0.0,
        supply_pressure=1e4,
        mass=5.0,
        pressure_rating=1e10,
    )
    F = 0.8 * vent.static_friction
    below = settle(replace(vent, load_force=F), 0.0, 10)
    # net push: the load less the vented chambers' (P_s/2) (A_a - A_b)
    Fn = F - 0.5 * vent.supply_pressure * (vent.piston_area - vent.annulus_area)
    creep = brentq(
        lambda v: (
            vent.static_friction * math.tanh(v / vent.friction_velocity)
            + vent.viscous_friction * v
            - Fn
        ),
        0.0,
        1e-2,
    )
    assert -below.state_info()["velocity"] == pytest.approx(creep, rel=0.05)
    above = settle(replace(vent, load_force=3.0 * vent.static_friction), 0.0, 10)
    assert above.state_info()["velocity"] < -20 * creep


def test_pump_flow_limit_caps_the_extension_speed() -> None:
    """At 10 V the edge asks ~28 L/min; a 6 L/min pump gives v = Q_p / A_a."""
    Qp = 1.0e-4
    p = replace(NOM, pump_flow=Qp, null_leakage=0.0, internal_leakage=0.0)
    v = steady_velocity(p, 10.0, 4)
    assert v == pytest.approx(Qp / p.piston_area, rel=0.01)


def test_load_force_compresses_the_oil_springs() -> None:
    """Sealed, horizontal: dy = dF / k_h, k_h = beta_a A_a^2/V_a + beta_b A_b^2/V_b."""
    p = replace(SEALED, gravity=0.0, coulomb_friction=0.0, static_friction=0.0)
    dF = 500.0
    moved = HydraulicPlant([(0.0, p), (0.05, replace(p, load_force=dF))])
    moved.reset()
    for _ in range(20):
        moved.step(0.0)
    x0 = initial_state(p)
    pa, pb = chamber_pressures(p, x0)
    Va = p.dead_volume_a + p.piston_area * 0.075
    Vb = p.dead_volume_b + p.annulus_area * 0.075

    def beta(pg: float) -> float:
        return 1.0 / (1.0 / p.bulk_modulus + p.air_fraction * P0 / (pg + P0) ** 2)

    kh = beta(pa) * p.piston_area**2 / Va + beta(pb) * p.annulus_area**2 / Vb
    assert 0.075 - moved.state[0] == pytest.approx(dF / kh, rel=0.03)


# the sensor's faults without its anti-aliasing filter: the reading is then a
# function of the true position alone
UNFILTERED = replace(NOM, sensor_time_constant=0.0)


def make_env(sched, **kw) -> gym.Env:
    return gym.make("EHA-Physical-v1", schedule=sched, measurement_noise_std=0.0, **kw)


def test_sensor_bias_gain_drift_and_quantisation_in_the_observation() -> None:
    p = replace(
        UNFILTERED,
        sensor_bias=1e-3,
        sensor_gain=1.02,
        sensor_drift=2e-5,
        sensor_resolution=1e-4,
    )
    env = make_env(p)
    _, info = env.reset(seed=0)
    for _ in range(20):
        _, _, _, _, info = env.step(np.array([0.0], np.float32))
    t = 20 * 0.05
    raw = 1.02 * info["position"] + 1e-3 + 2e-5 * t
    assert info["measured_position"] == pytest.approx(
        round(raw / 1e-4) * 1e-4, abs=1e-12
    )
    assert abs(info["measured_position"] - raw) <= 0.5e-4 + 1e-12


def test_faults_drift_linearly_over_the_ramp() -> None:
    """A sensor bias ramped 0 -> 2 mm over 10 s from t = 5 s reads 1 mm at t = 10 s."""
    sched = [(0.0, UNFILTERED), (5.0, replace(UNFILTERED, sensor_bias=2e-3), 10.0)]
    env = make_env(sched)
    env.reset(seed=0)
    for _ in range(200):
        _, _, _, _, info = env.step(np.array([0.0], np.float32))
    assert info["measured_position"] - info["position"] == pytest.approx(1e-3, abs=1e-9)


# ------------------------------------------------------------------ env


def test_gymnasium_and_sb3_checkers_pass() -> None:
    from gymnasium.utils.env_checker import check_env

    check_env(gym.make("EHA-Physical-v1").unwrapped, skip_render_check=True)
    sb3 = pytest.importorskip("stable_baselines3.common.env_checker")
    sb3.check_env(gym.make("EHA-Physical-v1"))


def test_env_terminates_on_an_end_stop_impact() -> None:
    env = gym.make("EHA-Physical-v1")
    env.reset(seed=0)
    for _ in range(20):
        _, reward, terminated, _, info = env.step(np.array([1.0], np.float32))
        if terminated:
            break
    assert terminated and info["termination_reason"] == "end_stop_impact"
    assert info["position"] > NOM.stroke - 1e-3  # the true position, from the plant


def test_v0_is_retired() -> None:
    """EHA-Physical-v0 is gone: Gymnasium's own error for a deprecated version.

    Its poles came from a spring and a 151 ms amplifier lag the rig lacks. With
    EHA-Physical-v1 registered Gymnasium names v1 in the error.
    """
    assert "EHA-Physical-v0" not in gym.registry
    assert "EHA-Physical-v0" not in eha_gym.ENV_IDS
    with pytest.raises(gym.error.DeprecatedEnv, match="EHA-Physical-v1"):
        gym.make("EHA-Physical-v0")
    with pytest.raises(gym.error.DeprecatedEnv, match="EHA-Physical-v1"):
        gym.make_vec("EHA-Physical-v0", num_envs=2)


def _real_poles(th: np.ndarray) -> np.ndarray:
    r = np.roots(np.r_[1.0, th[:3]])
    assert np.all(np.abs(r.imag) < 1e-9), r
    return np.sort(r.real)[::-1]


def test_reference_arx_poles_are_the_rod_the_valve_and_the_filter() -> None:
    """The identified poles are those of the rig's elements, derived by hand:
    the rod's integrator (1), the spool lag exp(-dt/tau_v) = 0.3679 (50 ms, a valve
    without spool-position feedback) and the position filter exp(-dt/tau_f) =
    0.1030 (22 ms, a 7.2 Hz corner). No element gives H's middle pole 0.7185 (a
    151 ms lag): none lies in [0.6, 0.85] (docs/PHYSICAL.md, Calibration)."""
    dt = 0.05
    real = _real_poles(reference_arx(NOM, dt))
    by_hand = [
        1.0,
        math.exp(-dt / NOM.valve_time_constant),
        math.exp(-dt / NOM.sensor_time_constant),
    ]
    # the hydraulic mode's lag adds to the lags (0.3721, 0.1237 at 400 sub-steps)
    assert np.all(np.abs(real - by_hand) <= [0.001, 0.01, 0.03])
    assert not np.any((real > 0.6) & (real < 0.85))


def test_without_the_filter_no_pole_between_the_valve_and_the_integrator() -> None:
    """tau_f = 0: nothing between the valve's exp(-dt/tau_v) and the integrator."""
    real = _real_poles(reference_arx(replace(NOM, sensor_time_constant=0.0)))
    valve = math.exp(-0.05 / NOM.valve_time_constant)
    assert np.any(np.abs(real - valve) < 0.01)
    assert not np.any((real > valve + 0.01) & (real < 0.95))


def test_filtered_position_lags_a_steady_ramp_by_v_tau() -> None:
    """First-order filter on a ramp of speed v: y - y_f -> v tau_f (1 - e^-t/tau_f)."""
    plant = settle(NOM, 1.0, 10)  # 0.5 s at 1 V: the rod moves at a steady speed
    y_prev = plant.state[0]
    plant.step(1.0)
    y, y_f = plant.state[0], plant.state[6]
    v = (y - y_prev) / 0.05
    tau = NOM.sensor_time_constant
    lag = v * tau * (1.0 - math.exp(-0.55 / tau))
    assert v > 0.02
    assert y - y_f == pytest.approx(lag, rel=0.01)
    assert plant.measure(y, 11) == y_f  # the reading is the filtered position


@pytest.mark.slow
def test_four_change_families_move_the_identified_model_by_ten_percent() -> None:
    """Each family's identified ARX against the nominal one (model_change: the 1 s
    step response; its doctest checks it on a hand-made integrator)."""
    from eha_gym.core.hydraulics import SCENARIO_FAMILIES, model_change

    th0 = reference_arx(NOM)
    moved = {
        name: model_change(th0, reference_arx(make(NOM)))
        for name, (_, make) in SCENARIO_FAMILIES.items()
    }
    big = [n for n, c in moved.items() if c >= 0.10]
    assert len(big) >= 4, moved
    assert {"supply_pressure_drop", "seal_wear", "valve_wear"} <= set(big)


def test_step_batch_names_a_command_that_does_not_broadcast() -> None:
    """step_batch's checks of the batch and the commands, and one set of
    parameters for all rows or one per row."""
    from eha_gym.core.hydraulics import HydraulicParams, initial_state, step_batch

    p = HydraulicParams()
    x0 = np.stack([initial_state(p)] * 2)
    with pytest.raises(ValueError, match=r"does not broadcast to the batch \(2,\)"):
        step_batch(p, x0, [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match=r"params must be a HydraulicParams"):
        step_batch([], x0, 1.0)
    with pytest.raises(ValueError, match=r"one set or 2 \(one per row\), got 3"):
        step_batch([p, p, p], x0, 1.0)


def test_overpressure_is_checked_at_every_sub_step_boundary() -> None:
    """The oil springs ring after a kick: the peak falls between two samples. A
    plant sampled at the sub-step (dt = h, one sub-step) visits the same boundary
    states; a rating between the sample's pressure and that peak must end the
    50 ms step."""
    h = 0.05 / DEFAULT_SUBSTEPS
    x0 = initial_state(SEALED)
    x0[1] = 0.2  # a 200 mm/s kick
    fine = HydraulicPlant(SEALED, dt=h, substeps=1)
    fine.reset()
    fine._state = tuple(float(e) for e in x0)
    peaks = []
    for _ in range(DEFAULT_SUBSTEPS):
        peaks.append(max(chamber_pressures(SEALED, fine.state)))
        fine.step(0.0)
    end = max(chamber_pressures(SEALED, fine.state))
    assert max(peaks) > end + 2e5  # the peak is inside the period
    rating = 0.5 * (max(peaks) + end)
    plant = HydraulicPlant(replace(SEALED, pressure_rating=rating))
    plant.reset()
    plant._state = tuple(float(e) for e in x0)
    with pytest.raises(PlantFailure) as info:
        plant.step(0.0)
    assert info.value.reason == "overpressure"


def test_episode_log_records_the_sensor_reading_with_its_faults() -> None:
    """episode_log's measured_position is what step() reported, through the sensor
    model (filter, 1 mm bias, gain), not position + noise."""
    env = make_env(replace(NOM, sensor_bias=1e-3, sensor_gain=1.01))
    _, info = env.reset(seed=0)
    seen = [info["measured_position"]]
    for _ in range(5):
        _, _, _, _, info = env.step(np.array([0.1], np.float32))
        seen.append(info["measured_position"])
    log = env.unwrapped.episode_log()
    assert np.array_equal(log["measured_position"], seen)
    assert log["measured_position"][0] == pytest.approx(1.01 * 0.075 + 1e-3, abs=1e-12)


def _orifice_velocity(p: HydraulicParams, s: float) -> float:
    """Steady speed (m/s) at spool opening ``s`` by hand: the mass balance of each
    chamber (Simscape's isothermal liquid: mass flow through every element), in
    units of the density at atmospheric pressure ``rho(P0)``. A chamber growing at
    A v at steady pressure p takes rho(p) A v; a metering edge passes Cd A
    sqrt(2 rho_up dp), Cd A rated with air-free oil (density rho_N = e^x0
    rho(P0): the air's volume fraction at atmospheric), so K_v o r(dp)
    sqrt(rho_N rho_up); a laminar leak (null leakage G_n per edge, cross-piston
    C_i) rho_up times its volume flow; and the force balance with the weight,
    viscous and Coulomb friction."""
    from scipy.optimize import fsolve

    Kv = p.rated_flow / math.sqrt(p.rated_pressure_drop)
    Aa, Ab, Ps, d2 = p.piston_area, p.annulus_area, p.supply_pressure, 5e4**2
    Gn, Ci, oPA, oAT = p.null_leakage, p.internal_leakage, max(s, 0.0), max(-s, 0.0)
    rho_n = math.exp(p.air_fraction)

    def r(x: float) -> float:
        return x * (x * x + d2) ** -0.25

    def rho(pg: float) -> float:  # exp(Phi): density relative to atmospheric
        P = pg + P0
        return math.exp(pg / p.bulk_modulus + p.air_fraction * (1.0 - P0 / P))

    def edge(p_up: float, p_down: float, o: float) -> float:  # mass, up -> down
        up = p_up if p_up >= p_down else p_down
        return Kv * o * r(p_up - p_down) * math.sqrt(rho_n * rho(up))

    def leak(p_up: float, p_down: float, g: float) -> float:
        return g * (p_up - p_down) * rho(max(p_up, p_down))

    def eqs(z: np.ndarray) -> list[float]:
        pa, pb, v = z[0] * 1e6, z[1] * 1e6, z[2]
        qa = edge(Ps, pa, oPA) - edge(pa, 0.0, oAT) + leak(Ps, pa, Gn)
        qa += -leak(pa, 0.0, Gn) - leak(pa, pb, Ci)
        qb = edge(Ps, pb, oAT) - edge(pb, 0.0, oPA) + leak(Ps, pb, Gn)
        qb += -leak(pb, 0.0, Gn) + leak(pa, pb, Ci)
        F = p.mass * p.gravity + p.viscous_friction * v
        F += math.copysign(p.coulomb_friction, s)
        return [
            (rho(pa) * Aa * v - qa) * 1e4,
            (-rho(pb) * Ab * v - qb) * 1e4,
            (pa * Aa - pb * Ab - F) * 1e-3,
        ]

    return float(fsolve(eqs, [2.0, 2.0, 0.05 * math.copysign(1.0, s)])[2])


def test_the_balanced_load_extends_and_retracts_at_one_speed() -> None:
    """At +-2 V the simulated steady speeds match the orifice law by hand; with the
    100 kg load (M g = (A_a - A_b) P_s / 2) they are equal within 1 %, with 20 kg
    extension is > 20 % faster (the asymmetry that breaks a linear fit)."""
    s = 0.2 - 0.5 * NOM.hysteresis  # the play operator leaves the spool w/2 behind
    for p, lo, hi in ((NOM, 0.99, 1.01), (replace(NOM, mass=20.0), 1.2, 1.3)):
        ext, ret = steady_velocity(p, 2.0, 16), steady_velocity(p, -2.0, 16)
        assert ext == pytest.approx(_orifice_velocity(p, s), rel=1e-6)
        assert ret == pytest.approx(_orifice_velocity(p, -s), rel=1e-6)
        assert lo < ext / -ret < hi


def test_a_reset_env_repeats_a_fresh_env_after_its_plant_failed() -> None:
    # The env keeps its plant across resets of the same schedule: after an episode
    # that ends by an end-stop impact, a seeded reset must give the episode a
    # fresh env gives (states, pressures, readings), bit for bit.
    acts = [np.array([a], np.float32) for a in np.linspace(-0.4, 0.6, 30)]
    used = gym.make("EHA-Physical-v1")
    used.reset(seed=0)
    for _ in range(20):
        *_, terminated, _, info = used.step(np.array([1.0], np.float32))
        if terminated:
            break
    assert info["termination_reason"] == "end_stop_impact"
    fresh = gym.make("EHA-Physical-v1")
    (obs_u, info_u), (obs_f, info_f) = used.reset(seed=5), fresh.reset(seed=5)
    np.testing.assert_array_equal(obs_u, obs_f)
    assert info_u.keys() == info_f.keys()
    for key in info_f:
        np.testing.assert_array_equal(info_u[key], info_f[key], err_msg=key)
    for a in acts:
        got, want = used.step(a), fresh.step(a)
        np.testing.assert_array_equal(got[0], want[0])
        assert got[1:4] == want[1:4]
        assert set(got[4]) == set(want[4])
        for key in want[4]:
            np.testing.assert_array_equal(got[4][key], want[4][key], err_msg=key)


def test_constants_at_follow_the_schedule_and_its_drift() -> None:
    # Supply 40 -> 25 bar drifting over 0.5 s from t = 1 s (samples 20 .. 30 at
    # 50 ms): the entry, the blend flag and the supply pressure of each sample.
    target = replace(NOM, supply_pressure=2.5e6)
    plant = HydraulicPlant([(0.0, NOM), (1.0, target, 0.5)])
    assert plant.initial_pressures == tuple(chamber_pressures(NOM, plant.state))
    for k, (index, drifting, supply) in {
        0: (0, False, 4.0e6),
        19: (0, False, 4.0e6),
        20: (1, True, 4.0e6),  # the drift starts: w = 0
        25: (1, True, 3.25e6),  # half way
        30: (1, False, 2.5e6),  # the target reached
        40: (1, False, 2.5e6),
    }.items():
        i, (c, _, _), blend = plant.constants_at(k)
        assert (i, blend) == (index, drifting), k
        assert c.Ps == pytest.approx(supply, rel=1e-12), k


def test_substeps_keyword_sets_the_plant_resolution() -> None:
    """gym.make(..., substeps=n) steps the plant with n sub-steps per sample: the
    env's positions are those of HydraulicPlant(substeps=n) under the same
    commands (a fine reference at 400), and differ from the default's."""
    us = [10.0, -10.0, 10.0, 3.0, -10.0, 0.0]
    runs = {}
    for n in (8, 400):
        env = gym.make("EHA-Physical-v1", substeps=n, measurement_noise_std=0.0)
        env.reset(seed=0)
        got = [env.step(np.array([u / 10.0]))[4]["position"] for u in us]
        plant = HydraulicPlant(NOM, substeps=n)
        plant.reset()
        assert got == [plant.step(u) for u in us]
        assert env.unwrapped.config.substeps == n
        runs[n] = got
    assert runs[8] != runs[400]
    vec = gym.make_vec("EHA-Physical-v1", num_envs=2, substeps=400)
    vec.reset(seed=0)
    assert vec.unwrapped._substeps == 400


@pytest.mark.parametrize("bad", [0, -3, 2.5, True, "8", 10_001])
def test_a_bad_substeps_names_the_value_and_what_is_allowed(bad) -> None:
    with pytest.raises(
        ValueError,
        match=r"substeps must be an integer from 1 to "
        r"10000 .*got " + re.escape(repr(bad)),
    ):
        gym.make("EHA-Physical-v1", substeps=bad)


def test_substeps_is_the_rigs_keyword_only() -> None:
    with pytest.raises(ValueError, match="substeps=400 applies only to plant="):
        gym.make("EHA-v0", substeps=400)
