"""The default supervisor with one setting of its held loops' detector changed."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from baselines.control.presets import preset
from baselines.control.supervision import DEFAULT_SUPERVISOR, Supervisor

HELD = ("triggered_reid", "triggered")  # the loops that hold their initial model


def default_with_held_detector(**changes: Any) -> Supervisor:
    """DEFAULT_SUPERVISOR whose held loops' ``Innovation`` detector has ``changes``."""
    cands = [
        {**preset(c), "detector": replace(preset(c)["detector"], **changes)}
        if c in HELD
        else c
        for c in DEFAULT_SUPERVISOR.candidates
    ]
    return replace(DEFAULT_SUPERVISOR, candidates=tuple(cands))
