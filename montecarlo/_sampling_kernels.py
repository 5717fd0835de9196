"""Kernel pieces both sampling engines share (numba, private): accumulation blocks,
recording a sample, the ring's fold and the quench of walkers.

``quench_walker`` and ``record_sample`` are plain njit functions, not numba-inlined:
LLVM still inlines them into the kernels (measured: same speed), and numba does not
type and lower a copy of each at every call site (the interleaved kernels call them
four times each): about a third of the Metropolis engine's compile time."""

import numpy as np
from numba import njit

from ._chain import descend
from ._jit import helper, kernel

#: Walkers per accumulation block: statistics are summed within a block in walker
#: order and blocks are merged in block order, so results do not depend on threads.
BLOCK = 256


@njit(cache=True, inline="always")
def fold(x, wind, n_sites):
    """Fold a periodic walker (unsigned site) that left [0, n_sites) by one site back
    onto the ring; count the winding. As a signed number x is n_sites or -1, so the
    floor division gives the turn (1 or -1) and the remainder the site (0 or n_sites - 1).
    The division is there for the compiler: it does not execute a division that the
    branch may skip, so the rare fold stays a branch, where two cases of plain arithmetic
    became conditional moves on every move. On a ring the kernels ran 1.40x (metropolis)
    and 1.19x (rejection_free) as fast, walls 1.00x (each kernel against a copy with the
    two cases, 30 alternating rounds, 2048 walkers x 1e4 steps, 2^20 sites, T = 1)."""
    xi, n = np.int64(x), np.int64(n_sites)
    return np.uint64(xi % n), wind + xi // n


@helper
def quench_walker(x, wind, s0, s1, s2, s3, energy, periodic):
    """``_chain.descend`` for a walker held as an unsigned site (the samplers' form)."""
    xi, wind, s0, s1, s2, s3 = descend(np.int64(x), wind, s0, s1, s2, s3, energy, periodic)
    return np.uint64(xi), wind, s0, s1, s2, s3


@helper
def record_sample(x, wind, b, j, count, energy, n_sites, scale, mean_acc, m2_acc, positions_out, i):
    """Welford update of block b, sample j with the walker's energy; its unwrapped
    position ``x + wind * n_sites`` when positions are kept."""
    e = energy[x] / scale  # exact: a power of two (its inverse may not exist: subnormal scales)
    delta = e - mean_acc[b, j]
    mean_acc[b, j] += delta / count
    m2_acc[b, j] += delta * (e - mean_acc[b, j])
    if positions_out.shape[0] > 0:
        positions_out[j, i] = np.int64(x) + wind * np.int64(n_sites)


@kernel
def descend_walkers(positions, winding, state, energy, periodic):
    """Move every walker to rest at zero temperature (``_chain.descend``); serial, it
    costs a few steps per walker."""
    for i in range(positions.shape[0]):
        s0, s1, s2, s3 = state[i, 0], state[i, 1], state[i, 2], state[i, 3]
        positions[i], winding[i], s0, s1, s2, s3 = descend(positions[i], winding[i], s0, s1, s2, s3, energy, periodic)
        state[i, 0], state[i, 1], state[i, 2], state[i, 3] = s0, s1, s2, s3
