"""Hand-derived tests of baselines.design.admissible."""

import numpy as np
import pytest

from baselines.control.fixed import FixedPolePlacementController
from baselines.design.admissible import (
    AdmissibleSet,
    check_design,
    closed_loop_poles,
    project_arx,
    sylvester_condition,
)
from eha_gym.core.models import paper_models

H_THETA = np.array([-1.841, 0.9311, -0.08952, 0.01176, -0.01463, 0.00589])


def test_h_is_admissible_unchanged():
    out = project_arx(H_THETA, 3)
    assert not out.changed
    np.testing.assert_array_equal(out.theta, H_THETA)


def test_wrong_sign_b1_projected_to_lower_boundary():
    # B = -0.003 z^-1 (zeros at 0), B(1) = -0.003: the Euclidean projection onto
    # sum(b) = 3e-4 adds (3e-4 + 0.003) / 3 = 0.0011 to each b; A is untouched.
    theta = np.array([-1.841, 0.9311, -0.08952, -0.003, 0.0, 0.0])
    out = project_arx(theta, 3)
    np.testing.assert_allclose(out.theta[3:], [-0.0019, 0.0011, 0.0011], atol=1e-15)
    assert np.sum(out.theta[3:]) == pytest.approx(3e-4, abs=1e-15)
    np.testing.assert_array_equal(out.theta[:3], theta[:3])
    assert "B(1) = -0.003" in out.reasons[0]


def test_b1_projection_in_covariance_metric_moves_uncertain_entry():
    # P = diag(1, 1, 0): only b1 of b may move, by the whole correction
    # 3e-4 - (-0.002) = 0.0023: b1 = -0.001 + 0.0023 = 0.0013.
    theta = np.array([-0.5, -0.001, -0.001])
    P = np.diag([1.0, 1.0, 0.0])
    out = project_arx(theta, 1, AdmissibleSet(zero_radius=10.0), covariance=P)
    np.testing.assert_allclose(out.theta, [-0.5, 0.0013, -0.001], atol=1e-15)


def test_pole_outside_radius_moved_onto_circle():
    # A = 1 - 2 z^-1 (pole 2) with radius 1.3: A becomes 1 - 1.3 z^-1.
    out = project_arx([-2.0, 0.003], 1)
    np.testing.assert_allclose(out.theta, [-1.3, 0.003])
    assert "poles" in out.reasons[0]


def test_zero_outside_radius_moved():
    # B = 0.01 (z^-1 - 1.5 z^-2): zero 1.5 -> 0.95, B = 0.01 (z^-1 - 0.95 z^-2);
    # B(1) = 5e-4 is inside the range.
    out = project_arx([-0.5, 0.01, -0.015], 1)
    np.testing.assert_allclose(out.theta, [-0.5, 0.01, -0.0095])


def test_sylvester_singular_on_common_root():
    A = np.convolve([1, -0.5], [1, -0.9])
    B = np.concatenate(([0.0], [1, -0.5]))
    assert sylvester_condition(A, B) > 1e12
    assert sylvester_condition(A, [0.0, 1.0, -0.2]) < 1e3


def test_paper_design_on_h_accepted_and_closed_loop_is_t():
    H, H2 = paper_models()
    d = FixedPolePlacementController().design
    # A F + B G = T = 1 - 0.8 z^-1 (then zeros): poles 0.8 and four at the origin.
    char = np.convolve(H.A, d.F) + np.convolve(H.B, d.G)[: H.A.size + d.F.size - 1]
    np.testing.assert_allclose(char, [1.0, -0.8, 0, 0, 0, 0], atol=1e-12)
    res = check_design((H.A, H.B), (d.F, d.G))
    assert res.accepted, res.reasons
    assert res.radius_current == pytest.approx(0.8, abs=1e-3)


def test_design_unstable_on_previous_model_rejected():
    # F = 1, G = 0 (open loop): on 1 - 0.5 z^-1 the pole is 0.5, on the previous
    # model 1 - 1.05 z^-1 it is 1.05.
    res = check_design(
        ([1.0, -0.5], [0.0, 1.0]), ([1.0], [0.0]), ([1.0, -1.05], [0.0, 1.0])
    )
    assert not res.accepted
    assert res.radius_previous == pytest.approx(1.05)
    assert res.reasons == ["closed-loop pole 1.05 on the previous model >= 0.98"]


def test_closed_loop_poles_by_hand():
    # A = 1 - z^-1, B = z^-1, F = 1, G = 0.5: char = 1 - 0.5 z^-1.
    np.testing.assert_allclose(closed_loop_poles([1, -1], [0, 1], [1], [0.5]), [0.5])


def test_bad_input_named():
    with pytest.raises(ValueError, match="b1_range"):
        AdmissibleSet(b1_range=(1.0, 0.0))
    with pytest.raises(ValueError, match="pole_radius"):
        AdmissibleSet(pole_radius=-1.0)
    with pytest.raises(ValueError, match="theta must be"):
        project_arx([np.nan, 1.0], 1)
