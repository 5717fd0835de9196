"""Numba kernels of the Monte Carlo engines (private: the public wrappers validate).

Random numbers: every walker owns a xoshiro256** generator (4 uint64 words of
state) seeded from two key words and the walker's global index through
SplitMix64, so a walker's stream depends only on (seed, walker index): not on
threads, chunks or the other walkers. One 64-bit draw serves one Monte Carlo
step: bit 0 is the direction (1 = right), the top 53 bits the acceptance
uniform ``u = (r >> 11) * 2**-53``. A move with acceptance probability ``p`` is
taken iff ``(r >> 11) < ceil(p * 2**53)``, which equals ``u < p`` exactly
(scaling by a power of two is exact), so a plain float reference reproduces
every decision.

All unsigned arithmetic stays in np.uint64 (a plain Python int would turn the
expression into int64 or float64 in numba).
"""

import numpy as np
from numba import njit, prange

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S1, _S7, _S11, _S17, _S27, _S30, _S31, _S45 = (np.uint64(k) for k in (1, 7, 11, 17, 27, 30, 31, 45))
_S57, _S19, _S53 = np.uint64(57), np.uint64(19), np.uint64(53)
_FIVE, _NINE = np.uint64(5), np.uint64(9)
_ONE = np.uint64(1)
_TWO_M53 = 2.0**-53

#: Walkers per accumulation block: statistics are summed within a block in walker
#: order and blocks are merged in block order, so results do not depend on threads.
BLOCK = 256


@njit(cache=True, inline="always")
def _mix64(z):
    z = (z ^ (z >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    return z ^ (z >> _S31)


@njit(cache=True)
def seed_walkers(key, first_walker, state):
    """Fill ``state[i, :4]`` with the xoshiro256** state of walker ``first_walker + i``."""
    for i in prange(state.shape[0]):
        z = key[0] ^ _mix64(np.uint64(first_walker + i) + key[1])
        for j in range(4):
            z += _GOLDEN
            state[i, j] = _mix64(z)


@njit(cache=True, inline="always")
def _next(s0, s1, s2, s3):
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


@njit(cache=True)
def draw_uniform_sites(state, n_sites, sites):
    """Each walker's first draw picks its start site uniformly: floor(u * n_sites)."""
    for i in prange(state.shape[0]):
        r, s0, s1, s2, s3 = _next(state[i, 0], state[i, 1], state[i, 2], state[i, 3])
        site = np.int64((r >> _S11) * _TWO_M53 * n_sites)
        sites[i] = min(site, n_sites - 1)
        state[i, 0], state[i, 1], state[i, 2], state[i, 3] = s0, s1, s2, s3


@njit(cache=True)
def metropolis_thresholds(energy, temperature, periodic, thresh):
    """Acceptance table: ``thresh[2x + d] = ceil(p * 2**53)`` for a move from x to the
    left (d = 0) or right (d = 1) neighbour, ``p = min(1, exp(-dV / T))``; 0 past a
    reflecting wall. Built once per temperature stage."""
    n = energy.size
    scale = 2.0**53
    for x in prange(n):
        for d in range(2):
            y = x + 2 * d - 1
            if y < 0 or y >= n:
                if not periodic:
                    thresh[2 * x + d] = 0
                    continue
                y = y % n
            dv = energy[y] - energy[x]
            if dv <= 0.0:
                thresh[2 * x + d] = np.uint64(2**53)
            else:
                # dv / T may overflow to inf: exp(-inf) = 0, never NaN (dv > 0, T > 0).
                thresh[2 * x + d] = np.uint64(np.ceil(np.exp(-dv / temperature) * scale))


@njit(cache=True, parallel=True)
def metropolis_advance(
    positions, state, thresh, periodic, steps, record, energy, inv_scale, mean_acc, m2_acc, positions_out,
):
    """Advance every walker through ``steps[k]`` Metropolis steps for each segment k.

    After segment k, if ``record[k] >= 0`` the walker's energy (times ``inv_scale``,
    a power of two) enters the Welford accumulators ``mean_acc[b, record[k]]`` and
    ``m2_acc[b, record[k]]`` of its block b, and its site is written to
    ``positions_out[record[k], i]`` when ``positions_out`` has rows. Nothing is
    written between recorded segments. Walker 0 of the call must start a block
    (callers chunk walkers in multiples of ``BLOCK``).
    """
    n_walkers = positions.shape[0]
    n_sites = energy.size
    n_blocks = (n_walkers + BLOCK - 1) // BLOCK
    keep_positions = positions_out.shape[0] > 0
    for b in prange(n_blocks):
        stop = min((b + 1) * BLOCK, n_walkers)
        for i in range(b * BLOCK, stop):
            x = positions[i]
            s0, s1, s2, s3 = state[i, 0], state[i, 1], state[i, 2], state[i, 3]
            count = i - b * BLOCK + 1
            for k in range(steps.size):
                for _ in range(steps[k]):
                    r, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
                    d = np.int64(r & _ONE)
                    if (r >> _S11) < thresh[2 * x + d]:
                        x += 2 * d - 1
                        if periodic:
                            if x < 0:
                                x += n_sites
                            elif x >= n_sites:
                                x -= n_sites
                j = record[k]
                if j >= 0:
                    e = energy[x] * inv_scale
                    delta = e - mean_acc[b, j]
                    mean_acc[b, j] += delta / count
                    m2_acc[b, j] += delta * (e - mean_acc[b, j])
                    if keep_positions:
                        positions_out[j, i] = x
            positions[i] = x
            state[i, 0], state[i, 1], state[i, 2], state[i, 3] = s0, s1, s2, s3
