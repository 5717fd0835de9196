"""Kernels of engine "metropolis" (numba, private): the chain sampled step by step."""

import numpy as np

from ._chain import acceptances, neighbour
from ._jit import helper, kernel
from ._random import S11, next_draw
from ._sampling_kernels import BLOCK, fold, quench_walker, record_sample

_ONE, _TWO, _S63 = np.uint64(1), np.uint64(2), np.uint64(63)


@kernel
def thresholds(first, stop, energy, temperature, periodic, thresh):
    """Acceptance table for the sites x = first .. stop - 1: ``thresh[2x + d] = ceil(a * 2**53)``
    for a move from x to the left (d = 0) or right (d = 1) neighbour with acceptance a
    (``_chain.acceptances``, 0 past a reflecting wall). Built once per temperature stage,
    sites in threads (``_threads.in_threads``): about 2 % of a stage of 2e4 steps."""
    n = energy.size
    a_left = acceptances(energy, first, neighbour(first, 0, n, periodic), temperature)[0] if first < stop else 0.0
    for x in range(first, stop):
        a_right, a_left_next = acceptances(energy, x, neighbour(x, 1, n, periodic), temperature)
        thresh[2 * x] = np.uint64(np.ceil(a_left * 2.0**53))
        thresh[2 * x + 1] = np.uint64(np.ceil(a_right * 2.0**53))
        a_left = a_left_next


@helper
def _step(x, wind, s0, s1, s2, s3, thresh, periodic, n_sites):
    """One Metropolis step of a walker at site x (unsigned), branch-free on acceptance.

    ``accept = (u53 - t) >> 63`` is 1 iff u53 < t (both below 2**63): arithmetic, so
    the compiler cannot turn the unpredictable decision into a branch. The move is
    +1 or -1 as a uint64 (wrapping); a periodic walker leaving [0, n_sites) is
    folded back (and its winding counted) by a rarely taken, well predicted branch.
    """
    r, s0, s1, s2, s3 = next_draw(s0, s1, s2, s3)
    d = r & _ONE
    accept = ((r >> S11) - thresh[_TWO * x + d]) >> _S63
    x += accept * (_TWO * d) - accept
    if periodic and x >= n_sites:
        x, wind = fold(x, wind, n_sites)
    return x, wind, s0, s1, s2, s3


#: Walkers advanced together in one inner iteration (``_block``): 4 and 8 measured equal
#: within noise (``benchmarks/throughput.py``, the interleaved probes); 4 compiles smaller.
WIDTH = 4


@helper
def _block(b, positions, winding, state, thresh, periodic, taps, record, steps_per_tap, quench, energy, scale,
           mean_acc, m2_acc, positions_out):
    """The walkers of block b, ``WIDTH`` (4) at a time through every segment, interleaved
    (see ``advance``). The last group of the last block may be short: with count < 4 its
    spare lanes run a copy of walker i + count - 1 and write nothing. (One function: a
    per-group function called from here would be optimised and compiled to machine code
    once more, inside this one.)"""
    n_sites = np.uint64(energy.size)
    ring = periodic is not None
    first = b * BLOCK
    stop = min(first + BLOCK, positions.shape[0])
    for i in range(first, stop, WIDTH):
        count = min(WIDTH, stop - i)
        ib, ic, id_ = i + min(1, count - 1), i + min(2, count - 1), i + min(3, count - 1)
        xa, wa = np.uint64(positions[i]), winding[i]
        xb, wb = np.uint64(positions[ib]), winding[ib]
        xc, wc = np.uint64(positions[ic]), winding[ic]
        xd, wd = np.uint64(positions[id_]), winding[id_]
        a0, a1, a2, a3 = state[i, 0], state[i, 1], state[i, 2], state[i, 3]
        b0, b1, b2, b3 = state[ib, 0], state[ib, 1], state[ib, 2], state[ib, 3]
        c0, c1, c2, c3 = state[ic, 0], state[ic, 1], state[ic, 2], state[ic, 3]
        d0, d1, d2, d3 = state[id_, 0], state[id_, 1], state[id_, 2], state[id_, 3]
        for k in range(taps.size):
            runs, steps = (taps[k], steps_per_tap) if quench is not None else (1, taps[k] * steps_per_tap)
            for _ in range(runs):
                if periodic is not None:
                    for _ in range(steps):
                        xa, wa, a0, a1, a2, a3 = _step(xa, wa, a0, a1, a2, a3, thresh, True, n_sites)
                        xb, wb, b0, b1, b2, b3 = _step(xb, wb, b0, b1, b2, b3, thresh, True, n_sites)
                        xc, wc, c0, c1, c2, c3 = _step(xc, wc, c0, c1, c2, c3, thresh, True, n_sites)
                        xd, wd, d0, d1, d2, d3 = _step(xd, wd, d0, d1, d2, d3, thresh, True, n_sites)
                else:
                    for _ in range(steps):
                        xa, wa, a0, a1, a2, a3 = _step(xa, wa, a0, a1, a2, a3, thresh, False, n_sites)
                        xb, wb, b0, b1, b2, b3 = _step(xb, wb, b0, b1, b2, b3, thresh, False, n_sites)
                        xc, wc, c0, c1, c2, c3 = _step(xc, wc, c0, c1, c2, c3, thresh, False, n_sites)
                        xd, wd, d0, d1, d2, d3 = _step(xd, wd, d0, d1, d2, d3, thresh, False, n_sites)
                if quench is not None:
                    xa, wa, a0, a1, a2, a3 = quench_walker(xa, wa, a0, a1, a2, a3, energy, ring)
                    xb, wb, b0, b1, b2, b3 = quench_walker(xb, wb, b0, b1, b2, b3, energy, ring)
                    xc, wc, c0, c1, c2, c3 = quench_walker(xc, wc, c0, c1, c2, c3, energy, ring)
                    xd, wd, d0, d1, d2, d3 = quench_walker(xd, wd, d0, d1, d2, d3, energy, ring)
            j = record[k]
            if j >= 0:
                n = i - first + 1
                record_sample(xa, wa, b, j, n, energy, n_sites, scale, mean_acc, m2_acc, positions_out, i)
                if count > 1:
                    record_sample(xb, wb, b, j, n + 1, energy, n_sites, scale, mean_acc, m2_acc, positions_out,
                                  i + 1)
                if count > 2:
                    record_sample(xc, wc, b, j, n + 2, energy, n_sites, scale, mean_acc, m2_acc, positions_out,
                                  i + 2)
                if count > 3:
                    record_sample(xd, wd, b, j, n + 3, energy, n_sites, scale, mean_acc, m2_acc, positions_out,
                                  i + 3)
        positions[i], winding[i] = np.int64(xa), wa
        state[i, 0], state[i, 1], state[i, 2], state[i, 3] = a0, a1, a2, a3
        if count > 1:
            positions[i + 1], winding[i + 1] = np.int64(xb), wb
            state[i + 1, 0], state[i + 1, 1], state[i + 1, 2], state[i + 1, 3] = b0, b1, b2, b3
        if count > 2:
            positions[i + 2], winding[i + 2] = np.int64(xc), wc
            state[i + 2, 0], state[i + 2, 1], state[i + 2, 2], state[i + 2, 3] = c0, c1, c2, c3
        if count > 3:
            positions[i + 3], winding[i + 3] = np.int64(xd), wd
            state[i + 3, 0], state[i + 3, 1], state[i + 3, 2], state[i + 3, 3] = d0, d1, d2, d3


@kernel
def advance(
    first_block, stop_block, positions, winding, state, thresh, periodic, taps, record, steps_per_tap, quench,
    energy, scale, mean_acc, m2_acc, positions_out,
):
    """Advance the walkers of blocks ``first_block`` to ``stop_block - 1`` (``BLOCK``
    walkers each; ``_sampling.in_blocks`` gives the threads ranges of them) through ``taps[k]``
    taps of ``steps_per_tap`` Metropolis steps for each segment k (each tap followed by a
    zero-temperature descent when ``quench`` is True; it is True or None, not False: numba
    prunes the branches on a None argument, so a run without quench compiles no quench
    code).

    After segment k, if ``record[k] >= 0`` the walker's energy (divided by ``scale``,
    a power of two) enters the Welford accumulators ``mean_acc[b, record[k]]`` and
    ``m2_acc[b, record[k]]`` of its block b, in walker order, and its unwrapped
    position is written to ``positions_out[record[k], i]`` when ``positions_out``
    has rows. Nothing is written between recorded segments.
    ``winding`` counts each periodic walker's net turns around the ring.

    Walkers go ``WIDTH`` (4) at a time, with or without quench: their steps are
    independent, so interleaving them hides the latency of each walker's
    load-compare-move chain; with quench each tap's steps are interleaved and the four
    descents follow one after the other. The step loop is compiled once for a ring and
    once for walls (``periodic`` a constant in each), which lets the reflecting loop
    drop the fold's test; ``periodic`` is True or None (as ``quench``), so a run compiles
    only the loop of its boundary. Each walker's stream and decisions are
    unchanged. ``_block`` stays a function of its own: written into this loop over
    blocks it compiled 0.2 s faster but ran about 10 % slower on one thread (side by
    side, the benchmark's scene).
    """
    for b in range(first_block, stop_block):
        _block(b, positions, winding, state, thresh, periodic, taps, record, steps_per_tap, quench, energy,
               scale, mean_acc, m2_acc, positions_out)
