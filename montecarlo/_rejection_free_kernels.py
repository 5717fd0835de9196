"""Kernels of engine "rejection_free" (numba, private): the same chain sampled by
holding times, without simulating rejected proposals."""

import numpy as np
from numba import njit, prange

from ._chain import acceptance, neighbour
from ._random import ONE, S11, TWO_M53, next_draw
from ._sampling_kernels import BLOCK, fold, quench_walker, record_sample


@njit(cache=True)
def tables(energy, temperature, periodic, log_stay, right_thresh):
    """Per site: ``log_stay = log(1 - m)`` with ``m = (a_left + a_right) / 2`` the
    probability of moving in one step (``_chain.acceptance``), and ``right_thresh =
    ceil(a_right / (a_left + a_right) * 2**53)``, the chance that a move goes right.
    Built once per stage; serial: O(n_sites)."""
    n = energy.size
    for x in range(n):
        a_left = acceptance(energy, x, neighbour(x, 0, n, periodic), temperature)
        a_right = acceptance(energy, x, neighbour(x, 1, n, periodic), temperature)
        total = a_left + a_right
        log_stay[x] = np.log1p(-0.5 * total)  # -inf when m = 1, 0 when m = 0
        right_thresh[x] = np.uint64(np.ceil(a_right / total * 2.0**53)) if total > 0.0 else 0


@njit(cache=True)
def _run(x, wind, w, s0, s1, s2, s3, steps, log_stay, right_thresh, periodic, n_sites):
    """Run one walker through ``steps`` steps of the chain by holding times (see below)."""
    left = np.float64(steps)  # steps still to run
    while True:
        if w < 0.0:
            ls = log_stay[x]
            if ls == 0.0:  # a = 0: this walker never moves at this temperature
                w = np.inf
            else:
                r, s0, s1, s2, s3 = next_draw(s0, s1, s2, s3)
                u = 1.0 - (r >> S11) * TWO_M53
                w = 1.0 + np.floor(np.log(u) / ls)
        if w > left:
            return x, wind, w - left, s0, s1, s2, s3
        left -= w
        r, s0, s1, s2, s3 = next_draw(s0, s1, s2, s3)
        if (r >> S11) < right_thresh[x]:
            x += ONE
        else:
            x -= ONE
        if periodic and x >= n_sites:
            x, wind = fold(x, wind, n_sites)
        w = -1.0


@njit(cache=True)
def _block(b, positions, winding, state, wait, log_stay, right_thresh, periodic, taps, record, steps_per_tap,
           quench, energy, scale, mean_acc, m2_acc, positions_out):
    """The walkers of block b, one after the other."""
    n_sites = np.uint64(energy.size)
    first = b * BLOCK
    for i in range(first, min(first + BLOCK, positions.shape[0])):
        x, wind, w = np.uint64(positions[i]), winding[i], wait[i]
        s0, s1, s2, s3 = state[i, 0], state[i, 1], state[i, 2], state[i, 3]
        for k in range(taps.size):
            if quench:
                for _ in range(taps[k]):
                    x, wind, w, s0, s1, s2, s3 = _run(
                        x, wind, w, s0, s1, s2, s3, steps_per_tap, log_stay, right_thresh, periodic, n_sites)
                    x, wind, s0, s1, s2, s3 = quench_walker(x, wind, s0, s1, s2, s3, energy, periodic)
                    w = -1.0
            else:
                x, wind, w, s0, s1, s2, s3 = _run(
                    x, wind, w, s0, s1, s2, s3, taps[k] * steps_per_tap, log_stay, right_thresh, periodic, n_sites)
            j = record[k]
            if j >= 0:
                record_sample(x, wind, b, j, i - first + 1, energy, n_sites, scale, mean_acc, m2_acc,
                              positions_out, i)
        positions[i], winding[i], wait[i] = np.int64(x), wind, w
        state[i, 0], state[i, 1], state[i, 2], state[i, 3] = s0, s1, s2, s3


@njit(cache=True, parallel=True)
def advance(
    positions, winding, state, wait, log_stay, right_thresh, periodic, taps, record, steps_per_tap, quench,
    energy, scale, mean_acc, m2_acc, positions_out,
):
    """Advance every walker through ``taps[k]`` taps per segment without simulating
    rejected proposals.

    ``wait[i]`` is the number of steps until walker i next moves (1 = at the next
    step), drawn as ``1 + floor(log(U) / log_stay[x])`` with ``U = 1 - u`` in (0, 1]:
    geometric with success probability a(x), exactly the law of the Metropolis
    chain's holding time. A pending wait is carried across segments, so splitting a
    stage never changes the result; a negative wait means "draw a new one" (set at a
    stage boundary and after a quench, where the memoryless law makes a redraw
    exact). The move then goes right iff ``u' < p_right / (p_left + p_right)``.
    Recording and quench are as in ``_metropolis_kernels.advance``.

    Walkers go one at a time: interleaving four (each taking its next event in turn)
    measured 0.6x of this (``benchmarks/throughput.py``; the out-of-line ``log`` call
    and the per-walker branches leave nothing to overlap). The parallel loop only
    calls ``_block`` (a small parallel region compiles fast).
    """
    n_blocks = (positions.shape[0] + BLOCK - 1) // BLOCK
    for b in prange(n_blocks):
        # b as int64: the prange index is unsigned, and _block would compile twice
        _block(np.int64(b), positions, winding, state, wait, log_stay, right_thresh, periodic, taps, record,
               steps_per_tap, quench, energy, scale, mean_acc, m2_acc, positions_out)
