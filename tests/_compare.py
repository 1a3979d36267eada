"""Comparing the nested results of two envs: tuples, info dicts, object arrays.

``assert_tree(got, want, where, leaf)`` walks both structures alike (tuples by
position, dicts by key with the same keys, object arrays element by element:
arrays and dicts in them walked on, anything else compared with ``==``) and calls
``leaf(got, want, where)`` on every other pair of arrays; ``where`` names the path.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np


def assert_tree(
    got: Any, want: Any, where: str, leaf: Callable[[np.ndarray, np.ndarray, str], None]
) -> None:
    """Assert that ``got`` has ``want``'s structure and ``leaf`` accepts its arrays."""
    if isinstance(want, tuple):
        assert len(got) == len(want), where
        for i, (g, w) in enumerate(zip(got, want, strict=True)):
            assert_tree(g, w, f"{where}[{i}]", leaf)
        return
    if isinstance(want, dict):
        assert set(got) == set(want), (where, set(got) ^ set(want))
        for key in want:
            assert_tree(got[key], want[key], f"{where}/{key}", leaf)
        return
    g, w = np.asarray(got), np.asarray(want)
    assert g.shape == w.shape, (where, g.shape, w.shape)
    if w.dtype == object:
        for gi, wi in zip(g.ravel(), w.ravel(), strict=True):
            if isinstance(wi, (np.ndarray, dict)):
                assert_tree(gi, wi, where, leaf)
            else:
                assert gi == wi, (where, gi, wi)
        return
    leaf(g, w, where)


def assert_same_trajectory(a: Any, b: Any) -> None:
    """Two :class:`baselines.evaluation.Trajectory` equal to the bit (arrays, flags)."""
    import dataclasses

    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            assert np.array_equal(x, y, equal_nan=True), f.name
        else:
            assert x == y, f.name
