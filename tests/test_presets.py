"""baselines.control.presets: one entry a preset, used by name."""

import dataclasses

import numpy as np
import pytest

from baselines.benchmark.stress import EXTRA_CONTROLLERS
from baselines.control.parts import RLS, Guards, Innovation, MultipleModels, RobustCusum
from baselines.control.presets import PRESETS, preset
from baselines.control.self_tuning import SelfTuningController
from baselines.control.supervision import DEFAULT_SUPERVISOR
from baselines.estimation.outliers import OutlierGate


def test_unknown_preset_names_the_allowed_ones():
    with pytest.raises(
        ValueError, match=r"unknown preset 'fast'; expected one of \['mm'"
    ):
        preset("fast")
    with pytest.raises(ValueError, match="unknown preset 'fast'"):
        SelfTuningController.preset("fast")


def test_a_preset_is_a_copy_of_frozen_parts():
    settings = preset("robust")
    settings["estimator"] = RLS()
    assert PRESETS["robust"]["estimator"].error_clip == 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        PRESETS["robust"]["estimator"].error_clip = 99.0  # type: ignore[misc]


def test_presets_build_their_parts_and_overrides_win():
    paper = SelfTuningController.preset("paper")
    assert paper._settings == SelfTuningController(supervisor=None)._settings
    assert paper._switching is None and SelfTuningController()._switching
    robust = SelfTuningController.preset("robust", estimator=RLS(forgetting=0.98))
    assert robust._settings["estimator"] == RLS(forgetting=0.98)
    assert robust.reset_covariance == 10.0  # the part replaces the preset's whole
    rig = SelfTuningController.preset("rig", guards=Guards(cond_max=1e6))
    assert rig.cond_max == 1e6 and isinstance(rig._settings["detector"], RobustCusum)
    assert SelfTuningController.preset("spikes").outlier_gate is not None


def test_the_trace_bound_is_the_larger_initial_or_reset_trace():
    """6 x max(covariance, reset_covariance): P0 = 10 I (60), reset to 100 I (600)."""
    assert SelfTuningController.paper().rls.max_trace == 60.0
    assert SelfTuningController.preset("robust").rls.max_trace == 600.0
    assert SelfTuningController.preset("rig_fast").rls.max_trace == 600.0
    small_reset = RLS(covariance=10.0, reset_covariance=1.0)
    assert SelfTuningController(estimator=small_reset).rls.max_trace == 60.0


def test_the_default_supervisor_runs_the_triggered_loops_and_spikes():
    assert DEFAULT_SUPERVISOR.candidates == ("triggered_reid", "triggered", "spikes")
    reid, triggered, spikes = DEFAULT_SUPERVISOR.loops()
    assert spikes["guards"].outlier_gate == OutlierGate()
    assert isinstance(spikes["detector"], RobustCusum)
    for loop in (reid, triggered):
        assert loop["guards"].multiple_models == MultipleModels()
        assert isinstance(loop["detector"], Innovation)
        assert loop["estimator"].forgetting == 1.0
    assert reid["estimator"].reidentify == 30
    assert triggered["estimator"].reidentify is None


def test_a_triggered_loop_holds_its_initial_model_until_a_detected_change():
    """P0 = 1e-12 I, no forgetting: no change detected, the estimate stays put."""
    import gymnasium as gym

    from baselines import rollout

    env = gym.make("EHA-v0", change_time=None)
    ctrl = SelfTuningController.preset("triggered", env=env)
    start = ctrl.theta.copy()
    traj = rollout(env, ctrl, seed=0)
    assert len(traj.reset_times) == 0
    np.testing.assert_allclose(ctrl.theta, start, rtol=0, atol=1e-9)


def test_the_stress_suite_runs_every_preset_by_name():
    names = {f"self_tuning_{p}" for p in PRESETS if p != "paper"}
    assert names <= set(EXTRA_CONTROLLERS)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (
            {"detector": 3},
            r"detector must be one of Innovation, Cusum, RobustCusum, None; got 3",
        ),
        ({"estimator": None}, "estimator must be one of RLS; got None"),
        ({"guards": None}, "guards must be one of Guards; got None"),
        (
            {"estimator": Guards()},
            r"estimator must be one of RLS; got Guards\(cond_max",
        ),
    ],
)
def test_a_part_of_the_wrong_type_is_named_with_the_allowed(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SelfTuningController(**kwargs)


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: RLS(forgetting=0.0), r"forgetting must be in \(0, 1\], got 0.0"),
        (
            lambda: RLS(covariance=-1.0),
            "covariance must be positive and finite, got -1.0",
        ),
        (
            lambda: RLS(reset_covariance=0.0),
            "reset_covariance must be positive and finite, or None, got 0.0",
        ),
        (
            lambda: RLS(error_clip=None, change_error_clip=1.0),
            "change_error_clip=1.0 needs an error_clip",
        ),
        (
            lambda: RLS(change_clip_samples=0),
            "change_clip_samples must be an integer >= 1, got 0",
        ),
        (lambda: RLS(y_scale=0.0), "y_scale must be positive and finite, got 0.0"),
        (lambda: Innovation(threshold=-1.0), "threshold"),
        (lambda: RobustCusum(window=2), "window"),
        (lambda: Guards(cond_max=0.0), "cond_max must be positive and finite, got 0.0"),
        (
            lambda: Guards(multiple_models=True),
            "multiple_models must be one of MultipleModels, None; got True",
        ),
        (
            lambda: Guards(outlier_gate=3),
            "outlier_gate must be one of OutlierGate, None; got 3",
        ),
    ],
)
def test_bad_part_settings_name_the_value_and_the_allowed(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_one_part_serves_many_controllers_each_with_its_own_detector():
    part = RobustCusum(h=7.0)
    a = SelfTuningController(detector=part)
    b = SelfTuningController(detector=part)
    assert a.detector is not b.detector and a.detector.h == b.detector.h == 7.0
    none = SelfTuningController(detector=None)
    assert (
        none.active is None and none.detector.update(0, 1e9, [0.0] * 6, None) is False
    )
