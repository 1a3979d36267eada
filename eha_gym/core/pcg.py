"""numpy's ``default_rng`` draws that the envs use, for many seeds at once.

An env's episode seeds its streams with ``np.random.default_rng(seed)`` (a
``SeedSequence`` hashed into a ``PCG64`` state) and draws a few numbers from it;
building that generator costs ~12 us, far more than the draws. This module computes
the same numbers for an array of seeds with a fixed number of numpy calls:

- :func:`seed_states`: the ``PCG64`` state of ``default_rng(seed)`` (numpy's
  ``SeedSequence`` mixing and ``generate_state(4, uint64)``, then ``PCG64``'s seeding);
- :func:`random`: ``Generator.random()`` draws (``(next64 >> 11) * 2**-53``);
- :func:`bounded_int63`: ``Generator.integers(0, 2**63 - 1)`` draws (Lemire's
  method, with its rejections);
- :func:`states_of` / :func:`set_states`: a generator's state as arrays and back.

States are four ``uint64`` arrays ``(state_hi, state_lo, inc_hi, inc_lo)`` (PCG64's
128-bit state and increment), advanced in place. The arithmetic is numpy's own
(``SeedSequence``, ``PCG64`` and ``Generator.random``/``integers`` are documented
algorithms, the last two with NEP 19's caveat that ``Generator`` streams may change
between numpy versions), written with uint64 arrays (128-bit products from 32-bit
halves). :func:`available` checks it against numpy's generators at first use; where
they differ (a numpy whose streams moved), callers fall back to ``default_rng``.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

__all__ = [
    "available",
    "bounded_int63",
    "int63_draws",
    "random",
    "seed_states",
    "set_states",
    "states_of",
]

_U32 = np.uint64(0xFFFFFFFF)
_S32 = np.uint64(32)
_S16 = np.uint64(16)
# SeedSequence's hash constants (numpy/random/bit_generator.pyx).
_INIT_A = 0x43B0D7E5
_MULT_A = 0x931E8875
_INIT_B = 0x8B51F9DD
_MULT_B = 0x58F38DED
_MIX_L = np.uint64(0xCA01F9DD)
_MIX_R = np.uint64(0x4973F715)
_POOL = 4
# PCG64's default 128-bit multiplier.
_MUL_HI = np.uint64(2549297995355413924)
_MUL_LO = np.uint64(4865540595714422341)

States = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def _hash_consts(start: int, mult: int, n: int) -> list[int]:
    """The data-independent hash constants of SeedSequence, in order of use."""
    out, h = [], start
    for _ in range(n):
        out.append(h)
        h = (h * mult) & 0xFFFFFFFF
    return out


# mix_entropy uses INIT_A's sequence: 4 words in, then 12 pool mixes; each use reads
# the constant, then advances it before the multiplication (17 values).
_A_COLS = np.array(_hash_consts(_INIT_A, _MULT_A, 17), dtype=np.uint64)[:, None]
_B_COLS = np.array(_hash_consts(_INIT_B, _MULT_B, 9), dtype=np.uint64)[:, None]
_count = np.count_nonzero


M128 = (1 << 128) - 1
_MUL = (int(_MUL_HI) << 64) | int(_MUL_LO)


def _split(values: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """128-bit ints as a column of high and a column of low uint64 words."""
    m = (1 << 64) - 1
    hi = np.array([[v >> 64] for v in values], dtype=np.uint64)
    lo = np.array([[v & m] for v in values], dtype=np.uint64)
    return hi, lo


def _jumps(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``MUL**j`` and ``sum(MUL**i, i < j)`` mod 2**128 for j = 1..n, as columns.

    ``j`` LCG steps of PCG64 take ``state`` to ``MUL**j state + G_j inc``.
    """
    a, g, A, G = 1, 0, [], []
    for _ in range(n):
        g = (g + a) & M128
        a = (a * _MUL) & M128
        A.append(a)
        G.append(g)
    return (*_split(A), *_split(G))


_JUMPS = {n: _jumps(n) for n in (1, 2, 3)}


def _hashmix(value: np.ndarray, c: Any, c_next: Any) -> np.ndarray:
    # value ^= h; h *= MULT_A; value *= h; value ^= value >> 16 (all mod 2**32).
    v = (value ^ c) * c_next & _U32
    return v ^ (v >> _S16)


def _mix(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    r: Any = _MIX_L * x - _MIX_R * y  # (uint64: typed loosely by numpy's stubs)
    r &= _U32
    return r ^ (r >> _S16)


def _mul64(a: np.ndarray, b: Any) -> tuple[np.ndarray, np.ndarray]:
    """The 128-bit product of uint64 ``a`` and ``b``: ``(high, low)``."""
    a0, a1 = a & _U32, a >> _S32
    b0, b1 = b & _U32, b >> _S32
    p00, p01, p10 = a0 * b0, a0 * b1, a1 * b0
    mid = (p00 >> _S32) + (p01 & _U32) + (p10 & _U32)
    lo = (p00 & _U32) | (mid << _S32)
    hi = a1 * b1 + (p01 >> _S32) + (p10 >> _S32) + (mid >> _S32)
    return hi, lo


def _mul128(
    a_hi: Any, a_lo: Any, b_hi: Any, b_lo: Any
) -> tuple[np.ndarray, np.ndarray]:
    """``a * b`` mod 2**128 of (high, low) uint64 pairs (broadcast)."""
    hi, lo = _mul64(a_lo, b_lo)
    return hi + a_hi * b_lo + a_lo * b_hi, lo


def _states_after(st: States, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The states ``1..n`` LCG steps on: ``(hi, lo)`` of shape ``(n, rows)``."""
    A_hi, A_lo, G_hi, G_lo = _JUMPS[n]
    h1, l1 = _mul128(st[0], st[1], A_hi, A_lo)
    h2, l2 = _mul128(st[2], st[3], G_hi, G_lo)
    lo = l1 + l2
    return h1 + h2 + (lo < l1), lo


def _output(s_hi: np.ndarray, s_lo: np.ndarray) -> np.ndarray:
    """PCG64's XSL-RR output of stepped states."""
    v = s_hi ^ s_lo
    rot = s_hi >> np.uint64(58)
    return (v >> rot) | (v << ((np.uint64(64) - rot) & np.uint64(63)))


def _draws(st: States, n: int) -> np.ndarray:
    """The next ``n`` 64-bit outputs of every row, ``(n, rows)``; ``st`` advanced."""
    hi, lo = _states_after(st, n)
    st[0][...] = hi[-1]
    st[1][...] = lo[-1]
    return _output(hi, lo)


def seed_states(seeds: Any) -> States:
    """``PCG64`` states of ``default_rng(s)`` for seeds ``0 <= s < 2**64``."""
    s = np.asarray(seeds, dtype=np.uint64)
    # SeedSequence(s): the entropy as 32-bit words (one word for s < 2**32, whose
    # missing second word hashes as the 0 the pool's padding hashes), mixed into a
    # pool of 4 words. Each hashmix reads the running hash constant and advances it
    # (its sequence does not depend on the data: precomputed).
    c = _A_COLS
    pool = np.zeros((_POOL, len(s)), dtype=np.uint64)
    pool[0] = s & _U32
    pool[1] = s >> _S32
    pool = _hashmix(pool, c[:_POOL], c[1 : _POOL + 1])
    at = _POOL
    for i_src in range(_POOL):
        # The three destinations of one source read it unchanged: one pass for them.
        dst = [i for i in range(_POOL) if i != i_src]
        h = _hashmix(pool[i_src], c[at : at + 3], c[at + 1 : at + 4])
        pool[dst] = _mix(pool[dst], h)
        at += 3
    # generate_state(4, uint64): 8 words from the cycled pool, paired little-endian.
    out = _hashmix(np.concatenate((pool, pool)), _B_COLS[:8], _B_COLS[1:9])
    st64 = out[0::2] | (out[1::2] << _S32)
    # PCG64(seed_seq): initstate = st64[0:2], initseq = st64[2:4] (high word first);
    # inc = initseq << 1 | 1; state = 0, step, state += initstate, step.
    inc_hi = (st64[2] << np.uint64(1)) | (st64[3] >> np.uint64(63))
    inc_lo = (st64[3] << np.uint64(1)) | np.uint64(1)
    # One step from 0 is inc; then + initstate.
    lo = inc_lo + st64[1]
    hi = inc_hi + st64[0] + (lo < inc_lo)
    st: States = (hi, lo, inc_hi, inc_lo)
    h1, l1 = _states_after(st, 1)
    st[0][...] = h1[0]
    st[1][...] = l1[0]
    return st


def random(st: States, n: int) -> np.ndarray:
    """``n`` ``Generator.random()`` draws per row: shape ``(rows, n)``, float64."""
    x = _draws(st, n) >> np.uint64(11)
    return (x * (1.0 / 9007199254740992.0)).T


_RANGE63 = np.uint64(2**63 - 1)  # integers(0, 2**63 - 1): 2**63 - 1 values
_THRESH63 = np.uint64((2**64 - 2**63 + 1) % (2**63 - 1))  # (2**64-1 - rng) % excl


def _int63_one(st: States) -> np.ndarray:
    """One draw per row, rejections redrawn (Lemire's method, as numpy's)."""
    hi, lo = _mul64(_draws(st, 1)[0], _RANGE63)
    redo = np.flatnonzero(lo < _THRESH63)
    while redo.size:
        sub: States = (st[0][redo], st[1][redo], st[2][redo], st[3][redo])
        h2, l2 = _mul64(_draws(sub, 1)[0], _RANGE63)
        st[0][redo] = sub[0]
        st[1][redo] = sub[1]
        hi[redo] = h2
        redo = redo[l2 < _THRESH63]
    return hi.astype(np.int64)


def bounded_int63(st: States, n: int = 1) -> np.ndarray:
    """``n`` ``Generator.integers(0, 2**63 - 1)`` draws per row: ``(rows, n)`` int64."""
    saved = (st[0].copy(), st[1].copy())
    hi, lo = _mul64(_draws(st, n), _RANGE63)
    if not _count(lo < _THRESH63):
        return hi.T.astype(np.int64)
    # A rejection (p ~ 2e-19 a draw) shifts the later draws: draw one at a time.
    st[0][...], st[1][...] = saved
    return np.stack([_int63_one(st) for _ in range(n)], axis=1)


def int63_draws(bit_gen: Any, n: int) -> list[int]:
    """``n`` ``Generator.integers(0, 2**63 - 1)`` draws of a PCG64 generator's stream.

    From its raw 64-bit outputs (``random_raw``: ``next_uint64``, what ``integers``
    reads for a range above 32 bits) by Lemire's method on Python ints: ~3x faster
    than ``n`` scalar ``integers`` calls. ``bit_gen`` must be a ``PCG64``.
    """
    out: list[int] = []
    r, m64, thresh = 2**63 - 1, (1 << 64) - 1, int(_THRESH63)
    while len(out) < n:  # (each output gives at most one draw: none drawn too many)
        for x in bit_gen.random_raw(n - len(out)).tolist():
            m = x * r
            if m & m64 >= thresh:  # else rejected: the next output is drawn instead
                out.append(m >> 64)
    return out


def states_of(gens: list[np.random.Generator]) -> States | None:
    """The PCG64 states of ``gens`` as arrays (None: one is not a plain PCG64)."""
    rows = []
    for g in gens:
        d = g.bit_generator.state
        if d["bit_generator"] != "PCG64" or d["has_uint32"]:
            return None
        rows.append((d["state"]["state"], d["state"]["inc"]))
    m = (1 << 64) - 1
    return (
        np.array([s >> 64 for s, _ in rows], dtype=np.uint64),
        np.array([s & m for s, _ in rows], dtype=np.uint64),
        np.array([i >> 64 for _, i in rows], dtype=np.uint64),
        np.array([i & m for _, i in rows], dtype=np.uint64),
    )


def set_states(gens: list[np.random.Generator], st: States) -> None:
    """Give ``gens[j]`` the state of row ``j`` of ``st``."""
    cols = [a.tolist() for a in st]
    for g, s_hi, s_lo, i_hi, i_lo in zip(gens, *cols, strict=True):
        g.bit_generator.state = {
            "bit_generator": "PCG64",
            "state": {"state": s_hi << 64 | s_lo, "inc": i_hi << 64 | i_lo},
            "has_uint32": 0,
            "uinteger": 0,
        }


@functools.cache
def available() -> bool:
    """Whether this module's draws are numpy's, checked once against numpy itself."""
    seeds = [0, 1, 2**32 - 1, 2**32, 2**63 - 2, 2**64 - 1, 12345, 987654321987654321]
    try:
        with np.errstate(over="ignore"):
            st = seed_states(seeds)
            got = random(st, 3)
            ints = bounded_int63(st, 3)
            one = _int63_one(st)
        for j, s in enumerate(seeds):
            g = np.random.default_rng(s)
            if g.random(3).tolist() != got[j].tolist():
                return False
            want = [int(g.integers(0, 2**63 - 1)) for _ in range(4)]
            if want != [*ints[j].tolist(), int(one[j])]:
                return False
        for s in seeds:
            g, h = np.random.default_rng(s), np.random.default_rng(s)
            if int63_draws(g.bit_generator, 5) != h.integers(0, 2**63 - 1, 5).tolist():
                return False
        gens = [np.random.default_rng(s) for s in seeds]
        sts = states_of(gens)
        if sts is None:
            return False
        set_states(gens, sts)
        return all(
            g.random() == np.random.default_rng(s).random()
            for g, s in zip(gens, seeds, strict=True)
        )
    except Exception:  # pragma: no cover - a numpy without these APIs
        return False
