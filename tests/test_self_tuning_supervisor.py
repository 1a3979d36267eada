"""The default SelfTuningController: a supervisor over complete loops.

References: the RST identity ``F u + G y = K_f r`` (by hand), the closed loop
``A F + B G`` computed with numpy, the batched twin in tests/test_batched_supervisor.py.
"""

import gymnasium as gym
import numpy as np
import pytest

import eha_gym  # noqa: F401
from baselines import rollout
from baselines.control.parts import RLS, Guards
from baselines.control.self_tuning import DEFAULT_SUPERVISOR, SelfTuningController
from baselines.control.supervision import Supervisor, _Switching


def test_default_is_the_supervisor_and_paper_is_one_loop():
    ctrl = SelfTuningController()
    assert [type(c) for c in ctrl.candidates] == [SelfTuningController] * 3
    assert ctrl.active is ctrl.candidates[0]
    assert SelfTuningController.paper().active is None
    # Any part of a loop means one loop (no supervisor).
    assert SelfTuningController(estimator=RLS(forgetting=0.98)).active is None
    assert SelfTuningController(detector=None).active is None
    assert SelfTuningController(supervisor=None).active is None
    assert SelfTuningController(supervisor=DEFAULT_SUPERVISOR).active is not None


def test_paper_reproduces_the_single_loop_and_table_2_pin():
    """paper() is the single loop bit for bit; its converged H' estimate is pinned.

    Regression pin: the values were recorded from this code's output on the
    paper's episode (EHA-v0, seed 0); the true H' is within 0.04 % of them.
    """
    env = gym.make("EHA-v0")
    a = rollout(env, SelfTuningController.paper(env=env), seed=0)
    b = rollout(env, SelfTuningController(env=env, supervisor=None), seed=0)
    np.testing.assert_array_equal(a.theta_hat, b.theta_hat)
    pin = [-1.9517193711168928, 0.9817732029343741, -0.10952786646659683]
    np.testing.assert_allclose(a.theta_hat[-1][:3], pin, rtol=1e-3)
    assert a.cost == pytest.approx(631.0411207990023, rel=1e-9)


def test_fictitious_reference_of_the_law_in_the_loop_is_the_reference():
    """Unsaturated, F u + G y = K_f r: the active law's r_i equals r (by hand)."""
    F, G, Kf = (1.0, -0.3, 0.1), (2.0, -1.0, 0.5), 0.8
    y = [0.02, 0.018, 0.015, 0.01]
    u_past = [0.4, 0.2, 0.1]
    r = 0.03
    u = Kf * r - sum(g * v for g, v in zip(G, y[:3], strict=True))
    u -= F[1] * u_past[0] + F[2] * u_past[1]
    sw = _Switching(DEFAULT_SUPERVISOR, 2, [0.0, 0.5, 0.5], [1.0, 0.0])
    sw.choose(0, y[0], False)
    other = (1.0, 0.0, 0.0), (1.0, 0.0, 0.0), 2.0
    sw.record(r, y, [u, *u_past], [(F, G, Kf), other])
    assert sw._r[0][0] == pytest.approx(r, rel=1e-12)
    # The other law: K r_1 = u + y(k) (F = 1, G = 1): r_1 = (u + y) / 2.
    assert sw._r[1][0] == pytest.approx((u + y[0]) / 2.0, rel=1e-12)


def test_spec_is_the_initial_design_closed_loop_with_unit_gain():
    ctrl = SelfTuningController()
    d = ctrl.candidates[0]._initial_design
    cl = np.polyadd(np.convolve(d.A, d.F), np.convolve(d.B, d.G))
    sw = ctrl._switching
    np.testing.assert_allclose(sw.den, cl / cl[0], rtol=1e-12)
    assert sum(sw.num) / sum(sw.den) == pytest.approx(1.0, rel=1e-9)  # M(1) = 1


def test_switching_needs_the_hysteresis_margin():
    s = Supervisor(
        ("paper", "robust"), hysteresis=1.0, floor=0.0, hold=0, forgetting=0.5
    )
    sw = _Switching(s, 2, [0.0, 1.0], [1.0])  # M = z^-1: ym(k) = r_i(k-1)
    law_a, law_b = ((1.0,), (0.0,), 1.0), ((1.0,), (0.0,), 1.0)
    sw.choose(0, 0.0, False)
    sw.record(0.0, [0.0], [0.0], [law_a, law_b])
    sw._r = [[1.0], [0.6]]  # y = 0.5 next: e_a = -0.5, e_b = -0.1
    assert sw.choose(1, 0.5, False) == 1  # 0.01 (1 + 1) < 0.25
    sw.J = [0.0, 0.0]
    sw._r = [[0.6], [0.4]]  # e_a = -0.1 (active 1: J = 0.01), e_b = 0.1 (0.01)
    assert sw.choose(2, 0.5, False) == 1
    assert sw.switches == [(1, 1)]


def test_supervisor_runs_the_paper_episode_near_the_oracle():
    from baselines.control.fixed import OracleController
    from baselines.evaluation import window_metrics

    env = gym.make("EHA-v0")
    sup = rollout(env, SelfTuningController(env=env), seed=0)
    oracle = rollout(env, OracleController(env=env), seed=0)
    ratio = window_metrics(sup, 25.0)["cost"] / window_metrics(oracle, 25.0)["cost"]
    assert not sup.terminated and ratio < 1.05
    assert [round(t, 2) for t in sup.reset_times] == [25.0]


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"candidates": ()}, r"non-empty tuple of candidates .*, got \(\)"),
        ({"candidates": "mm"}, "non-empty tuple of candidates"),
        ({"candidates": ("mm", 3)}, r"preset name or a dict of a loop's parts .*got 3"),
        ({"candidates": ("nope",)}, r"unknown preset 'nope'; expected one of \['mm'"),
        (
            {"candidates": ({"estimator": Guards()},)},
            r"estimator must be one of RLS; got Guards\(",
        ),
        (
            {"candidates": ({"forgetting": 0.9},)},
            r"unknown parts \['forgetting'\]; a loop has \['detector', 'estimator'",
        ),
        ({"forgetting": 1.0}, "forgetting must be in"),
        ({"hysteresis": -1.0}, "hysteresis must be >= 0"),
        ({"hold": 1.5}, "hold must be an integer"),
    ],
)
def test_bad_supervisor_settings(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Supervisor(**{"candidates": ("mm",), **kwargs})


def test_bad_inputs_name_the_value_and_the_allowed_ones():
    with pytest.raises(ValueError, match=r"unknown preset 'nope'; expected one of"):
        SelfTuningController.preset("nope")
    with pytest.raises(
        ValueError, match="supervisor must be one of Supervisor, None; got 'mm'"
    ):
        SelfTuningController(supervisor="mm")
    with pytest.raises(ValueError, match=r"parts of a single loop \['estimator'\]"):
        SelfTuningController(supervisor=DEFAULT_SUPERVISOR, estimator=RLS())
    with pytest.raises(
        ValueError,
        match=r"detector must be one of Innovation, Cusum, RobustCusum, None; "
        r"got 'innovation'",
    ):
        SelfTuningController(detector="innovation")
    with pytest.raises(ValueError, match=r"estimator must be one of RLS; got Guards"):
        SelfTuningController(estimator=Guards())


def test_costs_restart_when_the_hold_ends():
    """three_changes seed 13: after the transient the candidates compare afresh.

    Without the restart the cost accrued during the transient handed the loop to a
    third candidate at sample 789 and the settled cost was 1.33x the oracle's
    (measured); with it the loop returns to the first candidate and stays within
    1.2x.
    """
    from baselines.benchmark import stress

    ep = stress.draw_episode("three_changes", 13)
    cost, switches = {}, []
    for c in ("oracle", "self_tuning"):
        env = stress.make_env(ep)
        ctrl = stress._make(stress.StressJob(c, "three_changes", 13), env, ep)
        cost[c] = stress.settled_cost(rollout(env, ctrl, seed=13))
        if c == "self_tuning":
            switches = ctrl._switching.switches
    ratio = cost["self_tuning"] / cost["oracle"]
    assert ratio <= 1.2, f"settled cost {ratio:.3g}x the oracle's, allowed <= 1.2"
    assert switches and switches[-1][1] == 0, f"ends on candidate {switches}"
