"""Fault severities of the rig: a wear/drift and a gross-failure range per family."""

from __future__ import annotations

from dataclasses import replace

import pytest

from eha_gym.core.hydraulics import (
    FAULT_SEVERITIES,
    SCENARIO_FAMILIES,
    HydraulicParams,
    model_change,
    reference_arx,
)

NOM = HydraulicParams()


def test_every_family_has_a_wear_and_a_failure_range() -> None:
    assert set(FAULT_SEVERITIES) == set(SCENARIO_FAMILIES)
    for family, (wear, fail) in FAULT_SEVERITIES.items():
        assert (wear.label, fail.label) == ("wear/drift", "gross failure"), family
        for sev in (wear, fail):
            assert set(sev.mild) == set(sev.severe), family
            replace(NOM, **sev.severe)  # valid parameters
        # the failure lies beyond the wear, away from the nominal value
        for name in wear.mild:
            nominal = getattr(NOM, name)
            steps = [wear.mild[name], wear.severe[name], fail.mild[name]]
            dist = [abs(v - nominal) for v in [*steps, fail.severe[name]]]
            assert dist == sorted(dist) and dist[0] > 0.0, (family, name)


@pytest.mark.parametrize("family", sorted(FAULT_SEVERITIES))
def test_a_gross_failure_moves_the_model_more_than_wear(family: str) -> None:
    """The identified model (noise-free) moves more at the gross failure's far end
    than at the wear range's near end (the measured table: docs/PHYSICAL.md,
    written by scripts/calibrate_physical.py)."""
    th0 = reference_arx(NOM)
    wear, fail = FAULT_SEVERITIES[family]
    near = model_change(th0, reference_arx(replace(NOM, **wear.mild)))
    far = model_change(th0, reference_arx(replace(NOM, **fail.severe)))
    assert far > near + 0.01, (family, near, far)
