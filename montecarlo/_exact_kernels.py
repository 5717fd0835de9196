r"""Kernels of engine "exact" (numba, private): the site distribution, propagated.

Notation: left[x], right[x] = probability that one step moves a walker at x to x - 1,
x + 1 (half the Metropolis acceptance; 0 past a reflecting wall); G = I - P, the chain's
generator. p P^s for s >= 32 comes from the contour integral (see ``montecarlo.exact``)
p Q^m = (1/2 pi i) \int e^{(m+1) w} p (e^w I - Q)^{-1} dw, Q = P^2, on Weideman's
optimised Talbot contour; e^w I - Q factors as (z I - P)(z I + P) with z = e^{w/2}, and
z I - P = (z - 1) I + G keeps the small rates that decide the slow modes. With a quench
the rest chain (one tap as a Markov matrix over the rest sites) gets its rows and its
estimate's reach here; its powers are sparse products in ``montecarlo.exact``.
"""

import numpy as np
from numba import njit

from ._chain import acceptances, downhill, neighbour, rest_site
from ._jit import helper, kernel


#: Talbot contour w(theta) = (N / m) (SIGMA + MU theta cot(ALPHA theta) + i NU theta), midpoint
#: rule with N nodes on (-pi, pi) (Weideman 2006, Math. Comp. 75, 1341); the nodes come in
#: conjugate pairs, so N / 2 resolvents are computed.
TALBOT_NODES = 24
_SIGMA, _MU, _ALPHA, _NU = -0.6122, 0.5017, 0.6407, 0.2645


@kernel
def move_probabilities(energy, temperature, periodic, left, right):
    """``left[x]``, ``right[x]``: one step's probability of moving from x to x - 1, x + 1
    (half the acceptance: each direction is proposed with probability 1/2)."""
    n = energy.size
    a_left = acceptances(energy, 0, neighbour(0, 0, n, periodic), temperature)[0]
    for x in range(n):
        a_right, a_left_next = acceptances(energy, x, neighbour(x, 1, n, periodic), temperature)
        left[x] = 0.5 * a_left
        right[x] = 0.5 * a_right
        a_left = a_left_next


@njit(cache=True, inline="always")
def _step_once(src, dst, left, right, periodic):
    """``dst = src P``: sums of non-negative terms, so no cancellation. The neighbour
    rule decides only at the two ends (inside, the neighbours of y are y - 1 and y + 1)."""
    n = src.size
    for y in range(n):
        s = src[y] * ((0.5 - left[y]) + (0.5 - right[y]))
        y_left = y - 1 if y > 0 else neighbour(y, 0, n, periodic)
        if y_left >= 0:
            s += src[y_left] * right[y_left]
        y_right = y + 1 if y < n - 1 else neighbour(y, 1, n, periodic)
        if y_right >= 0:
            s += src[y_right] * left[y_right]
        dst[y] = s


@kernel
def step_distribution(p, left, right, periodic, steps, out):
    """``out = p P^steps`` by plain steps."""
    src, dst = p.copy(), np.empty(p.size)
    for _ in range(steps):
        _step_once(src, dst, left, right, periodic)
        src, dst = dst, src
    for x in range(out.size):  # a loop, not out[:] = src: no shape-error path to compile
        out[x] = src[x]


@kernel
def descent_targets(energy, periodic, via_left, via_right):
    """The quench's end sites: a walker at x ends at ``via_left[x]`` or ``via_right[x]``
    with probability 1/2 each (they differ only at a local maximum)."""
    n = energy.size
    for x in range(n):
        left, right, down_left, down_right = downhill(energy, x, n, periodic)
        both = down_left and down_right
        # one call site of rest_site (not three): less code to compile
        for k in range(2 if both else 1):
            end = rest_site((right if k else left) if both else x, energy, periodic)
            if k == 0:
                via_left[x] = via_right[x] = end
            else:
                via_right[x] = end


@kernel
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
    for x in range(out.size):  # a loop, not out[:] = src: no shape-error path to compile
        out[x] = src[x]


@helper
def _cdiv(a, b):
    """``a / b`` for complex ``b != 0``: the bits of numba's complex division (CPython's
    algorithm), without its raise for a zero divisor, whose exception path each division
    would compile."""
    br, bi = b.real, b.imag
    if abs(br) >= abs(bi):
        ratio = bi / br
        denom = br + bi * ratio
        return complex((a.real + a.imag * ratio) / denom, (a.imag - a.real * ratio) / denom)
    ratio = br / bi
    denom = br * ratio + bi
    return complex((a.real * ratio + a.imag) / denom, (a.imag * ratio - a.real) / denom)


@helper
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
        g = dz + _cdiv(left[y] * g, u[y - 1])
        u[y] = g + (right[y] if y < n - 1 else 0.0)
        r[y] = rhs[y] + _cdiv(right[y - 1] * r[y - 1], u[y - 1])
    x[n - 1] = _cdiv(r[n - 1], u[n - 1])
    for y in range(n - 1, 0, -1):
        x[y - 1] = _cdiv(r[y - 1] + left[y] * x[y], u[y - 1])


@helper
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
            u[y] = d - _cdiv(complex(left[y] * right[y - 1], 0.0), u[y - 1])
            r[y] = rhs[y] - _cdiv(right[y - 1] * r[y - 1], u[y - 1])
    x[n - 1] = _cdiv(r[n - 1], u[n - 1])
    for y in range(n - 1, 0, -1):
        x[y - 1] = _cdiv(r[y - 1] - left[y] * x[y], u[y - 1])


@helper
def _solve(sign, c, left, right, periodic, rhs, x, u, r, w, v):
    """``x (c I + sign G) = rhs``, sign -1.0 (``_solve_shifted``) or 1.0; on a ring the bond
    (n-1, 0) is the rank-one term (left[0] e_0 - right[n-1] e_{n-1}) (e_0 - e_{n-1})^T of
    G, added back by Sherman-Morrison. (A float, not a bool: numba would compile a bool
    constant's function once per value.)"""
    shifted = sign < 0.0
    if shifted:
        _solve_shifted(c, left, right, rhs, x, u, r)
    else:
        _solve_generator(c, left, right, rhs, x, u, r)
    if periodic is None:  # True or None: walls compile no ring code
        return
    n = rhs.size
    v[:] = 0.0
    v[0] = 1.0
    v[n - 1] = -1.0
    if shifted:
        _solve_shifted(c, left, right, v, w, u, r)
    else:
        _solve_generator(c, left, right, v, w, u, r)
    xu = left[0] * x[0] - right[n - 1] * x[n - 1]
    wu = left[0] * w[0] - right[n - 1] * w[n - 1]
    f = _cdiv(sign * xu, 1.0 + sign * wu)
    for i in range(n):
        x[i] -= f * w[i]


@kernel
def contour_nodes(first, stop, p, left, right, periodic, half_steps, acc):
    """Row k of ``acc`` for the contour nodes k = first .. stop - 1 (of ``TALBOT_NODES // 2``):
    the real part of node k's term of ``p Q^half_steps``, Q = P^2 (half_steps >= 16); the
    sum of the rows over k is the result (``exact._steps``). Nodes are independent, so
    threads take ranges of them (``_threads.in_threads``). ``periodic`` is True or None
    (as in the samplers' kernels): walls compile no ring code."""
    n = p.size
    h = TALBOT_NODES / half_steps
    y = np.empty(n, np.complex128)
    u = np.empty(n, np.complex128)
    r = np.empty(n, np.complex128)
    ws = np.empty(n if periodic is not None else 0, np.complex128)
    vs = np.empty(n if periodic is not None else 0, np.complex128)
    rhs = np.empty(n, np.complex128)
    for k in range(first, stop):
        theta = (k + 0.5) * (2.0 * np.pi / TALBOT_NODES)
        cot = 1.0 / np.tan(_ALPHA * theta)
        w = h * complex(_SIGMA + _MU * theta * cot, _NU * theta)
        dw = h * complex(_MU * (cot - _ALPHA * theta / np.sin(_ALPHA * theta) ** 2), _NU)
        # dz = e^{w/2} - 1 without cancellation
        hr, hi = 0.5 * w.real, 0.5 * w.imag
        dz = complex(np.expm1(hr) * np.cos(hi) - 2.0 * np.sin(0.5 * hi) ** 2, np.exp(hr) * np.sin(hi))
        for s in range(n):
            rhs[s] = p[s]
        _solve(-1.0, 2.0 + dz, left, right, periodic, rhs, y, u, r, ws, vs)  # p (zI + P)^-1
        _solve(1.0, dz, left, right, periodic, y, rhs, u, r, ws, vs)         # ... (zI - P)^-1
        weight = np.exp((half_steps + 1) * w) * dw * complex(0.0, -2.0 / TALBOT_NODES)
        for s in range(n):
            acc[k, s] = (weight * rhs[s]).real


@kernel
def rest_chain_rows(first_row, stop_row, left, right, periodic, steps, via_left, via_right, rest, rest_index,
                    cols, vals):
    """Rows a = first_row .. stop_row - 1 of the rest chain by direct steps (rows are independent:
    threads take ranges of them, ``_threads.in_threads``): ``vals[a, :]`` at rest indices
    ``cols[a, :]`` (-1: unused) is the distribution over rest sites, after ``steps`` steps
    and the descent, of a walker that starts at rest site ``rest[a]``.

    A walker moves at most ``steps`` sites, so each row is stepped on the window of
    sites within ``steps`` of its start, walled at both ends (a walker reaches an end at
    the last step at the earliest, so the walls change nothing); a ring shorter than the
    window is stepped whole. The descent from a window's sites ends at a run of at most
    ``cols.shape[1]`` consecutive rest sites (``rest_index`` numbers them; -1 elsewhere).
    """
    n, n_rest, width = left.size, rest.size, cols.shape[1]
    whole = periodic and 2 * steps + 1 >= n
    for a in range(first_row, stop_row):
        x0 = rest[a]
        if whole:
            first, size = 0, n
        elif periodic:
            first, size = x0 - steps, 2 * steps + 1
        else:
            first = max(0, x0 - steps)
            size = min(n - 1, x0 + steps) - first + 1
        lw, rw = np.empty(size), np.empty(size)
        for i in range(size):
            x = (first + i) % n
            lw[i], rw[i] = left[x], right[x]
        if not whole:
            lw[0] = 0.0
            rw[size - 1] = 0.0
        src, dst = np.empty(size), np.empty(size)
        for i in range(size):  # a loop, not np.zeros: one overload fewer to compile
            src[i] = 0.0
        src[x0 - first] = 1.0
        for _ in range(steps):
            _step_once(src, dst, lw, rw, whole)
            src, dst = dst, src
        # the descent map is monotone: the row starts at the left end of the first site
        base = rest_index[via_left[first % n]]
        row = np.empty(width)
        for o in range(width):
            row[o] = 0.0
        for i in range(size):
            x = (first + i) % n
            row[(rest_index[via_left[x]] - base) % n_rest] += 0.5 * src[i]
            row[(rest_index[via_right[x]] - base) % n_rest] += 0.5 * src[i]
        k = 0
        for o in range(width):
            if row[o] > 0.0:
                cols[a, k] = (base + o) % n_rest
                vals[a, k] = row[o]
                k += 1
        for o in range(k, width):
            cols[a, o] = -1



@kernel
def rest_chain_closure(reach_left, reach_right, periodic, lo, hi):
    """``lo[a] .. hi[a]`` (rest indices, unwrapped on a ring): an interval that holds
    every rest site the rest chain can carry a walker to from rest site a, at any power.
    One tap from b reaches at most ``b - reach_left[b] .. b + reach_right[b]``; the
    interval grows over the reaches of the sites it holds until it holds them all, each
    site scanned once (or spans the ring)."""
    m = reach_left.size
    for a in range(m):
        low, high = a - reach_left[a], a + reach_right[a]
        i, k = a - 1, a + 1  # next sites to scan on either side
        while (i >= low or k <= high) and high - low + 1 < m:
            if k <= high:
                b, k = k, k + 1
            else:
                b, i = i, i - 1
            low = min(low, b - reach_left[b % m])
            high = max(high, b + reach_right[b % m])
            if not periodic:
                low, high = max(low, 0), min(high, m - 1)
        lo[a], hi[a] = low, high
