"""A re-design keeps the initial model's sign of the static gain B(1)."""

from __future__ import annotations

import numpy as np
import pytest

from baselines import SelfTuningController
from baselines.control.self_tuning import BatchedSelfTuningController
from baselines.design.pole_placement import design_pole_placement
from eha_gym import ARXModel, paper_models

#: A mid-episode observation (scaled r, y(k..k-3), u(k-1..k-4)).
OBS = np.r_[0.3, 0.2, 0.2, 0.2, 0.2, 0.0, 0.0, 0.0, 0.0]


def _flipped() -> ARXModel:
    """H with B negated: the valve's direction reversed."""
    H = paper_models()[0]
    return ARXModel(H.A, -np.asarray(H.B))


def test_the_opposite_sign_would_reverse_the_feedforward_gain():
    # The second method: the pole-placement design on the flipped estimate has a
    # feedforward gain of the opposite sign (the rod driven away from r).
    H, flipped = paper_models()[0], _flipped()
    good = design_pole_placement(H.A, H.B, SelfTuningController.paper().T)
    bad = design_pole_placement(flipped.A, flipped.B, SelfTuningController.paper().T)
    assert good.Kf > 0 > bad.Kf


def test_an_estimate_of_the_opposite_sign_keeps_the_design_and_is_logged():
    ctrl = SelfTuningController.paper()
    good = ctrl.design
    ctrl.rls.reset(theta=ctrl._to_scaled(_flipped().theta), covariance=1e-12)
    ctrl._k = 10
    a, _ = ctrl.predict(OBS)
    assert np.isfinite(a).all()
    assert ctrl.design is good
    assert ctrl.design_events[-1].k == 10
    assert "sign opposite to the initial model's" in ctrl.design_events[-1].reason


def test_the_batched_loop_refuses_the_same_row_only():
    H = paper_models()[0]
    scaled = ARXModel(H.A, 1.3 * np.asarray(H.B))  # a gain change: re-designed
    batch = BatchedSelfTuningController(2, supervisor=None)
    single = SelfTuningController(supervisor=None)
    Kf0 = single.law[2]
    for row, model in enumerate((scaled, _flipped())):
        rows = np.arange(2) == row
        batch.rls.reset(rows, theta=single._to_scaled(model.theta), covariance=1e-12)
    batch._k[:] = 10
    batch.predict(np.stack([OBS, OBS]))
    Kf = batch.law[2]
    want = design_pole_placement(scaled.A, scaled.B, single.T)
    assert Kf[0] == pytest.approx(want.Kf, rel=1e-9)
    assert Kf[1] == pytest.approx(Kf0, rel=1e-12)
    assert [(i, e.k) for i, e in batch.design_events] == [(1, 10)]
    assert "sign opposite" in batch.design_events[0][1].reason
