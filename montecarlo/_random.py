"""The walkers' random streams (numba, private).

Every walker owns a xoshiro256** generator (4 uint64 words of state) seeded from two
key words and the walker's global index through SplitMix64, so a walker's stream
depends only on (seed, walker index): not on threads, chunks or the other walkers.
One 64-bit draw serves one Monte Carlo step: bit 0 is the direction (1 = right), the
top 53 bits the uniform ``u = (r >> 11) * 2**-53``. A move with probability ``p`` is
taken iff ``(r >> 11) < ceil(p * 2**53)``, which equals ``u < p`` exactly (scaling by
a power of two is exact), so a plain float reference reproduces every decision.

All unsigned arithmetic stays in np.uint64 (a plain Python int would turn the
expression into int64 or float64 in numba).
"""

import numpy as np
from numba import njit

from ._jit import kernel

GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
S11 = np.uint64(11)
_S7, _S17, _S27, _S30, _S31, _S45 = (np.uint64(k) for k in (7, 17, 27, 30, 31, 45))
_S57, _S19 = np.uint64(57), np.uint64(19)
_FIVE, _NINE = np.uint64(5), np.uint64(9)
ONE = np.uint64(1)
#: 2**-53: turns the top 53 bits of a draw into a uniform in [0, 1).
TWO_M53 = 2.0**-53


@njit(cache=True, inline="always")
def _mix64(z):
    z = (z ^ (z >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    return z ^ (z >> _S31)


@kernel
def seed_walkers(key, first_walker, state, n_sites, sites):
    """Fill ``state[i, :4]`` with the xoshiro256** state of walker ``first_walker + i``.
    When ``sites`` has an entry per walker (a uniform start; else it is empty), each
    walker's first draw then picks its start site uniformly: ``floor(u * n_sites)``.
    Serial: O(walkers), far below one step of the run. (One kernel for both: each kernel
    costs its own cold compile.)"""
    for i in range(state.shape[0]):
        z = key[0] ^ _mix64(np.uint64(first_walker + i) + key[1])
        for j in range(4):
            z += GOLDEN
            state[i, j] = _mix64(z)
        if sites.size > 0:
            r, state[i, 0], state[i, 1], state[i, 2], state[i, 3] = next_draw(
                state[i, 0], state[i, 1], state[i, 2], state[i, 3])
            sites[i] = min(np.int64((r >> S11) * TWO_M53 * n_sites), n_sites - 1)


@njit(cache=True, inline="always")
def next_draw(s0, s1, s2, s3):
    """One xoshiro256** draw: returns (result, new state)."""
    x = s1 * _FIVE
    result = ((x << _S7) | (x >> _S57)) * _NINE
    t = s1 << _S17
    s2 ^= s0
    s3 ^= s1
    s1 ^= s2
    s0 ^= s3
    s2 ^= t
    s3 = (s3 << _S45) | (s3 >> _S19)
    return result, s0, s1, s2, s3
