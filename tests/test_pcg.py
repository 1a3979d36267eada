"""eha_gym.core.pcg against numpy's own SeedSequence, PCG64 and Generator draws."""

from __future__ import annotations

import numpy as np
import pytest

from eha_gym.core import pcg

_M64 = (1 << 64) - 1
_M128 = (1 << 128) - 1
_MUL = 0x2360ED051FC65DA44385DF649FCCF645  # PCG64's multiplier (pcg64.h)


def _seeds() -> list[int]:
    rng = np.random.default_rng(2024)
    edge = [0, 1, 2, 2**31, 2**32 - 1, 2**32, 2**32 + 1, 2**63 - 2, 2**63, 2**64 - 1]
    return (
        edge
        + rng.integers(0, 2**63 - 1, 3000).tolist()
        + rng.integers(0, 2**32, 500).tolist()
    )


def test_available_on_this_numpy() -> None:
    assert pcg.available(), "pcg's draws differ from numpy's on this numpy"


def test_default_rng_draws_equal_numpy_for_many_seeds() -> None:
    seeds = _seeds()
    st = pcg.seed_states(seeds)
    x = pcg.random(st, 3)
    ints = pcg.bounded_int63(st, 2)
    for j, s in enumerate(seeds):
        g = np.random.default_rng(s)
        want = g.random(3).tolist()
        assert x[j].tolist() == want, f"seed {s}: random(3) {x[j].tolist()} != {want}"
        want_i = [int(g.integers(0, 2**63 - 1)) for _ in range(2)]
        assert ints[j].tolist() == want_i, f"seed {s}: integers {ints[j]} != {want_i}"


def test_states_round_trip_through_generators() -> None:
    gens = [np.random.default_rng(s) for s in (3, 4, 5)]
    for g in gens:
        g.integers(0, 2**63 - 1, size=7)
    st = pcg.states_of(gens)
    assert st is not None
    want = [g.integers(0, 2**63 - 1, size=3).tolist() for g in gens]
    got = pcg.bounded_int63(st, 3)
    assert got.tolist() == want
    fresh = [np.random.default_rng(0) for _ in gens]
    pcg.set_states(fresh, st)
    for f, g in zip(fresh, gens, strict=True):
        assert f.bit_generator.state == g.bit_generator.state


def test_a_32_bit_buffer_or_another_bit_generator_is_refused() -> None:
    g = np.random.default_rng(1)
    g.integers(0, 10, dtype=np.uint32)  # leaves a buffered 32-bit half
    assert pcg.states_of([g]) is None
    assert pcg.states_of([np.random.Generator(np.random.MT19937(1))]) is None


def _state_before_output(x: int, inc: int) -> int:
    """A PCG64 state whose next 64-bit output is ``x`` (the stepped state hi = lo)."""
    # XSL-RR: rotr(hi ^ lo, hi >> 58). With hi >> 58 == 0, hi ^ lo must be x.
    hi = 5  # rotation 0
    stepped = (hi << 64) | (hi ^ x)
    return ((stepped - inc) * pow(_MUL, -1, 1 << 128)) & _M128


@pytest.mark.parametrize("n", [1, 3])
def test_lemire_rejection_redraws_as_numpy(n: int) -> None:
    # integers(0, 2**63 - 1) rejects a 64-bit output x when x * (2**63 - 1) mod 2**64
    # < 2: x = 0 is one. Put generators one step before such an output.
    inc = (12345 << 1) | 1
    gens = []
    for first in range(3):
        g = np.random.default_rng(0)
        st = _state_before_output(0, inc) if first != 1 else 99
        g.bit_generator.state = {
            "bit_generator": "PCG64",
            "state": {"state": st, "inc": inc},
            "has_uint32": 0,
            "uinteger": 0,
        }
        gens.append(g)
    arrays = pcg.states_of(gens)
    assert arrays is not None
    got = pcg.bounded_int63(arrays, n)
    for j, g in enumerate(gens):
        want = [int(g.integers(0, 2**63 - 1)) for _ in range(n)]
        assert got[j].tolist() == want, f"row {j}: {got[j].tolist()} != {want}"
        s = g.bit_generator.state["state"]["state"]
        assert (int(arrays[0][j]) << 64 | int(arrays[1][j])) == s, f"row {j}'s state"
