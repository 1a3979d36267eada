"""The two-model supervisor of SelfTuningController (``multiple_models``).

Reference values by hand (the monitoring signal, a switch on constructed errors) and
recomputed from the closed loop's own data with a direct (non-recursive) sum.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import eha_gym  # noqa: F401
from baselines.benchmark.stress import EXTRA_CONTROLLERS
from baselines.control.parts import Guards, Innovation, MultipleModels
from baselines.control.presets import preset
from baselines.control.self_tuning import (
    SelfTuningController,
)
from baselines.control.supervision import MonitoringSignal, _Supervisor
from baselines.evaluation import rollout
from eha_gym.core.models import paper_models


def test_monitoring_signal_by_hand():
    """a = 2, b = 1, l = 0.5 on e = 1, -2, 3: S = 1, 4.5, 11.25; J = 3, 12.5, 29.25."""
    sig = MonitoringSignal(2.0, 1.0, 0.5)
    got = [sig.update(e) for e in (1.0, -2.0, 3.0)]
    assert got == pytest.approx([3.0, 12.5, 29.25], rel=1e-15), got
    sig.reset()
    assert sig.update(0.5) == pytest.approx(2 * 0.25 + 0.25), "reset must clear S"


def _errors_run(settings: MultipleModels, fresh: list[float]) -> int | None:
    """Feed the supervisor a held error of 1 and the given fresh errors."""
    sup = _Supervisor(settings)
    sup.start([0.0] * 6)  # held model 0: its error is y itself
    phi = [0.0] * 6
    for n, e in enumerate(fresh, start=1):
        if sup.update(100 + n, phi, 1.0, e):
            return n
    return None


def test_switch_on_a_constructed_case():
    """Held error 1, fresh 1, 0.1, 0.1, 0.1 (a = b = 1, l = 0.9, h = 2).

    By hand: J_held = 2, 2.9, 3.71, 4.439; J_fresh = 2, 0.92, 0.839, 0.7661; so
    3 J_fresh < J_held first at n = 2 (2.76 < 2.9). With min_samples = 3 the switch
    waits to n = 3 (2.517 < 3.71); at hysteresis 3 (4 J_fresh: 3.68 > 2.9,
    3.356 < 3.71) also n = 3; at hysteresis 5 (6 J_fresh: 5.52, 5.034, 4.5966 against
    2.9, 3.71, 4.439) never within the four samples.
    """
    fresh = [1.0, 0.1, 0.1, 0.1]
    base = dict(a=1.0, b=1.0, forgetting=0.9, b1_ratio=None)
    assert (
        _errors_run(MultipleModels(**base, hysteresis=2.0, min_samples=1), fresh) == 2
    )
    assert (
        _errors_run(MultipleModels(**base, hysteresis=2.0, min_samples=3), fresh) == 3
    )
    assert (
        _errors_run(MultipleModels(**base, hysteresis=3.0, min_samples=1), fresh) == 3
    )
    assert (
        _errors_run(MultipleModels(**base, hysteresis=5.0, min_samples=1), fresh)
        is None
    )


def test_trust_region_is_relative_to_the_held_model():
    sup = _Supervisor(MultipleModels(b1_ratio=(0.33, 3.0)))
    sup.start([0.0, 0.0, 0.0, 1.0, 1.0, 1.0])  # held B(1) = 3
    assert sup.trusts([9.0, 9.0, 9.0, 1.0, 0.0, 0.0])  # B(1) = 1: ratio 0.333
    assert not sup.trusts([0.0, 0.0, 0.0, 0.5, 0.0, 0.0])  # ratio 0.167
    assert not sup.trusts([0.0, 0.0, 0.0, -3.0, 0.0, 0.0])  # wrong sign
    assert sup.trusts([0.0, 0.0, 0.0, 3.0, 3.0, 3.0])  # ratio 3
    assert not sup.trusts([0.0, 0.0, 0.0, 3.0, 3.0, 3.1])  # ratio 3.03
    assert not _Supervisor(MultipleModels(b1_ratio=None)).trusts([0.0] * 6)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(a=-1.0), "a must be"),
        (dict(a=0.0, b=0.0), "a > 0 or b > 0"),
        (dict(forgetting=1.5), "forgetting must be"),
        (dict(hysteresis=-0.1), "hysteresis must be"),
        (dict(min_samples=0), "min_samples must be"),
        (dict(min_samples=2.5), "min_samples must be"),
        (dict(b1_ratio=(3.0, 1.0)), "b1_ratio must be"),
        (dict(b1_ratio=(0.0, 1.0)), "b1_ratio must be"),
    ],
)
def test_bad_settings_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        MultipleModels(**kwargs)


def test_controller_refuses_a_wrong_type():
    with pytest.raises(
        ValueError, match=r"multiple_models must be one of MultipleModels, None; got \("
    ):
        Guards(multiple_models=(1.0, 1.0))  # type: ignore[arg-type]


def _closed_loop(settings: MultipleModels):
    """The paper's episode under robust() with the option; per-step data."""
    env = gym.make("EHA-v0")
    ctrl = SelfTuningController.preset(
        "robust", env=env, guards=Guards(multiple_models=settings)
    )
    obs, _ = env.reset(seed=0)
    ctrl.reset()
    laws, ys, phis = [], [], []
    lay, s, um = ctrl.layout, ctrl.layout.position_scale, ctrl.u_max
    for _ in range(1000):
        y = np.asarray(obs)[lay.position] * s
        u = np.asarray(obs)[lay.action] * um
        ys.append(y[0])
        phis.append([-y[1], -y[2], -y[3], u[0], u[1], u[2]])
        action, _ = ctrl.predict(obs)
        laws.append(ctrl.law)
        obs, _, term, trunc, _ = env.step(action)
        if term or trunc:
            break
    env.close()
    return ctrl, laws, np.array(ys), np.array(phis)


def test_closed_loop_keeps_the_design_until_the_fresh_model_predicts_better():
    """The paper's change: the design in use is kept from the reset to the switch.

    The switch sample is recomputed from the loop's data: the held model's errors
    from the estimate the design in use was made of (history, sample before the
    reset), the fresh model's from the estimator's a-priori errors, J by a direct
    sum (physical units: the comparison does not depend on the scale).
    """
    settings = MultipleModels(b1_ratio=None, min_samples=3)
    ctrl, laws, ys, phis = _closed_loop(settings)
    resets = [e.k for e in ctrl.reset_events]
    switches = ctrl.supervisor.switches
    assert resets and resets[0] >= 500, f"resets {resets}: the change is at 500"
    kr = resets[0]
    assert switches, "the fresh model never took over"
    ks = switches[0]
    assert ks - kr >= 3, f"switch at {ks}, reset at {kr}: min_samples is 3"
    # The law is the one in use before the reset until the switch, then moves.
    assert all(laws[k] == laws[kr - 1] for k in range(kr, ks)), "design not kept"
    assert laws[ks] != laws[kr - 1]
    # The switch recomputed.
    theta_held = ctrl.history.theta[kr - 1]
    eps = np.array(ctrl.history.eps)
    expected = None
    for k in range(kr + 1, ks + 1):
        j = np.arange(kr + 1, k + 1)
        w = 0.9 ** (k - j)
        e_h = ys[j] - phis[j] @ theta_held
        e_f = eps[j]
        J_h = e_h[-1] ** 2 + np.sum(w * e_h**2)
        J_f = e_f[-1] ** 2 + np.sum(w * e_f**2)
        if k - kr >= 3 and 3.0 * J_f < J_h:
            expected = k
            break
    assert expected == ks, f"switch at {ks}, recomputed {expected}"


def test_off_by_default_and_presets_unchanged():
    for ctrl in (
        SelfTuningController.paper(),
        SelfTuningController.preset("robust"),
        SelfTuningController.preset("rig"),
        SelfTuningController.preset("spikes"),
    ):
        assert ctrl.multiple_models is None and ctrl.supervisor is None
    mm = Guards(multiple_models=MultipleModels())
    assert SelfTuningController(guards=mm).multiple_models == MultipleModels()


def test_stress_controller_is_robust_with_the_option():
    from eha_gym.core.models import ARXModel  # noqa: F401

    env = gym.make("EHA-v0")
    ctrl = EXTRA_CONTROLLERS["self_tuning_mm"](env, paper_models()[0])
    assert ctrl.multiple_models == MultipleModels()
    assert ctrl.reset_covariance == preset("robust")["estimator"].reset_covariance
    env.close()


def test_batched_runs_multiple_models():
    """The batched twin has the option (its equality: tests/test_batched_supervisor)."""
    single = SelfTuningController(guards=Guards(multiple_models=MultipleModels()))
    a, _ = single.predict(np.zeros((2, single.layout.size)))
    assert a.shape == (2, 1)
    assert single._batched[2].multiple_models == MultipleModels()


class _FireOnce:
    """A detector that fires at its first update."""

    def __init__(self) -> None:
        self.events: list = []
        self.calls = 0

    def reset(self) -> None:
        self.calls = 0

    def update(self, k, eps, phi, P) -> bool:
        self.calls += 1
        return self.calls == 1


class _FireOncePart(Innovation):
    """A detector part whose detector is :class:`_FireOnce`."""

    def build(self, dt):
        return _FireOnce()


def test_held_model_is_the_one_of_the_design_in_use():
    """Held: the estimate last designed on (here B = H's halved), not H."""
    H = paper_models()[0]
    ctrl = SelfTuningController(
        H,
        detector=_FireOncePart(),
        guards=Guards(multiple_models=MultipleModels(b1_ratio=None)),
    )
    ctrl.reset()
    bf = ctrl.b_factor
    half = [*H.A[1:], *(0.5 * bf * np.asarray(H.B[1:]))]
    ctrl.rls.set_theta(half)
    ctrl._redesign()
    law = ctrl.law
    obs = np.linspace(0.1, 0.9, ctrl.layout.size)
    ctrl.predict(obs)  # k = 0: no update
    ctrl.predict(obs)  # k = 1: update, the detector fires
    assert ctrl.supervisor.active
    np.testing.assert_allclose(ctrl.supervisor.theta, half, rtol=1e-15, atol=0)
    assert ctrl.law == law, "the design in use must be kept at the reset"


def test_stress_episode_where_the_fresh_estimate_reverses_the_gain():
    """at_step seed 19: the fresh estimate's B(1) passes 0 at the sample after the reset.

    Two guards keep the loop: mm holds its design until the fresh model predicts
    better; robust() refuses the re-design on the reversed static gain (logged at
    sample 901). Without the latter robust() cost 6.2x the oracle after the change
    (measured). Bound: 1.2x for both.
    """
    from baselines.benchmark import stress

    ep = stress.draw_episode("at_step", 19)
    cost, events = {}, {}
    for c in ("oracle", "self_tuning_robust", "self_tuning_mm"):
        env = stress.make_env(ep)
        ctrl = stress._make(stress.StressJob(c, "at_step", 19), env, ep)
        traj = rollout(env, ctrl, seed=19)
        cost[c] = stress.post_change_cost(traj)
        events[c] = [(e.k, e.reason) for e in getattr(ctrl, "design_events", [])]
    for c in ("self_tuning_mm", "self_tuning_robust"):
        ratio = cost[c] / cost["oracle"]
        assert ratio <= 1.2, f"{c} at {ratio:.3g}x the oracle, allowed <= 1.2"
    (k, reason), *_ = events["self_tuning_robust"]
    assert k == 901 and "sign opposite to the initial model's" in reason
