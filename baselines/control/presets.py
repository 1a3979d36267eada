"""The self-tuning controller's presets: one entry each, by name.

:data:`PRESETS` maps a name to the keyword arguments of
:class:`~baselines.control.self_tuning.SelfTuningController` it sets;
``SelfTuningController.preset(name, model, **overrides)`` builds one, and the stress
suite runs each as ``self_tuning_<name>`` (``scripts/stress.py``). What each costs on
which family is measured in docs/STRESS.md. ``SelfTuningController()`` runs a
supervisor over ``mm`` and ``rig_fast_mm``
(:data:`~baselines.control.self_tuning.DEFAULT_SUPERVISOR`).

>>> sorted(PRESETS)
['mm', 'paper', 'rig', 'rig_fast', 'rig_fast_mm', 'rig_mm', 'robust', 'spikes']
>>> preset("rig")
{'detector': 'robust-cusum'}
"""

from __future__ import annotations

import copy
from typing import Any

__all__ = ["PRESETS", "preset"]

_ROBUST: dict[str, Any] = {
    "reset_covariance": 100.0,
    "rls_kwargs": {"error_clip": 1.0, "max_trace": 600.0},
}
_RIG: dict[str, Any] = {"detector": "robust-cusum"}
_RIG_FAST: dict[str, Any] = {**_RIG, "covariance": 100.0, "forgetting": 0.98}

#: name -> the controller's keyword arguments.
PRESETS: dict[str, dict[str, Any]] = {
    # The paper's algorithm alone: the innovation detector, RLS with an error clip
    # of 0.2, no supervisor.
    "paper": {"supervisor": None},
    # Faster re-identification after a change: a looser error clip and a reset to
    # 100 whose trace bound (600) lets it last.
    "robust": _ROBUST,
    # robust, keeping the design in use after a change until the restarted
    # estimate predicts better (baselines.control.supervision.MultipleModels).
    "mm": {**_ROBUST, "multiple_models": True},
    # The rig with a noisy sensor: the MAD-scaled, clipped CUSUM detector.
    "rig": _RIG,
    "rig_mm": {**_RIG, "multiple_models": True},
    # rig with a larger covariance and forgetting 0.98: the estimator tracks.
    "rig_fast": _RIG_FAST,
    "rig_fast_mm": {**_RIG_FAST, "multiple_models": True},
    # Rare large sensor outliers: the outlier gate, the robust-cusum detector, a
    # tight clip (3 x 50 um noise) loosened to 1.0 for 50 updates after a change.
    "spikes": {
        "detector": "robust-cusum",
        "reset_covariance": 100.0,
        "rls_kwargs": {"error_clip": 0.015, "max_trace": 600.0},
        "change_error_clip": 1.0,
        "change_clip_samples": 50,
        "outlier_gate": True,
    },
}


def preset(name: str) -> dict[str, Any]:
    """A copy of the settings of preset ``name`` (ValueError naming the allowed)."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; expected one of {sorted(PRESETS)}")
    return copy.deepcopy(PRESETS[name])
