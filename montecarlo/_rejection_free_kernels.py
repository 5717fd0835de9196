"""Kernels of engine "rejection_free" (numba, private): the same chain sampled by
holding times, without simulating rejected proposals."""

import numpy as np
from numba import njit

from ._chain import acceptances, neighbour
from ._jit import helper, kernel
from ._random import ONE, S11, TWO_M53, next_draw
from ._sampling_kernels import BLOCK, fold, quench_walker, record_sample

_TWO, _THREE, _S63 = np.uint64(2), np.uint64(3), np.uint64(63)


#: The waits read from a site's table row (its last three words: ``_short_wait`` reads c_1, c_2, c_3);
#: a longer one is computed with a ``log``. A row is 4 words, so the kernel finds row x of the
#: flattened table at ``x << 2`` (a shift where a 2-d index multiplies by the row stride).
SHORT_WAITS = 3
#: Half-width (in draw bits k) of the band around each wait boundary where the row
#: defers to the ``log``: the estimate K_j lies within 5 of the boundary (see ``tables``),
#: so a draw the row decides lies at least 11 from it.
MARGIN = 16
_BAND = np.uint64(2 * MARGIN)
_TOP = 2**53
#: ``table[x, 1]`` of a site the walker never leaves (m = 0: no wait is drawn).
STUCK = np.uint64(2**64 - 1)


@njit(cache=True, inline="always")
def _extra_steps(k, ls):
    """``floor(log(u) / ls)`` for the uniform ``u = 1 - k * 2**-53`` of draw bits k: the
    steps a walker waits beyond the first (the holding time's law, see ``advance``)."""
    return np.floor(np.log(1.0 - k * TWO_M53) / ls)


@kernel
def tables(first, stop, energy, temperature, periodic, log_stay, table):
    """Per site x: ``log_stay[x] = log(1 - m)`` with ``m = (a_left + a_right) / 2`` the
    probability of moving in one step (``_chain.acceptances``), and the row
    ``table[x] = (right, c_1, c_2, c_3)``:

    - ``right = ceil(a_right / (a_left + a_right) * 2**53)``, the chance that a move goes
      right;
    - ``c_j = K_j - MARGIN`` (at least 0), with ``K_j = floor(P_j * 2**53)`` and
      ``P_j = 1 - (1 - m)**j`` (the chance of moving within j steps) by the recurrence
      ``P_1 = m``, ``P_(j+1) = m + (1 - m) P_j``: the draw bits k beyond which the wait
      exceeds j steps.

    A draw k below ``c_3`` and outside the bands ``[c_j, c_j + 2 MARGIN)`` (j = 1, 2)
    waits ``1 + (k >= c_1) + (k >= c_2)`` steps, exactly ``1 + _extra_steps(k)``. In units
    of 2**-53, K_j lies within 5 of the draw where ``_extra_steps`` turns j: 1 from the
    truncation, 3 from the recurrence's roundings (at j = 3), 0.74 from ``log_stay``'s
    rounding (2 ulps times ``(1 - m)**j j |log(1 - m)| <= 1/e``). A draw outside the bands
    thus lies at least 11 from it, where the quotient in ``_extra_steps`` differs from j by
    at least 29 parts in 2**53 of j (``u |log u| <= 1/e``), against at most 3 parts from
    the roundings of the ``log`` and the division. Tested against the ``log`` across every
    band edge, and K_j against the boundary found by bisection (``tests/test_stress.py``).
    m = 1 (``ls = -inf``): every draw waits one step (``c_j = 2**53``); m = 0:
    ``c_1 = STUCK``. Built once per stage for the sites x = first .. stop - 1 (sites in
    threads, ``_threads.in_threads``); the recurrence instead of ``-expm1(j * ls)`` halved
    the build (89 to 47 ms for 2^20 sites on one thread)."""
    n = energy.size
    a_left = acceptances(energy, first, neighbour(first, 0, n, periodic), temperature)[0] if first < stop else 0.0
    for x in range(first, stop):
        a_right, a_left_next = acceptances(energy, x, neighbour(x, 1, n, periodic), temperature)
        total = a_left + a_right
        m = 0.5 * total
        ls = np.log1p(-m)  # -inf when m = 1, 0 when m = 0
        log_stay[x] = ls
        table[x, 0] = np.uint64(np.ceil(a_right / total * 2.0**53)) if total > 0.0 else 0
        moved = m  # P_j, from P_1 = m
        for j in range(1, SHORT_WAITS + 1):
            if ls == 0.0:
                table[x, j] = 0  # (c_3 = 0: no draw takes the row)
            elif ls == -np.inf:
                table[x, j] = _TOP
            else:
                table[x, j] = max(np.int64(moved * 2.0**53) - MARGIN, 0)
                moved = m + (1.0 - m) * moved
        if ls == 0.0:
            table[x, 1] = STUCK
        a_left = a_left_next


@njit(cache=True, inline="always")
def _short_wait(k, c1, c2, c3):
    """The holding time (steps, an int64) of draw bits k at a site with row ``(c1, c2, c3)``
    when the row decides it: shorter than ``SHORT_WAITS + 1`` steps and clear of the bands
    (the common case when most proposals are accepted); 0 when it does not, and the ``log``
    must (``_extra_steps``). The unsigned difference ``d_j = k - c_j`` wraps for k < c_j,
    so one comparison tells whether k is in band j, and its bit 63, the sign (k < 2**53
    and c_j <= 2**53), whether the wait is at most j steps: ``1 + (k >= c1) + (k >= c2)``
    without comparing again. Scalars only, as every function the event loop calls: an
    array argument costs two reference-count calls per event (seen in the loop's machine
    code)."""
    d1, d2 = k - c1, k - c2
    if k < c3 and d1 >= _BAND and d2 >= _BAND:
        return np.int64(_THREE - (d1 >> _S63) - (d2 >> _S63))
    return np.int64(0)


@njit(cache=True, inline="always")
def _move(x, wind, s0, s1, s2, s3, right_below, periodic, n_sites):
    """The move ending a wait of a walker at x, to the right iff the draw is below
    ``right_below`` (the row's first word)."""
    r, s0, s1, s2, s3 = next_draw(s0, s1, s2, s3)
    right = ((r >> S11) - right_below) >> _S63  # 1 iff below: branch-free (see metropolis)
    x += _TWO * right - ONE
    if periodic and x >= n_sites:
        x, wind = fold(x, wind, n_sites)
    return x, wind, s0, s1, s2, s3


@helper
def _run(x, wind, w, s0, s1, s2, s3, steps, log_stay, rows, periodic, n_sites):
    """Run one walker through ``steps`` steps of the chain by holding times (see
    ``advance``) from the wait ``w`` it carries (negative: none); return its site, winding,
    the wait it then carries and its stream. ``rows`` is the table flattened (row x at
    ``x << 2``).

    The steps still to run, and every wait that ends within them, are int64: with
    ``_short_wait``'s sign bits an event takes 51 instructions instead of 63 (reflecting;
    no conversion to float, no constants loaded), and the loop ran 1.10x as fast as with
    float waits (the kernel alone on ``benchmarks/throughput.py``'s scene, 60 alternating
    rounds). A wait
    that outlasts the run is returned as the float ``w - left``, exactly as when all were
    floats: both are integers below 2**53 (or w is beyond, inf at a site the walker never
    leaves, and the one rounding of the difference is the same)."""
    left = np.int64(steps)
    ring = periodic is not None
    carried = w >= 0.0
    if carried:
        if w > left:
            return x, wind, w - left, s0, s1, s2, s3
        wait = np.int64(w)
    while True:
        r = x << _TWO
        if not carried:  # draw the wait at x (one move below: 0.15 s less cold compile)
            c1 = rows[r + ONE]
            if c1 == STUCK:  # m = 0: no wait is drawn
                return x, wind, np.inf, s0, s1, s2, s3
            draw, s0, s1, s2, s3 = next_draw(s0, s1, s2, s3)
            k = draw >> S11
            wait = _short_wait(k, c1, rows[r + _TWO], rows[r + _THREE])
            if wait == 0:
                long_wait = 1.0 + _extra_steps(k, log_stay[x])
                if long_wait > left:
                    return x, wind, long_wait - left, s0, s1, s2, s3
                wait = np.int64(long_wait)
            elif wait > left:
                return x, wind, np.float64(wait - left), s0, s1, s2, s3
        carried = False
        left -= wait
        x, wind, s0, s1, s2, s3 = _move(x, wind, s0, s1, s2, s3, rows[r], ring, n_sites)


@kernel
def advance(
    first_block, stop_block, positions, winding, state, wait, log_stay, table, periodic, taps, record,
    steps_per_tap, quench, energy, scale, mean_acc, m2_acc, positions_out,
):
    """Advance the walkers of blocks ``first_block`` to ``stop_block - 1`` through ``taps[k]``
    taps per segment without simulating rejected proposals.

    ``wait[i]`` is the number of steps until walker i next moves (1 = at the next
    step), drawn as ``1 + floor(log(U) / log_stay[x])`` with ``U = 1 - u`` in (0, 1]:
    geometric with success probability a(x), exactly the law of the Metropolis
    chain's holding time; waits of up to ``SHORT_WAITS`` steps are read from the site's
    table row instead (``tables``: the same value, without the ``log`` that costs about
    five times a draw). A pending wait is carried across segments, so splitting a
    stage never changes the result; a negative wait means "draw a new one" (set at a
    stage boundary and after a quench, where the memoryless law makes a redraw
    exact). The move then goes right iff ``u' < p_right / (p_left + p_right)``.
    Recording, quench and ``periodic`` (each True or None) are as in
    ``_metropolis_kernels.advance``; ``table`` is flattened (see ``SHORT_WAITS``).

    Walkers go one at a time: interleaving two (both taking events until either ends its
    segment) measured the same speed as this loop (``benchmarks/throughput.py`` scene, side
    by side: 1.43x and 1.40x the kernel before the shift and the pruning). With no array
    argument in the loop, an event costs its 51 instructions (two draws, the row's tests;
    1.9e8 events/s on one thread of the 2-core machine), not a chain of latencies that
    interleaving would overlap. One function over the blocks, with ``_run`` its only
    helper: a per-block helper, which numba optimises once more inside its caller, cost
    0.5 s more cold compile at the same speed.
    """
    n_sites = np.uint64(energy.size)
    for b in range(first_block, stop_block):
        first = b * BLOCK
        for i in range(first, min(first + BLOCK, positions.shape[0])):
            x, wind, w = np.uint64(positions[i]), winding[i], wait[i]
            s0, s1, s2, s3 = state[i, 0], state[i, 1], state[i, 2], state[i, 3]
            for k in range(taps.size):
                runs, steps = (taps[k], steps_per_tap) if quench is not None else (1, taps[k] * steps_per_tap)
                for _ in range(runs):
                    x, wind, w, s0, s1, s2, s3 = _run(x, wind, w, s0, s1, s2, s3, steps, log_stay, table, periodic,
                                                      n_sites)
                    if quench is not None:
                        x, wind, s0, s1, s2, s3 = quench_walker(x, wind, s0, s1, s2, s3, energy, periodic is not None)
                        w = -1.0
                j = record[k]
                if j >= 0:
                    record_sample(x, wind, b, j, i - first + 1, energy, n_sites, scale, mean_acc, m2_acc,
                                  positions_out, i)
            positions[i], winding[i], wait[i] = np.int64(x), wind, w
            state[i, 0], state[i, 1], state[i, 2], state[i, 3] = s0, s1, s2, s3
