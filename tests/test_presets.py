"""baselines.control.presets: one entry a preset, used by name."""

import pytest

from baselines.benchmark.stress import EXTRA_CONTROLLERS
from baselines.control.presets import PRESETS, preset
from baselines.control.self_tuning import SelfTuningController


def test_unknown_preset_names_the_allowed_ones():
    with pytest.raises(
        ValueError, match=r"unknown preset 'fast'; expected one of \['mm'"
    ):
        preset("fast")
    with pytest.raises(ValueError, match="unknown preset 'fast'"):
        SelfTuningController.preset("fast")


def test_a_preset_is_a_copy():
    settings = preset("robust")
    settings["rls_kwargs"]["error_clip"] = 99.0
    assert PRESETS["robust"]["rls_kwargs"]["error_clip"] == 1.0


def test_presets_build_their_settings_and_overrides_win():
    paper = SelfTuningController.preset("paper")
    assert paper._kwargs == SelfTuningController(supervisor=None)._kwargs
    assert paper._switching is None and SelfTuningController()._switching
    robust = SelfTuningController.preset("robust", forgetting=0.98)
    assert robust._kwargs["forgetting"] == 0.98
    assert robust._kwargs["reset_covariance"] == 100.0
    assert (
        SelfTuningController.preset("robust")._kwargs
        == SelfTuningController.preset("robust")._kwargs
    )
    assert SelfTuningController.preset("spikes").outlier_gate is not None


def test_the_stress_suite_runs_every_preset_by_name():
    names = {f"self_tuning_{p}" for p in PRESETS if p != "paper"}
    assert names <= set(EXTRA_CONTROLLERS)


def test_a_detector_of_the_wrong_type_is_named() -> None:
    with pytest.raises(ValueError, match=r"got 3 \(no update, reset, events\)"):
        SelfTuningController(detector=3)
