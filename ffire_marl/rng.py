"""Counter-based random streams: one 64-bit splitmix64 state per environment (or run).

A stream is a ``uint64`` array ``state``; entry ``i`` is stream ``i``. Drawing from one
stream never touches the others, so environment b of a batch (or run r of a stack) draws
exactly what it would draw alone, whatever the batch size. The functions are numba
kernels meant to be called from other kernels.
"""

from __future__ import annotations

import numba
import numpy as np

_U64 = np.uint64
_INV_2_53 = 1.0 / 9007199254740992.0


@numba.njit(cache=True, inline="always")
def next_u64(state, i):
    """The next 64-bit output of stream ``i`` (splitmix64), advancing it."""
    z = state[i] + _U64(0x9E3779B97F4A7C15)
    state[i] = z
    z = (z ^ (z >> _U64(30))) * _U64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> _U64(27))) * _U64(0x94D049BB133111EB)
    return z ^ (z >> _U64(31))


@numba.njit(cache=True, inline="always")
def uniform(state, i):
    """A double uniform on [0, 1) with 53 random bits."""
    return np.float64(next_u64(state, i) >> _U64(11)) * _INV_2_53


@numba.njit(cache=True, inline="always")
def randbelow(state, i, n):
    """An integer uniform on [0, n) (53-bit scaling; bias < 2**-40 for small n)."""
    return np.int64(uniform(state, i) * n)


def derive_seed(entropy, bits: int = 64) -> int:
    """A well-mixed ``bits``-bit integer from an int or a sequence of ints.

    The one seed derivation of the project: a stream state, a run's sub-stream seed and
    a torch generator's seed all come from here (``numpy.random.SeedSequence``), so two
    different entropies give unrelated seeds. ``entropy`` ints must be >= 0.
    """
    if not 1 <= bits <= 64:
        raise ValueError(f"bits must be in 1..64, got {bits}")
    word = np.random.SeedSequence(entropy).generate_state(1, dtype=np.uint64)[0]
    return int(word) >> (64 - bits)


def stream_state(seed) -> np.uint64:
    """The 64-bit state that starts the stream of ``seed`` (an int or a sequence of ints)."""
    return np.uint64(derive_seed(seed))
