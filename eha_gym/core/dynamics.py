"""Pure plant math: the ARX difference equation, for one plant or a batch.

No gymnasium import here. The single env, the vector env, the controllers' designs and
the tests all call :func:`arx_output`, so there is one implementation of the plant.

The difference equation (Eq. 6 of the paper, one sample of delay)::

    y(k+1) = -a1 y(k) - a2 y(k-1) - a3 y(k-2) + b1 u(k) + b2 u(k-1) + b3 u(k-2)
"""

from __future__ import annotations

from typing import Any

import numpy as np

from eha_gym.core.models import ModelSchedule
from eha_gym.core.task import entry_at

__all__ = ["arx_output", "ARXPlant"]


def arx_output(a: Any, b: Any, y_past: Any, u_past: Any) -> Any:
    """Next output of an ARX plant.

    Works on plain floats (the single env's hot path) and, unchanged, on arrays with a
    batch axis (the vector env): every argument is indexed on its first axis only, so
    ``a[i]`` may be a float or an array of shape ``(n,)`` and ``y_past[i]`` likewise.

    Parameters
    ----------
    a : sequence, length na
        ``[a1, ..., a_na]`` (floats or arrays of shape (n,)).
    b : sequence, length nb
        ``[b1, ..., b_nb]``.
    y_past : sequence, length >= na
        ``[y(k), y(k-1), ...]`` [m].
    u_past : sequence, length >= nb
        ``[u(k), u(k-1), ...]`` [V]: ``u(k)`` is the command applied at this step.

    Returns
    -------
    float or ndarray
        ``y(k+1) = -sum_i a_i y(k+1-i) + sum_j b_j u(k+1-j)`` [m].
    """
    if isinstance(y_past, np.ndarray) and y_past.ndim == 2 and len(a) > 0:
        # A batch (rows of shape (n,)): the loops below, accumulated in place in one
        # buffer (``0 - x`` is ``-x``, and ``-(a y)`` is ``(-a) y``: one pass fewer
        # where ``a[0]`` is a float, the same bits as the float path's ``-a[0] * y``).
        out = np.multiply(-a[0], y_past[0])
        t = np.empty_like(out)
        for i in range(1, len(a)):
            out -= np.multiply(a[i], y_past[i], out=t)
        for j in range(len(b)):
            out += np.multiply(b[j], u_past[j], out=t)
        return out
    if len(a) == 3 and len(b) == 3:
        # Floats at the paper's order, unrolled: the loops' operations in the same
        # order, 5x faster.
        return (
            -a[0] * y_past[0]
            - a[1] * y_past[1]
            - a[2] * y_past[2]
            + b[0] * u_past[0]
            + b[1] * u_past[1]
            + b[2] * u_past[2]
        )
    y: Any = 0.0
    for ai, yi in zip(a, y_past, strict=False):  # y_past may be longer than a
        y = y - ai * yi
    for bj, uj in zip(b, u_past, strict=False):
        y = y + bj * uj
    return y


class ARXPlant:
    """A scheduled ARX plant with its state, stepped one sample at a time.

    The plant starts at rest (``y = 0``, past commands 0). ``step(u)`` applies the
    valve voltage ``u(k)`` and returns ``y(k+1)``, produced by the model in force at
    sample ``k+1`` (so with the paper's schedule ``y(500)``, at t = 25 s, is the first
    output of H').

    Parameters
    ----------
    schedule : ModelSchedule
        Models and their start times.
    """

    def __init__(self, schedule: ModelSchedule) -> None:
        self.schedule = schedule
        self.dt = schedule.dt
        self._na = schedule.na
        self._nb = schedule.nb
        self._coeffs: list[tuple[tuple[float, ...], tuple[float, ...]]] = []
        for m in schedule.models:
            a = tuple(float(x) for x in m.A[1:]) + (0.0,) * (self._na - m.na)
            b = tuple(float(x) for x in m.B[1:]) + (0.0,) * (self._nb - m.nb)
            self._coeffs.append((a, b))
        self._changes = schedule.change_samples()
        self.reset()

    def reset(self, rng: np.random.Generator | None = None) -> float:
        """Back to rest at sample 0; returns ``y(0) = 0``."""
        self.k = 0
        self._entry = 0
        self._a, self._b = self._coeffs[0]
        self._next_change = self._changes[0] if self._changes else -1
        # [y(k), y(k-1), ..] and [u(k-1), u(k-2), ..], shifted in place.
        self._y: list[float] = [0.0] * self._na
        self._u: list[float] = [0.0] * self._nb
        return 0.0

    def step(self, u: float) -> float:
        """Apply ``u(k)`` [V] and return ``y(k+1)`` [m]."""
        k = self.k = self.k + 1
        if k == self._next_change:
            self._advance(k)
        up = self._u
        up.insert(0, u)
        up.pop()
        yp = self._y
        y = arx_output(self._a, self._b, yp, up)
        yp.insert(0, y)
        yp.pop()
        return y

    def _advance(self, k: int) -> None:
        # entry_at, not += 1: several changes may fall on one sample.
        self._entry = entry_at(self._changes, k)
        self._a, self._b = self._coeffs[self._entry]
        changes = self._changes
        self._next_change = changes[self._entry] if self._entry < len(changes) else -1

    @property
    def theta(self) -> np.ndarray:
        """``[a1..a_na, b1..b_nb]`` of the model that produced the latest output."""
        return np.array(self._a + self._b)

    def state_info(self) -> dict[str, float]:
        """No extra physical quantities for an ARX plant."""
        return {}

    def polynomials(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Per-sample ``(A, B)`` for samples ``0..n-1``; row k produces ``y(k)``."""
        return self.schedule.polynomials(n)
