"""Plain, obviously correct twins of the fast kernels (slow; for tests only).

Everything here is written for clarity: Python integers masked to 64 bits for
the generators, explicit loops for the chain, dense matrices for the exact
solution.
"""

from __future__ import annotations

import math

import numpy as np

MASK = (1 << 64) - 1


def mix64(z: int) -> int:
    """SplitMix64's finaliser."""
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
    return z ^ (z >> 31)


def walker_state(key, walker: int) -> list[int]:
    """xoshiro256** state of one walker: SplitMix64 seeded from the key and the index."""
    z = int(key[0]) ^ mix64((walker + int(key[1])) & MASK)
    state = []
    for _ in range(4):
        z = (z + 0x9E3779B97F4A7C15) & MASK
        state.append(mix64(z))
    return state


def rotl(x: int, k: int) -> int:
    return ((x << k) | (x >> (64 - k))) & MASK


def xoshiro_next(s: list[int]) -> int:
    """One xoshiro256** draw (Blackman & Vigna); updates ``s`` in place."""
    result = (rotl((s[1] * 5) & MASK, 7) * 9) & MASK
    t = (s[1] << 17) & MASK
    s[2] ^= s[0]
    s[3] ^= s[1]
    s[1] ^= s[2]
    s[0] ^= s[3]
    s[2] ^= t
    s[3] = rotl(s[3], 45)
    return result


def acceptance(energy, x: int, y: int, temperature: float) -> float:
    """Metropolis acceptance min(1, exp(-(V(y) - V(x)) / T))."""
    dv = energy[y] - energy[x]
    return 1.0 if dv <= 0 else math.exp(-dv / temperature)


def start_site(s, start, w, n):
    """A walker's start: a uniform start uses the walker's first draw."""
    if isinstance(start, str):
        return min(int((xoshiro_next(s) >> 11) * 2.0**-53 * n), n - 1)
    return int(start[w]) if np.ndim(start) else int(start)


def descend(energy, boundary, u, s):
    """Zero-temperature relaxation of the unwrapped position u: to the strictly lower
    neighbour until none is lower; a tie at a local maximum is bit 0 of one draw."""
    n = len(energy)
    while True:
        x = u % n
        lower = []
        for d in (-1, +1):
            y = x + d
            if boundary == "periodic" or 0 <= y < n:
                if energy[y % n] < energy[x]:
                    lower.append(d)
        if not lower:
            return u
        if len(lower) == 2:
            u += 1 if xoshiro_next(s) & 1 else -1
        else:
            u += lower[0]


def metropolis_trajectories(energy, boundary, temperature, steps_per_tap, taps, key, walkers, start,
                            quench=False):
    """Unwrapped positions of each walker after every tap (row 0 = start), one step at
    a time (take them modulo n_sites for the site).

    Each step draws r; bit 0 picks right (1) or left (0); u = (r >> 11) / 2**53
    accepts when u < acceptance. With quench, every tap ends with ``descend``.
    """
    n = len(energy)
    out = np.empty((taps + 1, walkers), dtype=np.int64)
    for w in range(walkers):
        s = walker_state(key, w)
        u = start_site(s, start, w, n)  # unwrapped position; the site is u % n
        out[0, w] = u
        for tap in range(1, taps + 1):
            for _ in range(steps_per_tap):
                r = xoshiro_next(s)
                d = 1 if r & 1 else -1
                x, y = u % n, u % n + d
                if boundary == "reflecting" and not 0 <= y < n:
                    continue
                if (r >> 11) * 2.0**-53 < acceptance(energy, x, y % n, temperature):
                    u += d
            if quench:
                u = descend(energy, boundary, u, s)
            out[tap, w] = u
    return out


def transition_matrix(energy, boundary, temperature) -> np.ndarray:
    """Dense one-step transition matrix of the Metropolis chain (rows sum to 1)."""
    n = len(energy)
    P = np.zeros((n, n))
    for x in range(n):
        for y in (x - 1, x + 1):
            if boundary == "periodic":
                y %= n
            elif y < 0 or y >= n:
                continue
            P[x, y] += 0.5 * acceptance(energy, x, y, temperature)
        P[x, x] = 1.0 - P[x].sum()
    return P


def exact_distributions(energy, boundary, temperature, start_distribution, sample_steps) -> np.ndarray:
    """Site distributions after each number of steps in ``sample_steps`` (increasing)."""
    P = transition_matrix(energy, boundary, temperature)
    p = np.asarray(start_distribution, dtype=float)
    out, done = [], 0
    for steps in sample_steps:
        p = p @ np.linalg.matrix_power(P, steps - done)
        done = steps
        out.append(p)
    return np.array(out)


def boltzmann(energy, temperature) -> np.ndarray:
    w = np.exp(-(np.asarray(energy) - np.min(energy)) / temperature)
    return w / w.sum()


def rejection_free_trajectories(energy, boundary, temperature, steps_per_tap, taps, key, walkers, start,
                                quench=False):
    """Unwrapped positions after every tap of the same chain, sampled without rejections.

    At each visit of site x: a = (p_left + p_right)/2 is the chance to move in a
    step; the number of steps until the move is 1 + floor(log(U)/log(1 - a)) with
    U = 1 - u, and a move goes right if u' < p_right/(p_left + p_right). A wait
    that overruns a tap carries over (the whole run is one temperature stage),
    except after a quench's ``descend``, which draws a new one.
    """
    n = len(energy)

    def neighbour(x, d):
        y = x + d
        if boundary == "periodic":
            return y % n
        return y if 0 <= y < n else None

    out = np.empty((taps + 1, walkers), dtype=np.int64)
    for w in range(walkers):
        s = walker_state(key, w)
        u = start_site(s, start, w, n)
        out[0, w] = u
        wait = None
        for tap in range(1, taps + 1):
            left = steps_per_tap
            while True:
                x = u % n
                left_site, right_site = neighbour(x, -1), neighbour(x, +1)
                p_left = 0.0 if left_site is None else acceptance(energy, x, left_site, temperature)
                p_right = 0.0 if right_site is None else acceptance(energy, x, right_site, temperature)
                if wait is None:
                    a = 0.5 * (p_left + p_right)
                    if a == 0.0:
                        wait = math.inf
                    else:
                        uniform = 1.0 - (xoshiro_next(s) >> 11) * 2.0**-53  # drawn even when a = 1
                        wait = 1 if a == 1.0 else 1 + math.floor(math.log(uniform) / math.log1p(-a))
                if wait > left:
                    wait -= left
                    break
                left -= wait
                go_right = (xoshiro_next(s) >> 11) * 2.0**-53 < p_right / (p_left + p_right)
                u += 1 if go_right else -1
                wait = None
            if quench:
                u = descend(energy, boundary, u, s)
                wait = None
            out[tap, w] = u
    return out


def _neighbour_energies(energy, periodic):
    """``x -> (V(left), V(right))``, a wall as an infinitely high neighbour."""
    n = len(energy)

    def neighbours(x):
        if periodic:
            return energy[(x - 1) % n], energy[(x + 1) % n]
        return (energy[x - 1] if x > 0 else math.inf), (energy[x + 1] if x < n - 1 else math.inf)

    return neighbours


def rg_extrema(energy, boundary):
    """Sites lower or higher than all their neighbours (a wall is no neighbour), in order."""
    neighbours = _neighbour_energies(energy, boundary == "periodic")
    return [x for x in range(len(energy))
            if (energy[x] < min(neighbours(x))) or (energy[x] > max(neighbours(x)))]


def rg_decimation(energy, boundary):
    """The Fisher-Le Doussal-Monthus decimation by brute force: find the smallest
    barrier by scanning every bond, remove its two extrema, repeat.

    Returns the list of (Gamma, removed minimum, removed maximum, joined minimum,
    signed displacement) in order.
    """
    n = len(energy)
    periodic = boundary == "periodic"
    sites = rg_extrema(energy, boundary)
    order = list(range(len(sites)))  # each extremum's index in the original sequence (for ties)
    stop = 2 if periodic else 1
    out = []
    while len(sites) > stop:
        m = len(sites)
        bonds = [(abs(energy[sites[(j + 1) % m]] - energy[sites[j]]), order[j], j)
                 for j in range(m if periodic else m - 1)]
        gamma, _, j = min(bonds)
        a, b = j, (j + 1) % m
        if energy[sites[a]] < energy[sites[b]]:
            low, high, dest, right = a, b, (b + 1) % m, True
        else:
            low, high, dest, right = b, a, (a - 1) % m, False
        src, dst = sites[low], sites[dest]
        shift = ((dst - src) % n if right else -((src - dst) % n)) if periodic else dst - src
        out.append((gamma, src, sites[high], dst, shift))
        for k in sorted((a, b), reverse=True):
            del sites[k]
            del order[k]
    return out


def rg_valleys(energy, boundary, gamma, positions):
    """The Gamma-valley holding each unwrapped position, by walking: the surviving
    maxima are those of ``rg_decimation`` that no decimation below ``gamma`` removed;
    from a position, walk left to the first surviving maximum at or before it and
    right to the first after it (a wall stops a walk; a ring wraps).

    Returns a list, per position, of (left, right, bottom energy, barrier): the
    unwrapped positions of the bounding maxima, None for a wall (the valley is
    ``left <= x < right``); the lowest energy in the valley; the lower bounding
    maximum minus that energy (a wall is infinitely high).
    """
    n = len(energy)
    periodic = boundary == "periodic"
    neighbours = _neighbour_energies(energy, periodic)

    maxima = {x for x in range(n) if energy[x] > max(neighbours(x))}
    for g, _, removed_max, _, _ in rg_decimation(energy, boundary):
        if g < gamma:
            maxima.discard(removed_max)

    def is_boundary(x):  # a surviving maximum, or beyond a wall
        return x % n in maxima if periodic else (x < 0 or x >= n or x in maxima)

    out = []
    for position in positions:
        left, right = position, position + 1
        while not is_boundary(left):
            left -= 1
        while not is_boundary(right):
            right += 1
        inside = [energy[x % n] for x in range(left, right) if periodic or 0 <= x < n]
        tops = [energy[x % n] for x in (left, right) if periodic or 0 <= x < n]
        bottom = min(inside)
        barrier = (min(tops) if tops else math.inf) - bottom
        if not periodic:
            left, right = (left if left >= 0 else None), (right if right < n else None)
        out.append((left, right, bottom, barrier))
    return out
