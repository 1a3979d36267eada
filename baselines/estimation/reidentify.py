"""Re-identification from a buffer of recent samples, after a detected change.

:class:`SampleBuffer` keeps the last samples ``(k, phi, y)`` an estimator saw; on a
detected change, :func:`replay6` restarts the p = 6 estimate from a fresh covariance
and re-processes the buffered samples from the estimated change time on, with plain
recursive least squares (no error clip, no windup guard: the first samples of the new
plant are the informative ones). The result is the weighted, regularised least-squares
estimate on those samples,

``theta = argmin  sum_j lam^(n-1-j) (y_j - phi_j' theta)^2
+ lam^n (theta - theta0)' P0^-1 (theta - theta0)``,

``j = 0 .. n-1`` over the n replayed samples, so that six informative samples of a
noise-free plant give it to the accuracy the prior ``P0`` allows.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np

from baselines.estimation.rls6 import rls_step6

__all__ = ["BatchedSampleBuffer", "SampleBuffer", "replay6"]


class SampleBuffer:
    """The last `length` samples ``(k, phi, y)``, each with the estimate before it.

    Parameters
    ----------
    length : int
        Samples kept (>= 1).
    """

    def __init__(self, length: int) -> None:
        if isinstance(length, bool) or int(length) != length or length < 1:
            raise ValueError(f"length must be an integer >= 1, got {length!r}")
        self.length = int(length)
        self._samples: deque[tuple[int, list[float], float, list[float]]] = deque(
            maxlen=self.length
        )

    def __len__(self) -> int:
        return len(self._samples)

    def append(self, k: int, phi: list[float], y: float, theta: list[float]) -> None:
        """Keep sample ``k`` and the estimate ``theta`` before its update."""
        self._samples.append((k, phi, y, theta))

    def clear(self) -> None:
        """Forget every sample."""
        self._samples.clear()

    def since(self, k0: int) -> tuple[list[float], list[tuple[list[float], float]]]:
        """The kept samples from ``k0`` on: the estimate before the first, ``(phi, y)``.

        Oldest first; ValueError if no kept sample has ``k >= k0``.
        """
        kept = [s for s in self._samples if s[0] >= k0]
        if not kept:
            raise ValueError(f"no sample kept from k0={k0!r} on")
        return kept[0][3], [(phi, y) for _, phi, y, _ in kept]


class BatchedSampleBuffer:
    """:class:`SampleBuffer` for N rows: the last `length` samples of each row.

    Parameters
    ----------
    n_envs : int
        Number of rows N.
    length : int
        Samples kept per row (>= 1).
    """

    def __init__(self, n_envs: int, length: int) -> None:
        self.length = L = SampleBuffer(length).length
        self._k = np.zeros((n_envs, L), dtype=np.int64)
        self._phi = np.zeros((n_envs, L, 6))
        self._y = np.zeros((n_envs, L))
        self._theta = np.zeros((n_envs, L, 6))
        self._len = np.zeros(n_envs, dtype=np.int64)
        self._pos = np.zeros(n_envs, dtype=np.int64)  # where the next sample goes

    def clear(self, rows: Any) -> None:
        """Forget every sample of ``rows`` (a boolean mask)."""
        self._len[rows] = 0
        self._pos[rows] = 0

    def append(self, idx: Any, k: Any, phi: Any, y: Any, theta: Any) -> None:
        """Keep sample ``k`` of rows ``idx``.

        ``k``, ``y``: (N,); ``phi``: (6, N) columns; ``theta``: the estimates of the
        rows ``idx`` only, (6, len(idx)).
        """
        pos = self._pos[idx]
        self._k[idx, pos] = k[idx]
        self._phi[idx, pos] = phi[:, idx].T
        self._y[idx, pos] = y[idx]
        self._theta[idx, pos] = theta.T
        self._pos[idx] = (pos + 1) % self.length
        self._len[idx] = np.minimum(self._len[idx] + 1, self.length)

    def since(
        self, row: int, k0: int
    ) -> tuple[list[float], list[tuple[list[float], float]]]:
        """:meth:`SampleBuffer.since` of one row."""
        n = int(self._len[row])
        order = (self._pos[row] - n + np.arange(n)) % self.length  # oldest first
        kept = order[self._k[row, order] >= k0]
        if not kept.size:
            raise ValueError(f"no sample kept from k0={k0!r} on")
        phi, y = self._phi[row], self._y[row]
        samples = [(phi[j].tolist(), float(y[j])) for j in kept.tolist()]
        return self._theta[row, kept[0]].tolist(), samples


def replay6(
    theta: list[float],
    covariance: float,
    forgetting: float,
    samples: list[tuple[list[float], float]],
) -> tuple[list[float], list[float]]:
    """Plain RLS from ``(theta, covariance * I)`` over ``samples``: ``(theta, P)``.

    ``P`` is the upper triangle (:data:`~baselines.estimation.rls6.UPPER6`).
    ValueError if P stops being positive definite in floating point or an error is
    not finite.
    """
    c = float(covariance)
    P = [c if i == j else 0.0 for i in range(6) for j in range(i, 6)]
    th = list(theta)
    for phi, y in samples:
        eps, xi, th_new, P_new, _ = rls_step6(P, th, phi, y, forgetting, float("inf"))
        if th_new is None or P_new is None or not math.isfinite(eps):
            raise ValueError(
                f"re-identification failed at phi={phi}, y={y!r}: eps={eps!r}, "
                f"phi' P phi={xi!r}"
            )
        th, P = th_new, P_new
    return th, P
