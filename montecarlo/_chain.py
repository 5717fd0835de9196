"""The chain law, written once (numba, private): every kernel of every engine calls it.

``downhill`` and ``rest_site`` are plain njit functions, compiled once per process and
linked into their callers (LLVM inlines them there), not numba-inlined: typing and lowering a
copy at each call site made ``descent_targets`` compile about 1.5x longer; the others are
numba-inlined.

- Neighbour rule: a move from site x goes to x - 1 (d = 0) or x + 1 (d = 1); on a ring
  the site wraps, past a reflecting wall there is no site (-1) and the move is refused.
- Acceptance: min(1, exp(-(V(y) - V(x)) / T)); each direction is proposed with
  probability 1/2.
- Zero-temperature descent (the quench): step to a strictly lower neighbour until none
  is lower; at a local maximum (both lower) the direction is one draw's bit 0
  (1 = right), as the first proposal of the T = 0 chain would choose.
"""

import numpy as np
from numba import njit

from ._jit import helper
from ._random import ONE, next_draw


@njit(cache=True, inline="always")
def neighbour(x, d, n, periodic):
    """The site a move from ``x`` in direction ``d`` (0 left, 1 right) reaches; -1 past a
    reflecting wall."""
    y = x + 2 * d - 1
    if 0 <= y < n:
        return y
    if periodic:
        return y % n
    return -1


@njit(cache=True, inline="always")
def acceptances(energy, x, y, temperature):
    """The Metropolis acceptances of the moves x -> y and y -> x between neighbours (both
    0 when y is past a wall, -1), with one exp and no branch on the sign of the step: the
    uphill move's is exp(-|dV| / T), the downhill move's 1 (V(x) - V(y) is exactly
    -(V(y) - V(x)), so each equals its own min(1, exp(-dV / T)) bit for bit).

    The tables go through the sites with it, each site's right-hand pair giving the
    next site's left move: one exp a site without the unpredictable branch on the sign.
    Against one ``min(1, exp)`` with that branch per move (2^20 sites, one thread, medians
    of 7 in 3 alternating processes): Metropolis's table 11.5 -> 5.3 ms, the move
    probabilities 10.6 -> 4.4 ms, rejection_free's rows (their ``log1p`` the larger part)
    26.6 -> 29.0 ms."""
    if y < 0:
        return 0.0, 0.0
    dv = energy[y] - energy[x]
    # dv / T may overflow to inf: exp(-inf) = 0, never NaN (T > 0)
    up = np.exp(-abs(dv) / temperature)
    return (1.0 if dv <= 0.0 else up), (1.0 if dv >= 0.0 else up)


@helper
def downhill(energy, x, n, periodic):
    """The neighbours of ``x`` and whether each is strictly lower:
    (left, right, left is lower, right is lower)."""
    v = energy[x]
    left = x - 1 if x > 0 else neighbour(x, 0, n, periodic)
    right = x + 1 if x < n - 1 else neighbour(x, 1, n, periodic)
    return left, right, left >= 0 and energy[left] < v, right >= 0 and energy[right] < v


@njit(cache=True, inline="always")
def descend(x, wind, s0, s1, s2, s3, energy, periodic):
    """A walker at site ``x`` (int64) relaxed to rest; ``wind`` counts its turns around a
    ring. Returns (x, wind, new stream state)."""
    n = energy.size
    while True:
        left, right, down_left, down_right = downhill(energy, x, n, periodic)
        if not (down_left or down_right):
            return x, wind, s0, s1, s2, s3
        go_right = down_right
        if down_left and down_right:
            r, s0, s1, s2, s3 = next_draw(s0, s1, s2, s3)
            go_right = (r & ONE) == ONE
        if go_right:
            if right < x:  # wrapped from n - 1 to 0
                wind += 1
            x = right
        else:
            if left > x:  # wrapped from 0 to n - 1
                wind -= 1
            x = left


@helper
def rest_site(x, energy, periodic):
    """Where the descent from ``x`` stops, for a site that is not a local maximum (the
    descent then never meets one: it only goes on downhill, one way)."""
    n = energy.size
    while True:
        left, right, down_left, down_right = downhill(energy, x, n, periodic)
        if down_left:
            x = left
        elif down_right:
            x = right
        else:
            return x
