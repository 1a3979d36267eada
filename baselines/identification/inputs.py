"""The excitation signal: a pseudo-random binary sequence."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from baselines.identification._validation import (
    FloatArray,
    as_int,
    as_positive_float,
    make_rng,
)

__all__ = ["prbs"]


def _register_length(register_length: int | None, nbits: int) -> int:
    """``register_length`` checked (2..32), or the least m with 2^m - 1 >= nbits."""
    if register_length is None:
        m = 2
        while (2**m - 1) < nbits and m < 32:
            m += 1
        return m
    m = as_int(register_length, "register_length", 2)
    if m > 32:
        raise ValueError(f"register_length must be in 2..32, got {m}")
    return m


def _nonzero_state(g: np.random.Generator, m: int) -> NDArray[np.int64]:
    """Random LFSR state of ``m`` bits, redrawn until not all zero."""
    state = g.integers(0, 2, size=m)
    while not state.any():
        state = g.integers(0, 2, size=m)
    return state


def prbs(
    n: int,
    rng: np.random.Generator | int | None = None,
    *,
    amplitude: float = 1.0,
    min_hold: int = 1,
    register_length: int | None = None,
) -> FloatArray:
    r"""Pseudo-random binary sequence from a maximum-length LFSR (m-sequence).

    Parameters
    ----------
    n : int
        Number of samples, >= 1.
    rng : numpy Generator, int seed or None
        Draws the (non-zero) initial register state, i.e. a random cyclic shift of
        the sequence. None: scipy's all-ones state (deterministic).
    amplitude : float, default 1.0
        Output levels ``-amplitude`` and ``+amplitude`` (input units).
    min_hold : int, default 1
        Each bit is held for ``min_hold`` samples (a clock divider that moves the
        power to lower frequencies, see Notes).
    register_length : int, optional
        ``m`` in 2..32; default the smallest ``m`` whose period ``2^m - 1`` covers
        ``ceil(n / min_hold)`` bits (so no period repeats in the record).

    Returns
    -------
    ndarray, shape (n,)
        Values in ``{-amplitude, +amplitude}`` (bit 1 -> ``+amplitude``).

    Raises
    ------
    ValueError
        If an argument is out of range.

    Notes
    -----
    Bits come from ``scipy.signal.max_len_seq`` (Fibonacci LFSR with primitive
    feedback taps). The sequence is periodic with period ``P = 2^m - 1`` bits,
    i.e. ``P min_hold`` samples. Over one period (``min_hold = 1``) it has
    ``2^(m-1)`` ones and ``2^(m-1) - 1`` zeros, so the mean is ``amplitude / P``,
    and its circular autocorrelation is

    .. math:: R(\tau) = a^2 \;(\tau \equiv 0 \bmod P), \qquad
              R(\tau) = -a^2 / P \; \text{otherwise},

    which makes the ``n x n`` covariance matrix nonsingular for every ``n <= P``:
    the periodic sequence is persistently exciting of order ``P`` [1]_. With
    ``min_hold = h`` the spectrum is ``|sinc(f h Ts)|^2``-shaped, with its first
    null at ``1 / (h Ts)``.

    References
    ----------
    .. [1] T. Soderstrom and P. Stoica, *System Identification*, 1989, Sec. 5.2.

    Examples
    --------
    >>> u = prbs(1000, np.random.default_rng(0), amplitude=0.5)
    >>> sorted(set(u.tolist()))
    [-0.5, 0.5]
    """
    n = as_int(n, "n", 1)
    a = as_positive_float(amplitude, "amplitude")
    h = as_int(min_hold, "min_hold", 1)
    nbits_needed = -(-n // h)
    m = _register_length(register_length, nbits_needed)
    state = None if rng is None else _nonzero_state(make_rng(rng), m)
    bits = signal.max_len_seq(m, state=state, length=nbits_needed)[0]
    seq = np.where(bits.astype(bool), a, -a).astype(np.float64)
    return np.repeat(seq, h)[:n]
