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
_S57, _S19, _S63 = np.uint64(57), np.uint64(19), np.uint64(63)
_FIVE, _NINE = np.uint64(5), np.uint64(9)
_ZERO, _ONE, _TWO = np.uint64(0), np.uint64(1), np.uint64(2)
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


@njit(cache=True, inline="always")
def _fold(x, wind, n_sites):
    """Fold a periodic walker that left [0, n_sites) by one site; count the winding."""
    if x == n_sites:
        return _ZERO, wind + 1
    return n_sites - _ONE, wind - 1


@njit(cache=True, inline="always")
def _metropolis_step(x, wind, s0, s1, s2, s3, thresh, periodic, n_sites):
    """One Metropolis step of a walker at site x (unsigned), branch-free on acceptance.

    ``accept = (u53 - t) >> 63`` is 1 iff u53 < t (both below 2**63): arithmetic, so
    the compiler cannot turn the unpredictable decision into a branch. The move is
    +1 or -1 as a uint64 (wrapping); a periodic walker leaving [0, n_sites) is
    folded back (and its winding counted) by a rarely taken, well predicted branch.
    """
    r, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
    d = r & _ONE
    accept = ((r >> _S11) - thresh[_TWO * x + d]) >> _S63
    x += accept * (_TWO * d) - accept
    if periodic and x >= n_sites:
        x, wind = _fold(x, wind, n_sites)
    return x, wind, s0, s1, s2, s3


@njit(cache=True, inline="always")
def _descend(x, wind, s0, s1, s2, s3, energy, periodic, n_sites):
    """Zero-temperature relaxation to rest: step to the strictly lower neighbour until
    none is lower; at a local maximum the direction is one draw's bit 0 (1 = right)."""
    while True:
        v = energy[x]
        has_left = periodic or x > _ZERO
        has_right = periodic or x < n_sites - _ONE
        left = x - _ONE if x > _ZERO else n_sites - _ONE
        right = x + _ONE if x < n_sites - _ONE else _ZERO
        down_left = has_left and energy[left] < v
        down_right = has_right and energy[right] < v
        if not (down_left or down_right):
            return x, wind, s0, s1, s2, s3
        go_right = down_right
        if down_left and down_right:
            r, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
            go_right = (r & _ONE) == _ONE
        if go_right:
            if x == n_sites - _ONE:
                wind += 1
            x = right
        else:
            if x == _ZERO:
                wind -= 1
            x = left


@njit(cache=True, inline="always")
def _record(x, wind, b, j, count, energy, n_sites, inv_scale, mean_acc, m2_acc, positions_out, i):
    """Welford update of block b, sample j with the walker's energy; its unwrapped
    position ``x + wind * n_sites`` when positions are kept."""
    e = energy[x] * inv_scale
    delta = e - mean_acc[b, j]
    mean_acc[b, j] += delta / count
    m2_acc[b, j] += delta * (e - mean_acc[b, j])
    if positions_out.shape[0] > 0:
        positions_out[j, i] = np.int64(x) + wind * np.int64(n_sites)


@njit(cache=True)
def _metropolis_walker(i, b, first, positions, winding, state, thresh, periodic, taps, record, steps_per_tap,
                       quench, energy, inv_scale, mean_acc, m2_acc, positions_out):
    """One walker through every segment (the general path: any walker, quench or not)."""
    n_sites = np.uint64(energy.size)
    x, wind = np.uint64(positions[i]), winding[i]
    s0, s1, s2, s3 = state[i, 0], state[i, 1], state[i, 2], state[i, 3]
    for k in range(taps.size):
        if quench:
            for _ in range(taps[k]):
                for _ in range(steps_per_tap):
                    x, wind, s0, s1, s2, s3 = _metropolis_step(x, wind, s0, s1, s2, s3, thresh, periodic, n_sites)
                x, wind, s0, s1, s2, s3 = _descend(x, wind, s0, s1, s2, s3, energy, periodic, n_sites)
        else:
            for _ in range(taps[k] * steps_per_tap):
                x, wind, s0, s1, s2, s3 = _metropolis_step(x, wind, s0, s1, s2, s3, thresh, periodic, n_sites)
        j = record[k]
        if j >= 0:
            _record(x, wind, b, j, i - first + 1, energy, n_sites, inv_scale, mean_acc, m2_acc, positions_out, i)
    positions[i], winding[i] = np.int64(x), wind
    state[i, 0], state[i, 1], state[i, 2], state[i, 3] = s0, s1, s2, s3


@njit(cache=True, parallel=True)
def metropolis_advance(
    positions, winding, state, thresh, periodic, taps, record, steps_per_tap, quench, energy, inv_scale,
    mean_acc, m2_acc, positions_out,
):
    """Advance every walker through ``taps[k]`` taps of ``steps_per_tap`` Metropolis
    steps for each segment k (each tap followed by a zero-temperature descent when
    ``quench``).

    After segment k, if ``record[k] >= 0`` the walker's energy (times ``inv_scale``,
    a power of two) enters the Welford accumulators ``mean_acc[b, record[k]]`` and
    ``m2_acc[b, record[k]]`` of its block b, in walker order, and its unwrapped
    position is written to ``positions_out[record[k], i]`` when ``positions_out``
    has rows. Nothing is written between recorded segments. Walker 0 of the call
    must start a block (callers chunk walkers in multiples of ``BLOCK``).
    ``winding`` counts each periodic walker's net turns around the ring.

    Without quench, walkers go four at a time: their steps are independent, so
    interleaving them hides the latency of each walker's load-compare-move chain
    (about 2x faster than one at a time). Each walker's stream and decisions are
    unchanged.
    """
    n_walkers = positions.shape[0]
    n_sites = np.uint64(energy.size)
    n_blocks = (n_walkers + BLOCK - 1) // BLOCK
    for b in prange(n_blocks):
        first = b * BLOCK
        stop = min(first + BLOCK, n_walkers)
        i = first
        while not quench and i + 4 <= stop:
            xa, xb, xc, xd = (np.uint64(positions[i]), np.uint64(positions[i + 1]),
                              np.uint64(positions[i + 2]), np.uint64(positions[i + 3]))
            wa, wb, wc, wd = winding[i], winding[i + 1], winding[i + 2], winding[i + 3]
            a0, a1, a2, a3 = state[i, 0], state[i, 1], state[i, 2], state[i, 3]
            b0, b1, b2, b3 = state[i + 1, 0], state[i + 1, 1], state[i + 1, 2], state[i + 1, 3]
            c0, c1, c2, c3 = state[i + 2, 0], state[i + 2, 1], state[i + 2, 2], state[i + 2, 3]
            d0, d1, d2, d3 = state[i + 3, 0], state[i + 3, 1], state[i + 3, 2], state[i + 3, 3]
            for k in range(taps.size):
                for _ in range(taps[k] * steps_per_tap):
                    xa, wa, a0, a1, a2, a3 = _metropolis_step(xa, wa, a0, a1, a2, a3, thresh, periodic, n_sites)
                    xb, wb, b0, b1, b2, b3 = _metropolis_step(xb, wb, b0, b1, b2, b3, thresh, periodic, n_sites)
                    xc, wc, c0, c1, c2, c3 = _metropolis_step(xc, wc, c0, c1, c2, c3, thresh, periodic, n_sites)
                    xd, wd, d0, d1, d2, d3 = _metropolis_step(xd, wd, d0, d1, d2, d3, thresh, periodic, n_sites)
                j = record[k]
                if j >= 0:
                    n = i - first + 1
                    _record(xa, wa, b, j, n, energy, n_sites, inv_scale, mean_acc, m2_acc, positions_out, i)
                    _record(xb, wb, b, j, n + 1, energy, n_sites, inv_scale, mean_acc, m2_acc, positions_out, i + 1)
                    _record(xc, wc, b, j, n + 2, energy, n_sites, inv_scale, mean_acc, m2_acc, positions_out, i + 2)
                    _record(xd, wd, b, j, n + 3, energy, n_sites, inv_scale, mean_acc, m2_acc, positions_out, i + 3)
            positions[i], positions[i + 1] = np.int64(xa), np.int64(xb)
            positions[i + 2], positions[i + 3] = np.int64(xc), np.int64(xd)
            winding[i], winding[i + 1], winding[i + 2], winding[i + 3] = wa, wb, wc, wd
            state[i, 0], state[i, 1], state[i, 2], state[i, 3] = a0, a1, a2, a3
            state[i + 1, 0], state[i + 1, 1], state[i + 1, 2], state[i + 1, 3] = b0, b1, b2, b3
            state[i + 2, 0], state[i + 2, 1], state[i + 2, 2], state[i + 2, 3] = c0, c1, c2, c3
            state[i + 3, 0], state[i + 3, 1], state[i + 3, 2], state[i + 3, 3] = d0, d1, d2, d3
            i += 4
        while i < stop:  # quench, or the last block's remainder: one walker at a time
            _metropolis_walker(i, b, first, positions, winding, state, thresh, periodic, taps, record,
                               steps_per_tap, quench, energy, inv_scale, mean_acc, m2_acc, positions_out)
            i += 1


@njit(cache=True)
def rejection_free_tables(energy, temperature, periodic, log_stay, right_thresh):
    """Per site: ``log_stay = log(1 - a)`` with ``a = (p_left + p_right) / 2`` the
    probability of moving in one step, and ``right_thresh = ceil(p_right / (p_left +
    p_right) * 2**53)``, the chance that a move goes right. Built once per stage."""
    n = energy.size
    for x in prange(n):
        p = np.zeros(2)
        for d in range(2):
            y = x + 2 * d - 1
            if y < 0 or y >= n:
                if not periodic:
                    continue
                y = y % n
            dv = energy[y] - energy[x]
            p[d] = 1.0 if dv <= 0.0 else np.exp(-dv / temperature)
        total = p[0] + p[1]
        log_stay[x] = np.log1p(-0.5 * total)  # -inf when a = 1, 0 when a = 0
        right_thresh[x] = np.uint64(np.ceil(p[1] / total * 2.0**53)) if total > 0.0 else 0


@njit(cache=True, inline="always")
def _rejection_free_run(x, wind, w, s0, s1, s2, s3, steps, log_stay, right_thresh, periodic, n_sites):
    """Run one walker through ``steps`` steps of the chain by holding times (see below)."""
    left = np.float64(steps)  # steps still to run
    while True:
        if w < 0.0:
            ls = log_stay[x]
            if ls == 0.0:  # a = 0: this walker never moves at this temperature
                w = np.inf
            else:
                r, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
                u = 1.0 - (r >> _S11) * _TWO_M53
                w = 1.0 + np.floor(np.log(u) / ls)
        if w > left:
            return x, wind, w - left, s0, s1, s2, s3
        left -= w
        r, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
        if (r >> _S11) < right_thresh[x]:
            x += _ONE
        else:
            x -= _ONE
        if periodic and x >= n_sites:
            x, wind = _fold(x, wind, n_sites)
        w = -1.0


@njit(cache=True, parallel=True)
def rejection_free_advance(
    positions, winding, state, wait, log_stay, right_thresh, periodic, taps, record, steps_per_tap, quench,
    energy, inv_scale, mean_acc, m2_acc, positions_out,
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
    Recording and quench are as in ``metropolis_advance``.
    """
    n_walkers = positions.shape[0]
    n_sites = np.uint64(energy.size)
    n_blocks = (n_walkers + BLOCK - 1) // BLOCK
    for b in prange(n_blocks):
        first = b * BLOCK
        for i in range(first, min(first + BLOCK, n_walkers)):
            x, wind, w = np.uint64(positions[i]), winding[i], wait[i]
            s0, s1, s2, s3 = state[i, 0], state[i, 1], state[i, 2], state[i, 3]
            for k in range(taps.size):
                if quench:
                    for _ in range(taps[k]):
                        x, wind, w, s0, s1, s2, s3 = _rejection_free_run(
                            x, wind, w, s0, s1, s2, s3, steps_per_tap, log_stay, right_thresh, periodic, n_sites)
                        x, wind, s0, s1, s2, s3 = _descend(x, wind, s0, s1, s2, s3, energy, periodic, n_sites)
                        w = -1.0
                else:
                    x, wind, w, s0, s1, s2, s3 = _rejection_free_run(
                        x, wind, w, s0, s1, s2, s3, taps[k] * steps_per_tap, log_stay, right_thresh, periodic,
                        n_sites)
                j = record[k]
                if j >= 0:
                    _record(x, wind, b, j, i - first + 1, energy, n_sites, inv_scale, mean_acc, m2_acc,
                            positions_out, i)
            positions[i], winding[i], wait[i] = np.int64(x), wind, w
            state[i, 0], state[i, 1], state[i, 2], state[i, 3] = s0, s1, s2, s3


# --- The real-space renormalisation (Fisher, Le Doussal, Monthus) -----------------


@njit(cache=True)
def rg_extrema(energy, periodic):
    """Sites of the strict local extrema, in order; they alternate min/max. With
    reflecting walls an end site that is a maximum is left out (the wall is an
    infinite barrier), so the sequence starts and ends with a minimum."""
    n = energy.size
    out = np.empty(n, dtype=np.int64)
    m = 0
    for x in range(n):
        if periodic:
            left, right = energy[(x - 1) % n], energy[(x + 1) % n]
        else:
            left = energy[x - 1] if x > 0 else np.inf
            right = energy[x + 1] if x < n - 1 else np.inf
        v = energy[x]
        if (v < left and v < right) or (v > left and v > right):
            out[m] = x
            m += 1
    return out[:m]


@njit(cache=True, inline="always")
def _heap_push(hf, hk, hn, size, f, k, nx):
    i = size
    hf[i], hk[i], hn[i] = f, k, nx
    while i > 0:
        parent = (i - 1) // 2
        if hf[parent] < hf[i] or (hf[parent] == hf[i] and hk[parent] <= hk[i]):
            break
        hf[parent], hf[i] = hf[i], hf[parent]
        hk[parent], hk[i] = hk[i], hk[parent]
        hn[parent], hn[i] = hn[i], hn[parent]
        i = parent
    return size + 1


@njit(cache=True, inline="always")
def _heap_pop(hf, hk, hn, size):
    f, k, nx = hf[0], hk[0], hn[0]
    size -= 1
    hf[0], hk[0], hn[0] = hf[size], hk[size], hn[size]
    i = 0
    while True:
        left, right, smallest = 2 * i + 1, 2 * i + 2, i
        for c in (left, right):
            if c < size and (hf[c] < hf[smallest] or (hf[c] == hf[smallest] and hk[c] < hk[smallest])):
                smallest = c
        if smallest == i:
            break
        hf[smallest], hf[i] = hf[i], hf[smallest]
        hk[smallest], hk[i] = hk[i], hk[smallest]
        hn[smallest], hn[i] = hn[i], hn[smallest]
        i = smallest
    return f, k, nx, size


@njit(cache=True)
def rg_decimate(energy, ext, periodic):
    """Decimate the extrema ``ext`` (from ``rg_extrema``) in order of increasing barrier.

    Repeatedly the smallest barrier Gamma = |V(e_k+1) - V(e_k)| is removed with both
    its extrema (a min-heap; stale entries are skipped): the removed minimum's
    valley joins the minimum across the removed maximum, and an interior bond's
    neighbours merge into one bond with barrier F1 - F2 + F3 = |V(e_k+2) - V(e_k-1)|.
    Stops at one minimum (reflecting) or one minimum and one maximum (ring).

    Returns, per decimation in order: Gamma, the removed minimum's site, the removed
    maximum's site, the site the minimum joins, and the signed displacement from
    one to the other (across the removed maximum, whichever way round a ring that is).
    """
    n = energy.size
    k_total = ext.size
    prev = np.arange(-1, k_total - 1)
    nxt = np.arange(1, k_total + 1)
    nxt[k_total - 1] = -1
    if periodic:
        prev[0] = k_total - 1
        nxt[k_total - 1] = 0
    alive = np.ones(k_total, dtype=np.bool_)
    cap = 2 * k_total + 2
    hf, hk, hn = np.empty(cap), np.empty(cap, dtype=np.int64), np.empty(cap, dtype=np.int64)
    size = 0
    for k in range(k_total):
        if nxt[k] >= 0 and (periodic or k < k_total - 1):
            size = _heap_push(hf, hk, hn, size, abs(energy[ext[nxt[k]]] - energy[ext[k]]), k, nxt[k])
    gamma = np.empty(k_total)
    removed = np.empty(k_total, dtype=np.int64)
    removed_max = np.empty(k_total, dtype=np.int64)
    into = np.empty(k_total, dtype=np.int64)
    shift = np.empty(k_total, dtype=np.int64)
    count, done = k_total, 0
    stop = 2 if periodic else 1
    while size > 0 and count > stop:
        f, a, b, size = _heap_pop(hf, hk, hn, size)
        if not (alive[a] and alive[b] and nxt[a] == b):
            continue  # stale: one of its extrema is gone or its neighbour changed
        p, q = prev[a], nxt[b]
        if energy[ext[a]] < energy[ext[b]]:  # a is the minimum; it escapes rightwards over b
            low, high, dest, right = a, b, q, True
        else:  # b is the minimum; it escapes leftwards over a
            low, high, dest, right = b, a, p, False
        src, dst = ext[low], ext[dest]
        if periodic:
            d = (dst - src) % n if right else -((src - dst) % n)
        else:
            d = dst - src
        gamma[done], removed[done], removed_max[done], into[done], shift[done] = f, src, ext[high], dst, d
        done += 1
        alive[a] = False
        alive[b] = False
        count -= 2
        if p >= 0:
            nxt[p] = q
        if q >= 0:
            prev[q] = p
        if p >= 0 and q >= 0 and count > stop:
            size = _heap_push(hf, hk, hn, size, abs(energy[ext[q]] - energy[ext[p]]), p, q)
    return gamma[:done], removed[:done], removed_max[:done], into[:done], shift[:done]


@njit(cache=True, inline="always")
def _bond_before(f1, k1, f2, k2):
    """The decimation order of bonds: smaller barrier first, ties by left extremum."""
    return f1 < f2 or (f1 == f2 and k1 < k2)


@njit(cache=True)
def rg_decimate_line(energy, ext):
    """The decimation between reflecting walls in one left-to-right pass (no heap).

    A bond smaller (in ``_bond_before`` order) than both its neighbours is decimated
    by the global-order rule too, with the same two extrema and barrier: merged bonds
    only grow (F1 - F2 + F3 >= max(F1, F3)), so it stays smaller than its neighbours
    until its turn. The stack keeps the surviving extrema, whose bonds decrease from
    the bottom (the left wall is an infinite bond); each new extremum can make the
    bond below the top one a local minimum, and so can each decimation. At the right
    wall the rest is decimated from the top.

    Returns, in this pass's order: barrier, left extremum (the tie key), and the
    indices in ``ext`` of the removed minimum and maximum.
    """
    k_total = ext.size
    stack = np.empty(k_total, dtype=np.int64)
    gamma = np.empty(k_total // 2)
    left_key = np.empty(k_total // 2, dtype=np.int64)
    rmin = np.empty(k_total // 2, dtype=np.int64)
    rmax = np.empty(k_total // 2, dtype=np.int64)
    top, done = 0, 0
    for i in range(k_total + 1):
        if i < k_total:
            stack[top] = i
            top += 1
        while top >= 2:
            u, v = stack[top - 2], stack[top - 1]
            if i < k_total:  # the bond (u, v) must precede its right neighbour ...
                if top < 3:
                    break
                u, v, w = stack[top - 3], stack[top - 2], stack[top - 1]
                f = abs(energy[ext[v]] - energy[ext[u]])
                if not _bond_before(f, u, abs(energy[ext[w]] - energy[ext[v]]), v):
                    break
                if top >= 4:  # ... and its left neighbour
                    t = stack[top - 4]
                    if not _bond_before(f, u, abs(energy[ext[u]] - energy[ext[t]]), t):
                        break
                stack[top - 3] = w
            else:  # the right wall: the top bond is the smallest
                f = abs(energy[ext[v]] - energy[ext[u]])
            gamma[done], left_key[done] = f, u
            rmin[done], rmax[done] = (u, v) if energy[ext[u]] < energy[ext[v]] else (v, u)
            done += 1
            top -= 2
    return gamma[:done], left_key[:done], rmin[:done], rmax[:done]


@njit(cache=True)
def rg_join_line(ext, order, rmin, rmax):
    """Sites of the removed extrema in decimation ``order``, and where each removed
    minimum goes: the bottom, at that moment, of the valley beyond its maximum (the
    root of the original neighbour there among the minima already removed)."""
    parent = np.arange(ext.size)
    removed = np.empty(order.size, dtype=np.int64)
    removed_max = np.empty(order.size, dtype=np.int64)
    into = np.empty(order.size, dtype=np.int64)
    for j in range(order.size):
        m, mx = rmin[order[j]], rmax[order[j]]
        beyond = mx + 1 if m < mx else mx - 1  # the maximum's original neighbour away from m
        root = beyond
        while parent[root] != root:
            root = parent[root]
        node = beyond
        while parent[node] != root and node != root:  # compress the path
            parent[node], node = root, parent[node]
        parent[m] = root
        removed[j], removed_max[j], into[j] = ext[m], ext[mx], ext[root]
    return removed, removed_max, into


@njit(cache=True)
def rg_bottoms(n_sites, gamma, removed, into, shift, basins, sample_gammas, out):
    """Valley bottoms of walkers at every sample scale, as unwrapped positions.

    ``basins`` are the walkers' unwrapped positions at their starting minimum (the
    zero-temperature basin); ``sample_gammas`` increase. Decimations with Gamma below
    a sample's scale are applied as unions (minimum -> the one it joins, with the
    displacement as weight); each walker's bottom is then its root.
    """
    parent = np.arange(n_sites)
    offset = np.zeros(n_sites, dtype=np.int64)
    done = 0
    for j in range(sample_gammas.size):
        while done < gamma.size and gamma[done] < sample_gammas[j]:
            parent[removed[done]] = into[done]
            offset[removed[done]] = shift[done]
            done += 1
        for w in range(basins.size):
            site = basins[w] % n_sites
            # find the root, summing displacements, then compress the path
            root, total = site, 0
            while parent[root] != root:
                total += offset[root]
                root = parent[root]
            node, left = site, total
            while parent[node] != node:
                nxt_node, step = parent[node], offset[node]
                parent[node], offset[node] = root, left
                left -= step
                node = nxt_node
            out[j, w] = basins[w] + total


@njit(cache=True)
def descend_walkers(positions, winding, state, energy, periodic):
    """Move every walker to rest at zero temperature (see ``_descend``)."""
    n_sites = np.uint64(energy.size)
    for i in prange(positions.shape[0]):
        x, wind = np.uint64(positions[i]), winding[i]
        s0, s1, s2, s3 = state[i, 0], state[i, 1], state[i, 2], state[i, 3]
        x, wind, s0, s1, s2, s3 = _descend(x, wind, s0, s1, s2, s3, energy, periodic, n_sites)
        positions[i], winding[i] = np.int64(x), wind
        state[i, 0], state[i, 1], state[i, 2], state[i, 3] = s0, s1, s2, s3


# --- Engine "exact": the site distribution, propagated ------------------------------------
#
# Notation: left[x], right[x] = probability that one step moves a walker at x to x - 1,
# x + 1 (half the Metropolis acceptance; 0 past a reflecting wall); G = I - P, the chain's
# generator. p P^s for s >= 32 comes from the contour integral (see ``montecarlo.exact``)
# p Q^m = (1/2 pi i) \int e^{(m+1) w} p (e^w I - Q)^{-1} dw, Q = P^2, on Weideman's
# optimised Talbot contour; e^w I - Q factors as (z I - P)(z I + P) with z = e^{w/2}, and
# z I - P = (z - 1) I + G keeps the small rates that decide the slow modes.

#: Talbot contour w(theta) = (N / m) (SIGMA + MU theta cot(ALPHA theta) + i NU theta), midpoint
#: rule with N nodes on (-pi, pi) (Weideman 2006, Math. Comp. 75, 1341); the nodes come in
#: conjugate pairs, so N / 2 resolvents are computed.
TALBOT_NODES = 24
_SIGMA, _MU, _ALPHA, _NU = -0.6122, 0.5017, 0.6407, 0.2645


@njit(cache=True)
def move_probabilities(energy, temperature, periodic, left, right):
    """``left[x]``, ``right[x]``: one step's probability of moving from x to x - 1, x + 1."""
    n = energy.size
    for x in range(n):
        for d in range(2):
            y = x + 2 * d - 1
            p = 0.0
            if 0 <= y < n or periodic:
                dv = energy[y % n] - energy[x]
                # dv / T may overflow to inf: exp(-inf) = 0, never NaN (dv > 0, T > 0).
                p = 0.5 if dv <= 0.0 else 0.5 * np.exp(-dv / temperature)
            if d == 0:
                left[x] = p
            else:
                right[x] = p


@njit(cache=True, inline="always")
def _step_once(src, dst, left, right, periodic):
    """``dst = src P``: sums of non-negative terms, so no cancellation."""
    n = src.size
    for y in range(n):
        s = src[y] * ((0.5 - left[y]) + (0.5 - right[y]))
        if y > 0:
            s += src[y - 1] * right[y - 1]
        elif periodic:
            s += src[n - 1] * right[n - 1]
        if y < n - 1:
            s += src[y + 1] * left[y + 1]
        elif periodic:
            s += src[0] * left[0]
        dst[y] = s


@njit(cache=True)
def step_distribution(p, left, right, periodic, steps, out):
    """``out = p P^steps`` by plain steps."""
    src, dst = p.copy(), np.empty(p.size)
    for _ in range(steps):
        _step_once(src, dst, left, right, periodic)
        src, dst = dst, src
    out[:] = src


@njit(cache=True)
def _rest(x, energy, periodic, n):
    """Where the zero-temperature descent from a site that is not a local maximum stops."""
    while True:
        v = energy[x]
        if (periodic or x > 0) and energy[(x - 1) % n] < v:
            x = (x - 1) % n
        elif (periodic or x < n - 1) and energy[(x + 1) % n] < v:
            x = (x + 1) % n
        else:
            return x


@njit(cache=True)
def descent_targets(energy, periodic, via_left, via_right):
    """The quench's end sites: a walker at x ends at ``via_left[x]`` or ``via_right[x]``
    with probability 1/2 each (they differ only at a local maximum)."""
    n = energy.size
    for x in range(n):
        v = energy[x]
        down_left = (periodic or x > 0) and energy[(x - 1) % n] < v
        down_right = (periodic or x < n - 1) and energy[(x + 1) % n] < v
        if down_left and down_right:
            via_left[x] = _rest((x - 1) % n, energy, periodic, n)
            via_right[x] = _rest((x + 1) % n, energy, periodic, n)
        else:
            via_left[x] = via_right[x] = _rest(x, energy, periodic, n)


@njit(cache=True)
def quenched_taps(p, left, right, periodic, steps_per_tap, via_left, via_right, taps, out):
    """``out = p (P^steps_per_tap R)^taps``, R the quench, tap by tap."""
    src, dst = p.copy(), np.empty(p.size)
    for _ in range(taps):
        for _ in range(steps_per_tap):
            _step_once(src, dst, left, right, periodic)
            src, dst = dst, src
        dst[:] = 0.0
        # a basin is a run of sites with one end site: sum the run, then add it once
        end, run = -1, 0.0
        for x in range(p.size):
            if via_left[x] == via_right[x]:  # all but the local maxima
                if via_left[x] != end:
                    if end >= 0:
                        dst[end] += run
                    end, run = via_left[x], 0.0
                run += src[x]
            else:
                dst[via_left[x]] += 0.5 * src[x]
                dst[via_right[x]] += 0.5 * src[x]
        if end >= 0:
            dst[end] += run
        src, dst = dst, src
    out[:] = src


@njit(cache=True)
def _solve_generator(dz, left, right, rhs, x, u, r):
    """Solve ``x (dz I + G) = rhs`` for the chain without the bond (n-1, 0) (Thomas).

    The pivots u[y] are kept as ``g + right[y]`` with ``g = dz + left[y] g' / u[y-1]``:
    sums of terms of one sign for real dz > 0, so the small rates that set the slow
    modes are never lost by subtracting nearly equal numbers.
    """
    n = rhs.size
    g = dz
    u[0] = g + (right[0] if n > 1 else 0.0)
    r[0] = rhs[0]
    for y in range(1, n):
        g = dz + left[y] * g / u[y - 1]
        u[y] = g + (right[y] if y < n - 1 else 0.0)
        r[y] = rhs[y] + right[y - 1] * r[y - 1] / u[y - 1]
    x[n - 1] = r[n - 1] / u[n - 1]
    for y in range(n - 1, 0, -1):
        x[y - 1] = (r[y - 1] + left[y] * x[y]) / u[y - 1]


@njit(cache=True)
def _solve_shifted(c, left, right, rhs, x, u, r):
    """Solve ``x (c I - G) = rhs`` for the chain without the bond (n-1, 0) (Thomas;
    c = 2 + dz, the factor z I + P, whose pivots stay near 1 or more)."""
    n = rhs.size
    for y in range(n):
        d = c - (left[y] if y > 0 else 0.0) - (right[y] if y < n - 1 else 0.0)
        if y == 0:
            u[0] = d
            r[0] = rhs[0]
        else:
            u[y] = d - left[y] * right[y - 1] / u[y - 1]
            r[y] = rhs[y] - right[y - 1] * r[y - 1] / u[y - 1]
    x[n - 1] = r[n - 1] / u[n - 1]
    for y in range(n - 1, 0, -1):
        x[y - 1] = (r[y - 1] - left[y] * x[y]) / u[y - 1]


@njit(cache=True)
def _solve(shifted, c, left, right, periodic, rhs, x, u, r, w, v):
    """``x (c I - G) = rhs`` (shifted) or ``x (c I + G) = rhs``; on a ring the bond
    (n-1, 0) is the rank-one term (left[0] e_0 - right[n-1] e_{n-1}) (e_0 - e_{n-1})^T of
    G, added back by Sherman-Morrison."""
    if shifted:
        _solve_shifted(c, left, right, rhs, x, u, r)
    else:
        _solve_generator(c, left, right, rhs, x, u, r)
    if not periodic:
        return
    n = rhs.size
    v[:] = 0.0
    v[0] = 1.0
    v[n - 1] = -1.0
    if shifted:
        _solve_shifted(c, left, right, v, w, u, r)
    else:
        _solve_generator(c, left, right, v, w, u, r)
    sign = -1.0 if shifted else 1.0
    xu = left[0] * x[0] - right[n - 1] * x[n - 1]
    wu = left[0] * w[0] - right[n - 1] * w[n - 1]
    f = sign * xu / (1.0 + sign * wu)
    for i in range(n):
        x[i] -= f * w[i]


@njit(cache=True, parallel=True)
def contour_distribution(p, left, right, periodic, half_steps, out):
    """``out = p Q^half_steps``, Q = P^2 (half_steps >= 16), by the Talbot contour."""
    n = p.size
    nodes = TALBOT_NODES // 2
    acc = np.zeros((nodes, n))
    h = TALBOT_NODES / half_steps
    for k in prange(nodes):
        theta = (k + 0.5) * (2.0 * np.pi / TALBOT_NODES)
        cot = 1.0 / np.tan(_ALPHA * theta)
        w = h * complex(_SIGMA + _MU * theta * cot, _NU * theta)
        dw = h * complex(_MU * (cot - _ALPHA * theta / np.sin(_ALPHA * theta) ** 2), _NU)
        # dz = e^{w/2} - 1 without cancellation
        hr, hi = 0.5 * w.real, 0.5 * w.imag
        dz = complex(np.expm1(hr) * np.cos(hi) - 2.0 * np.sin(0.5 * hi) ** 2, np.exp(hr) * np.sin(hi))
        rhs = p.astype(np.complex128)
        y = np.empty(n, np.complex128)
        u = np.empty(n, np.complex128)
        r = np.empty(n, np.complex128)
        ws = np.empty(n if periodic else 0, np.complex128)
        vs = np.empty(n if periodic else 0, np.complex128)
        _solve(True, 2.0 + dz, left, right, periodic, rhs, y, u, r, ws, vs)   # p (zI + P)^-1
        _solve(False, dz, left, right, periodic, y, rhs, u, r, ws, vs)        # ... (zI - P)^-1
        weight = np.exp((half_steps + 1) * w) * dw * complex(0.0, -2.0 / TALBOT_NODES)
        for s in range(n):
            acc[k, s] = (weight * rhs[s]).real
    for s in prange(n):
        total = 0.0
        for k in range(nodes):
            total += acc[k, s]
        out[s] = total
