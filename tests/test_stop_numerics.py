"""The rig's numerics at the end stops against a fine reference (400 sub-steps).

The rod hitting a stop, resting on it and leaving it, and ±10 V episodes that do
all three: at :data:`DEFAULT_SUBSTEPS` the samples must lie within 0.1 mm and
2 bar of 400 sub-steps (each 20 times shorter), the highest pressure between
samples within 5 %, and an episode must end (:class:`PlantFailure`) at the
default resolution exactly when and why it ends at the reference. Before the
error control (a fixed 8 sub-steps, refined only on entering a stop) leaving the
top stop was 14 mm and 32 bar off, ±10 V episodes 83-116 mm and up to 1350 bar,
with spikes of 1300-2200 bar between samples.
"""

from __future__ import annotations

import numpy as np
import pytest

from eha_gym.core import hydraulic_physics as physics
from eha_gym.core.hydraulics import (
    DEFAULT_SUBSTEPS,
    HydraulicParams,
    HydraulicPlant,
    PlantFailure,
    initial_state,
)

NOM = HydraulicParams()
REF = 400
DY, DP, PEAK = 1e-4, 2e5, 0.05


def run(us, n: int, feedback: float = 0.0, x0=None):
    """Samples of ``physics.step`` (no failure checks): y, [p_a, p_b], peak, impact."""
    c, vl = physics.coefficients(NOM), physics.valve(NOM)
    x = tuple(initial_state(NOM).tolist()) if x0 is None else x0
    ys, ps, peaks, impacts = [], [], [], []
    for u in us:
        u = min(max(u - feedback * (x[0] - 0.075), -10.0), 10.0)
        x, imp, pk, pa, pb = physics.step(c, vl, x, u, n, 0.05 / n)
        ys.append(x[0])
        ps.append((pa, pb))
        peaks.append(max(pk, pa, pb))
        impacts.append(imp)
    return np.array(ys), np.array(ps), np.array(peaks), np.array(impacts)


def close_to_reference(us, feedback: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    y, p, pk, _ = run(us, DEFAULT_SUBSTEPS, feedback)
    yr, pr, pkr, _ = run(us, REF, feedback)
    assert np.max(np.abs(y - yr)) <= DY
    assert np.max(np.abs(p - pr)) <= DP
    assert np.max(pk) == pytest.approx(np.max(pkr), rel=PEAK)
    return yr, pr


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_a_rod_leaving_a_stop_matches_400_substeps(sign: float) -> None:
    # 3 s against the top (bottom) stop at 3 V, then driven off it at 5 V
    us = [3.0 * sign] * 60 + [-5.0 * sign] * 20
    yr, _ = close_to_reference(us)
    on = yr[55:60]
    assert np.all(on > NOM.stroke) if sign > 0 else np.all(on < 0.0)
    assert 0.0 < yr[62] < NOM.stroke  # it left (and crosses to the other stop)


@pytest.mark.parametrize("seed", range(3))
def test_10v_episodes_through_the_stops_match_400_substeps(seed: int) -> None:
    # +-10 V switching every 100 ms or two, a weak position feedback (30 V/m)
    rng = np.random.default_rng(seed)
    us = 10.0 * np.repeat(rng.choice([-1.0, 1.0], 80), 2)
    yr, _ = close_to_reference(us.tolist(), feedback=30.0)
    assert np.any(yr > NOM.stroke) and np.any(yr < 0.0)  # both stops, repeatedly


def _ends(params: HydraulicParams, us, n: int) -> tuple[int, str] | None:
    plant = HydraulicPlant(params, substeps=n)
    plant.reset()
    for k, u in enumerate(us):
        try:
            plant.step(float(u))
        except PlantFailure as e:
            return k, e.reason
    return None


@pytest.mark.parametrize("amp", [5.0, 6.0])
def test_episodes_end_only_where_the_reference_ends(amp: float) -> None:
    # random steps of +-amp V held 1-4 samples; the rod crosses the stroke in
    # ~0.5 s and hits the stops at 0.1-0.2 m/s (the limit: 0.2 m/s)
    ends = []
    for seed in range(6):
        rng = np.random.default_rng(seed)
        us = np.repeat(rng.uniform(-amp, amp, 60), rng.integers(1, 5, 60))[:160]
        got = _ends(NOM, us, DEFAULT_SUBSTEPS)
        assert got == _ends(NOM, us, REF), seed
        ends.append(got)
    assert any(e is None for e in ends)
