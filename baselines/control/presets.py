"""The self-tuning controller's presets: one entry each, by name.

:data:`PRESETS` maps a name to the parts of one loop of
:class:`~baselines.control.self_tuning.SelfTuningController` (``estimator``,
``detector``, ``guards``: :mod:`baselines.control.parts`; a part left out is the
controller's default). ``SelfTuningController.preset(name, model, **overrides)``
builds one, a :class:`~baselines.control.supervision.Supervisor` takes names as
candidates, and the stress suite runs each as ``self_tuning_<name>``
(``scripts/stress.py``). What each costs on which family is measured in
docs/STRESS.md. ``SelfTuningController()`` runs a supervisor over
``triggered_reid``, ``triggered`` and ``spikes``
(:data:`~baselines.control.supervision.DEFAULT_SUPERVISOR`).

>>> sorted(PRESETS)  # doctest: +NORMALIZE_WHITESPACE
['mm', 'mm_reid', 'paper', 'rig', 'rig_fast', 'rig_fast_mm', 'rig_mm', 'robust',
 'spikes', 'triggered', 'triggered_reid']
>>> preset("rig") == {"detector": RobustCusum()}
True
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from baselines.control.parts import RLS, Guards, Innovation, MultipleModels, RobustCusum
from baselines.estimation.outliers import OutlierGate

__all__ = ["PRESETS", "preset"]

_ROBUST = RLS(reset_covariance=100.0, error_clip=1.0)
_RIG_FAST = RLS(covariance=100.0, forgetting=0.98)
_MM = Guards(multiple_models=MultipleModels())
# P0 = 1e-12 I and no forgetting: the estimate holds the initial model until a
# detected change resets the covariance.
_TRIGGERED = RLS(
    covariance=1e-12, forgetting=1.0, reset_covariance=100.0, error_clip=1.0
)
# The innovation detector that withdraws a sensor outlier's alarm (two samples of
# look-ahead) and relearns the noise level after each alarm. Its first noise level
# is the MAD of 40 samples: white sensor noise enters the equation errors through
# A(q), so they are correlated, and 20 of them left the level low enough on some
# episodes for ordinary noise to alarm. For the same reason its threshold is 4.5,
# not 4: a kept false alarm on ordinary noise costs these loops their exact initial
# model, and the next sensor spike is then no longer explained by it (an
# outlier's alarm is withdrawn only under that model). Its hold-off (60 samples, 3 s)
# outlasts the reference's 2.5 s steps: after a reset the estimate learns from one
# step before the detector tests it at the next (with 50, the rig's load-mass
# episodes reset at every step).
_SCREENED = Innovation(
    threshold=4.5, warmup=40, holdoff=60, outlier_lookahead=2, sigma_relearn=True
)

#: name -> the parts of the loop (a part left out: the controller's default).
PRESETS: dict[str, dict[str, Any]] = {
    # The paper's algorithm alone (the parts' defaults): RLS with an error clip of
    # 0.2, the innovation detector, no guards.
    "paper": {"estimator": RLS(), "detector": Innovation(), "guards": Guards()},
    # Faster re-identification after a change: a looser error clip and a reset to
    # 100 (the trace guard's bound follows it).
    "robust": {"estimator": _ROBUST},
    # robust, keeping the design in use after a change until the restarted
    # estimate predicts better (baselines.control.parts.MultipleModels).
    "mm": {"estimator": _ROBUST, "guards": _MM},
    # The rig with a noisy sensor: the MAD-scaled, clipped CUSUM detector.
    "rig": {"detector": RobustCusum()},
    "rig_mm": {"detector": RobustCusum(), "guards": _MM},
    # rig with a larger covariance and forgetting 0.98: the estimator tracks.
    "rig_fast": {"estimator": _RIG_FAST, "detector": RobustCusum()},
    "rig_fast_mm": {"estimator": _RIG_FAST, "detector": RobustCusum(), "guards": _MM},
    # mm re-identifying after a change from the last 30 samples, from a reset to
    # 1000.
    "mm_reid": {
        "estimator": RLS(reset_covariance=1000.0, error_clip=1.0, reidentify=30),
        "guards": _MM,
    },
    # Adaptation on demand: the initial (commissioning) model is trusted until the
    # detector fires; then the covariance is reset to 100 and the new plant
    # identified without forgetting; multiple models keep the design in use until
    # the new estimate predicts better. The detector takes an alarm back when the
    # next samples show a sensor outlier, and relearns the noise level after each
    # alarm.
    "triggered": {"estimator": _TRIGGERED, "detector": _SCREENED, "guards": _MM},
    # triggered, re-identifying after a change from the last 30 samples, from a
    # reset to 1000.
    "triggered_reid": {
        "estimator": replace(_TRIGGERED, reset_covariance=1000.0, reidentify=30),
        "detector": _SCREENED,
        "guards": _MM,
    },
    # Rare large sensor outliers: the outlier gate, the robust-cusum detector, a
    # tight clip (3 x 50 um noise) loosened to 1.0 for 50 updates after a change.
    # The detector's threshold 7 (not 10) alarms after three samples at its clip
    # (3 - 0.5 per sample), not four: this loop has the spiky sensor's episodes.
    "spikes": {
        "estimator": RLS(
            reset_covariance=100.0,
            error_clip=0.015,
            change_error_clip=1.0,
            change_clip_samples=50,
        ),
        "detector": RobustCusum(h=7.0),
        "guards": Guards(outlier_gate=OutlierGate()),
    },
}


def preset(name: str) -> dict[str, Any]:
    """The parts of preset ``name`` (ValueError naming it and the allowed ones)."""
    if not isinstance(name, str) or name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; expected one of {sorted(PRESETS)}")
    return dict(PRESETS[name])
