"""Kernels of engine "rg" (numba, private): the real-space renormalisation of Fisher,
Le Doussal and Monthus, and the valley bottoms it gives."""

import numpy as np
from numba import njit

from ._jit import kernel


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


@kernel
def decimate_ring(energy, ext, periodic):
    """Decimate the extrema ``ext`` (from ``rg._extrema``) in order of increasing barrier.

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
    # neighbours in the extrema's order, all alive (loops: see join_line)
    prev, nxt = np.empty(k_total, dtype=np.int64), np.empty(k_total, dtype=np.int64)
    alive = np.empty(k_total, dtype=np.bool_)
    for k in range(k_total):
        prev[k], nxt[k], alive[k] = k - 1, k + 1, True
    nxt[k_total - 1] = -1
    if periodic:
        prev[0] = k_total - 1
        nxt[k_total - 1] = 0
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


@kernel
def decimate_line(energy, ext):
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


@kernel
def join_line(ext, order, rmin, rmax):
    """Sites of the removed extrema in decimation ``order``, and where each removed
    minimum goes: the bottom, at that moment, of the valley beyond its maximum (the
    root of the original neighbour there among the minima already removed)."""
    # loops, not np.arange: numba's arange, zeros and ones each cost their own cold
    # compile (about 0.6 s together); np.empty is compiled anyway
    parent = np.empty(ext.size, dtype=np.int64)
    for k in range(ext.size):
        parent[k] = k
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


@kernel
def bottoms(n_sites, gamma, removed, into, shift, basins, sites, sample_gammas, out):
    """Valley bottoms of walkers at every sample scale, as unwrapped positions.

    ``basins`` are the walkers' unwrapped positions at their starting minimum (the
    zero-temperature basin), ``sites`` the same modulo ``n_sites`` (taken in numpy: an
    integer ``%`` compiles a zero-division check); ``sample_gammas`` increase.
    Decimations with Gamma below a sample's scale are applied as unions (minimum -> the
    one it joins, with the displacement as weight); each walker's bottom is then its root.
    """
    parent = np.empty(n_sites, dtype=np.int64)
    offset = np.empty(n_sites, dtype=np.int64)
    for x in range(n_sites):
        parent[x] = x
        offset[x] = 0
    done = 0
    for j in range(sample_gammas.size):
        while done < gamma.size and gamma[done] < sample_gammas[j]:
            parent[removed[done]] = into[done]
            offset[removed[done]] = shift[done]
            done += 1
        for w in range(basins.size):
            site = sites[w]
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
