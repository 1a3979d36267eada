"""Mass-consistent continuity of the rig's chambers (Simscape's isothermal liquid).

Every flow carries the density of its upstream side into the chamber's mass
balance ``d(rho V)/dt``. Entrained air then makes the oil softer (the hydraulic
mode, the effective bulk modulus) but leaves the steady speed: the volume the
valve meters at the supply's pressure is the volume the chamber grows by, the
air compressed alike in both. Before, valve flow entered a chamber as if it were
oil at atmospheric pressure, and 10 % air cut the steady 2 V speed by 8.4 %.
"""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from eha_gym.core import hydraulic_physics as physics
from eha_gym.core.hydraulic_params import P0
from eha_gym.core.hydraulics import HydraulicParams, HydraulicPlant, oil_volumes

NOM = HydraulicParams()


def steady_speed(p: HydraulicParams, u: float) -> float:
    plant = HydraulicPlant(p, initial_position=0.075 - math.copysign(0.05, u))
    plant.reset()
    for _ in range(16):  # 0.8 s: the spool and the filter settle, the rod travels
        plant.step(u)
    return plant.state_info()["velocity"]


@pytest.mark.parametrize("u", [2.0, -2.0])
def test_entrained_air_leaves_the_steady_speed(u: float) -> None:
    base = steady_speed(replace(NOM, air_fraction=0.005), u)
    assert abs(base) > 0.05
    for air in (0.02, 0.05, 0.10):
        v = steady_speed(replace(NOM, air_fraction=air), u)
        assert v == pytest.approx(base, rel=0.02), air


def test_entrained_air_softens_the_oil_column() -> None:
    """The same load step compresses the airy oil more (sealed, at rest)."""
    sealed = replace(NOM, lap=0.2, null_leakage=0.0, internal_leakage=0.0)
    sag = []
    for air in (0.005, 0.10):
        p = replace(sealed, air_fraction=air)
        plant = HydraulicPlant(replace(p, load_force=500.0))
        plant._x0 = tuple(HydraulicPlant(p)._x0)  # at rest without the extra load
        plant.reset()
        for _ in range(40):
            plant.step(0.0)
        sag.append(0.075 - plant.state_info()["position"])
    assert sag[1] > 1.5 * sag[0] > 0.0


def _density(p: HydraulicParams, gauge: float) -> float:
    P = gauge + P0
    return math.exp(gauge / p.bulk_modulus + p.air_fraction * (1.0 - P0 / P))


@pytest.mark.parametrize("air", [0.005, 0.10])
def test_the_pump_limits_the_total_flow_of_both_p_edges(air: float) -> None:
    """Underlapped spool near null: both P-edges open; both chambers at tank
    pressure (no flow to tank, none across the piston). The chambers then gain
    the pump's mass flow, rho(P_s) Q_pump, in all: not Q_pump per edge."""
    Qp = 2e-5  # 1.2 L/min, below what the two open edges ask (~9 L/min)
    p = replace(
        NOM, lap=-0.1, pump_flow=Qp, null_leakage=0.0, internal_leakage=0.0,
        air_fraction=air,
    )  # fmt: skip
    c = physics.coefficients(p)
    y = 0.075
    ma, mb = oil_volumes(p, y, 0.0, 0.0)
    f = physics.forces(c, y, 0.0, ma, mb, 0.05)
    assert f.qa > 0.0 and f.qb > 0.0  # both chambers fed
    assert f.qa + f.qb == pytest.approx(_density(p, p.supply_pressure) * Qp, rel=1e-9)
