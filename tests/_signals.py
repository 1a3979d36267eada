"""The excitation of the identification tests: a maximum-length binary sequence."""

from __future__ import annotations

import numpy as np
from scipy import signal


def prbs(n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` samples of +-1 from the shortest m-sequence covering them, random shift."""
    m = 2
    while 2**m - 1 < n and m < 32:
        m += 1
    state = rng.integers(0, 2, size=m)
    while not state.any():
        state = rng.integers(0, 2, size=m)
    bits = signal.max_len_seq(m, state=state, length=n)[0]
    return np.where(bits.astype(bool), 1.0, -1.0)
