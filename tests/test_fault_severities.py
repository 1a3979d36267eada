"""Fault severities of the rig: a wear/drift and a gross-failure range per family,
and the identified model's change at each end, as stated in FAULT_SEVERITIES."""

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
def test_stated_model_changes_are_measured(family: str) -> None:
    th0 = reference_arx(NOM)
    for sev in FAULT_SEVERITIES[family]:
        got = [
            model_change(th0, reference_arx(replace(NOM, **end)))
            for end in (sev.mild, sev.severe)
        ]
        assert got == pytest.approx(list(sev.change), abs=5e-4), (family, sev.label)
