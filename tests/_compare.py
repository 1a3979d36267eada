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


def lockstep(
    envs: list[Any],
    seeds: list[int],
    singles: list[Any],
    batch: Any,
    *,
    steps: int = 1000,
    restart: tuple[int, int, int] | None = None,
    renew: bool = False,
    on_restart: Callable[[int, np.ndarray], None] | None = None,
    exact: bool = False,
) -> float:
    """Step single controllers on their envs; feed the batch the same observations.

    ``restart = (k, row, seed)`` starts a new episode in that row only at sample k;
    with ``renew`` a row whose episode ends starts another (seed ``100 + k``);
    ``on_restart(row, starts)`` follows each new episode (e.g. to hand the batch its
    schedule). ``exact`` asserts equal actions at every sample. Returns the largest
    difference between a single action and its row's.
    """
    obs = [e.reset(seed=s)[0] for e, s in zip(envs, seeds, strict=True)]
    start = np.ones(len(envs), dtype=bool)
    worst = 0.0
    for k in range(steps):
        if restart is not None and k == restart[0]:
            obs[restart[1]] = envs[restart[1]].reset(seed=restart[2])[0]
            start[restart[1]] = True
            if on_restart is not None:
                on_restart(restart[1], start.copy())
        starts = start.copy()
        got, _ = batch.predict(np.array(obs), episode_start=starts)
        assert got.shape == (len(envs), 1)
        start[:] = False
        for i, (e, c) in enumerate(zip(envs, singles, strict=True)):
            a, _ = c.predict(obs[i], episode_start=np.array([starts[i]]))
            if exact:
                assert a[0] == got[i, 0], (
                    f"row {i}, sample {k}: {got[i, 0]!r} != {a[0]!r}"
                )
            worst = max(worst, abs(float(a[0]) - float(got[i, 0])))
            obs[i], _, term, trunc, _ = e.step(a)
            if renew and (term or trunc):
                obs[i] = e.reset(seed=100 + k)[0]
                start[i] = True
    return worst
