"""Engine "exact": the master equation of the chain, solved without sampling.

The walkers' site distribution ``p_t`` obeys ``p_{t+1} = p_t P`` with P the one-step
Metropolis matrix of ``docs/model.md`` (tridiagonal, plus two corners on a ring). The engine
returns the ensemble observables of ``p_t`` (mean and variance of the energy and the
density, and the expected occupation) with no sampling noise.

Method
------
Up to 31 steps ``p P^s`` is stepped directly. From 32 steps on it is the contour integral

    p P^s = p P^r Q^m,   s = 2m + r,   Q = P^2,
    p Q^m = (1 / 2 pi i) \\int_C e^{(m+1) w} p (e^w I - Q)^{-1} dw,

over Weideman's optimised Talbot contour C (24 nodes, 12 by symmetry) that encloses
the spectrum of ``log Q`` (Q is similar to a symmetric matrix with eigenvalues in [0, 1];
squaring P moves the eigenvalues near -1 of a nearly bipartite chain next to those near
+1). Each node costs two tridiagonal solves, since ``e^w I - Q = (z I - P)(z I + P)``
with ``z = e^{w/2}``; on a ring the bond (n-1, 0) is added back by Sherman-Morrison.
So the cost is ``O(n_sites)`` per sample whatever the number of steps: 1e9 or 1e15
steps cost what 1e3 steps cost. Every sample is computed from the start of its
temperature stage, so errors never accumulate from sample to sample, except a sample
fewer than 32 steps after the previous one (dense schedules such as every cycle of a DEM
history): it is stepped directly from that one, a sum of non-negative terms whose rounding
grows by about 1e-16 per step.

Accuracy, and where it ends
---------------------------
The spectral decomposition of the symmetrised chain is the textbook route and it
fails here: its eigenvectors carry absolute rounding errors that the
similarity ``D^{-1/2}`` amplifies by ``exp(dV / 2T)``, and its slow eigenvalues
``1 - exp(-barrier / T)`` agree with 1 to more digits than float64 has. The contour
integral never forms eigenvectors, and ``z I - P`` is written as ``(z - 1) I + G`` with
``G = I - P`` built from the move probabilities themselves, and solved in the
differential form (pivots as sums of same-sign terms), so the small rates that set
the slow modes are never lost by cancellation.

Measured (``tests/test_exact.py`` and ``benchmarks/time_vs_error.py``):

- against the 50-digit matrix power on small landscapes (16 to 24 sites, both
  boundaries, T = 0.3 and 1) the mean energy agrees to 1e-14 (relative) from 1e5 to
  1e12 steps, where float64 matrix powers have drifted to 1e-5;
- against plain stepping (sums of non-negative terms) on Sinai landscapes of 1000,
  4096 and 1e4 sites at T = 0.3 to 1, far from equilibrium with ``exp(dV / T)``
  beyond 1e100, to 5e-13 (relative) in the mean energy and 3e-11 (relative) in
  every site probability above 1e-6, out to 1.3e5 steps.

Where it ends: on a nearly bipartite chain (almost every proposal accepted, on an even
ring or between walls, rejection chance delta) P has an eigenvalue near -1, the parity
oscillation; squaring puts it next to 1 and its amplitude is computed to about
``1e-16 / delta`` relative, not better (measured 5e-8 at delta = 1e-8, T = 1e8 on a
10-site ring, against the 50-digit power: an absolute error of 2.5e-9 on
probabilities of 0.1).

The quadrature itself is accurate to about 1e-14 in the sum of its 12 terms, whose
largest is ``e^{4.1} ~ 60`` times the result: a site probability far below 1e-14 of
the largest one is noise of that size (the engine clips the rare negative ones to 0).
The energy variance is the two-pass sum ``sum p (V - E)^2`` (no cancellation), so it
inherits that error: about 1e-14 times the squared energy range at worst.

Quenched taps: the rest chain
-----------------------------
With ``quench=True`` a tap is not a power of one tridiagonal matrix. After a quenched
tap every walker rests on a *rest site* (no strictly lower neighbour: about a quarter of
a Sinai landscape's sites), so from the second tap on the chain lives on the rest sites:
one tap is the Markov matrix ``M[a, b]``, the chance that a walker resting at a rests at
b after ``steps_per_tap`` steps and the descent (``kernels.descent_targets``, half to
each side of a local maximum). A row is one site's propagation on the window of sites it
can reach (direct steps below 1024 steps per tap, the contour beyond); the descent map is
monotone, so a row spans at most ``2 steps_per_tap + 3`` consecutive rest sites. The
stage's first tap is propagated tap by tap (from any start); tap k is then
``p_1 M^(k - 1)``, from the powers ``M^(2^j)``: each power serves every sample with
bit j set, then is squared, so 1e9 taps cost 29 squarings and about 50 x 30 products
with a vector, not 1e9 taps.

Squarings are sparse (scipy CSR) and turn dense (BLAS) past ``DENSE_FILL`` = 20 % of
the entries; entries below ``REST_CHAIN_DROP`` = 1e-18 of their row's sum are dropped
(and so are a product vector's entries below 1e-18 of its sum, which also keeps slow
subnormal numbers out). Measured before the choice (``benchmarks/quenched_tapping.py``
and its prototype; 1e4 Sinai sites, T = 1, 2510 rest sites, 1e9 taps, 2 threads, load
about 1 to 4): a dense squaring takes 0.5 to 0.9 s, 29 of them 14 to 25 s whatever the steps
per tap; sparse squarings take 0.01 to 0.06 s in all at one step per tap and 0.2 to
0.3 s at 4, with or without the drop (most minima are traps a walker cannot leave in
so few steps: it must pass the adjacent maximum within the tap, so M's powers stay
narrow), and at 32 steps per tap 8 to 28 s with the drop, 12.6 s with a drop of
1e-25 and 67 s without (the rows fill up).

Accuracy: dropping only lowers entries, so the computed powers are entrywise below the
exact ones and the error of a sample is the probability mass it lost, whatever the
drop. That mass is bounded during the run: a power whose rows lost at most b_j gives a
square that lost at most ``2 b_j + d_j`` (d_j the largest mass dropped from a row), a
product adds its power's bound and its own drop, and the largest bound over the
samples is the result's attr ``exact_rest_chain_bound`` (an l1 bound on the site
distribution: the mean energy is off by at most the bound times the energy range).
Measured: 1.5e-11 for 1e9 taps on 1e4 sites at one step per tap, 4e-10 at 4, 2.6e-9 at
32; against tap by tap (``tests/test_rest_chain.py``, 48 to 70 sites, both boundaries,
T = 0.3 to 3, 1 to 1100 steps per tap, 600 to 18000 taps, a uniform, one-site and
empirical start, multi-stage protocols) site probabilities and the mean energy agree to
1e-10 absolute (measured: 5e-13 in a site probability and 7e-13 in the mean energy with
direct rows, 2e-11 and 4e-11 with contour rows at 1100 steps per tap), and the
samplers agree within 5 standard errors (measured: 1.7 at most). Rounding makes the
total mass drift by about 1e-16 per tap (3e-7 after 1e9 taps, tap by tap as well);
observables are normalised by the total.

Where it ends: the estimate (``rest_chain_estimate``) is an upper bound that fills every
row of a power with the rest sites its walker can ever reach: measured against the runs
above, 0.06 s for 0.04 to 0.06 s at one step per tap, 1.0 s for 0.19 to 0.27 s at 4,
62 s for 8 to 14 s at 32 (so "auto" picks the exact engine for the first two). A stage
uses the rest chain when that bound is below tap by tap's time
(``QUENCHED_SITE_UPDATES_PER_SECOND``) and its arrays fit in memory; a stage that both
ways would take beyond ``QUENCH_SECONDS`` is refused before it starts. Dense squarings cost ``n_rest^3``: at 32 steps per tap 1e4
sites take 8 to 30 s, 1e5 sites (25000 rest sites, 10 GB dense) are out of reach,
while at one step per tap 1e5 sites take 0.3 s.
"""

from __future__ import annotations

import numba
import numpy as np
import scipy.sparse

from _mesocompaction.checks import available_memory
from _mesocompaction.progress import progress_bar
from _mesocompaction.seeding import child_seed
from landscape import Landscape

from . import _exact_kernels as kernels
from ._engine import Engine, energy_observables
from ._threads import in_threads
from .rg import DEFAULT_LOG_T0, scale, valley_means
from .schedules import segments

__all__ = ["Exact", "Propagator", "RestChain", "DIRECT_STEPS", "QUENCH_SECONDS", "METHOD", "cost",
           "propagation_cost", "rest_chain_estimate", "REST_CHAIN_DROP", "DENSE_FILL", "SITE_UPDATES_PER_SECOND",
           "QUENCHED_SITE_UPDATES_PER_SECOND", "SPARSE_MULTIPLY_ADDS_PER_SECOND", "DENSE_MULTIPLY_ADDS_PER_SECOND",
           "CONTOUR_ROW_SECONDS", "CONTOUR_ROW_SITE_UPDATES_PER_SECOND", "ROW_DIRECT_STEPS"]

#: Recorded in the result's attrs.
METHOD = ("direct steps below 32 steps, else Talbot contour integral (24 nodes) of p Q^m, Q = P^2; "
          "quenched taps tap by tap, or by binary powers of the rest chain (entries below 1e-18 of their "
          "row's sum dropped) where cheaper")

#: Below this many steps the distribution is stepped directly (the contour needs m >= 16).
DIRECT_STEPS = 32
#: Below this many steps per tap the rest chain's rows are stepped directly, all rows
#: in one parallel kernel: on 1e4 Sinai sites 0.02 s at 32 steps, 0.35 s at 200, 9.4 s
#: at 1000 (the contour, one window at a time: 5.7 s at 200 steps, 2 ms a row and more).
ROW_DIRECT_STEPS = 1024
#: Longest quenched stage [s] the engine starts, by the cheaper of its two ways (the old
#: budget of 1e11 tap-by-tap site-updates at 2.1e8 per second: about 8 min).
QUENCH_SECONDS = 480.0
#: Entries of a power of the rest chain below this share of their row's sum are dropped
#: (the bound on what that costs is kept: ``RestChain.error_bound``).
REST_CHAIN_DROP = 1e-18
#: A power of the rest chain with more entries than this share of a dense matrix is
#: squared dense (BLAS).
DENSE_FILL = 0.2
#: Measured on 2 threads of a 2-core machine: contour solves (2^20 sites,
#: ``benchmarks/time_vs_error.py``), quenched taps (1e4 sites), the rest chain's sparse
#: and dense squarings (``benchmarks/quenched_tapping.py``) and its contour rows (a
#: call's fixed cost, then solves on windows of 400 to 2000 sites, 1e4 Sinai sites).
SITE_UPDATES_PER_SECOND = 4e7
QUENCHED_SITE_UPDATES_PER_SECOND = 2.1e8
SPARSE_MULTIPLY_ADDS_PER_SECOND = 2e8
DENSE_MULTIPLY_ADDS_PER_SECOND = 2e10
CONTOUR_ROW_SECONDS = 2e-3
CONTOUR_ROW_SITE_UPDATES_PER_SECOND = 1e7
#: Site-updates of a quenched tap per kernel call: about 0.1 s.
_CHUNK_SITE_UPDATES = 2 * 10**7


class Propagator:
    """The chain at one temperature: ``p P^s`` and, with a quench, ``p (P^k R)^taps``."""

    def __init__(self, landscape, temperature: float):
        n = landscape.n_sites
        self.periodic = landscape.boundary == "periodic"
        self.left, self.right = np.empty(n), np.empty(n)
        kernels.move_probabilities(landscape.energy, temperature, self.periodic, self.left, self.right)
        self._energy = landscape.energy
        self._descent = None  # the quench's end sites, found on first use

    def steps(self, p: np.ndarray, steps: int) -> np.ndarray:
        """``p P^steps``."""
        return _steps(p, self.left, self.right, self.periodic, steps)

    def descent(self) -> tuple[np.ndarray, np.ndarray]:
        """The quench's end sites ``via_left, via_right`` (``kernels.descent_targets``)."""
        if self._descent is None:
            n = self._energy.size
            self._descent = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
            kernels.descent_targets(self._energy, self.periodic, *self._descent)
        return self._descent

    def quenched_taps(self, p: np.ndarray, taps: int, steps_per_tap: int) -> np.ndarray:
        """``p (P^steps_per_tap R)^taps`` with R the zero-temperature descent, tap by tap."""
        out = np.empty_like(p)
        kernels.quenched_taps(p, self.left, self.right, self.periodic, steps_per_tap, *self.descent(), taps, out)
        return out


def _steps(p, left, right, periodic, steps):
    """``p P^steps`` for the chain of move probabilities ``left``, ``right``."""
    out = np.empty_like(p)
    if p.size == 1:  # one site: nothing ever moves
        out[:] = p
    elif steps < DIRECT_STEPS:
        kernels.step_distribution(p, left, right, periodic, steps, out)
    else:
        if steps % 2:
            kernels.step_distribution(p, left, right, periodic, 1, out)
            p = out.copy()
        terms = np.empty((kernels.TALBOT_NODES // 2, p.size))
        in_threads(kernels.contour_nodes, terms.shape[0], p, left, right, True if periodic else None, steps // 2,
                   terms)
        out[:] = 0.0
        for term in terms:  # in node order, whatever the threads
            out += term
        if not np.isfinite(out).all():
            # a zero pivot, impossible for a chain of finite probabilities: the solvers'
            # divisions do not raise (see kernels._cdiv), so it is caught here
            raise FloatingPointError(f"exact: the contour sum for {steps} steps is not finite; "
                                     f"the move probabilities or the start are not finite")
        np.maximum(out, 0.0, out=out)  # rounding-level negatives (see the module docs)
    return out


class RestChain:
    """One quenched tap as a Markov matrix M over the rest sites, and its powers.

    After a quenched tap every walker rests on a rest site (no strictly lower
    neighbour); ``M[a, b]`` is the chance that a walker resting at ``rest[a]`` rests at
    ``rest[b]`` after ``steps_per_tap`` steps and the descent. Rows come from one-site
    propagations on the window a walker can reach (direct steps below ``ROW_DIRECT_STEPS``
    steps, the contour beyond); ``advance`` applies ``M^k`` through the binary powers
    ``M^(2^j)``, each squared once (sparse, dense past ``DENSE_FILL``) and dropped of the
    entries below ``REST_CHAIN_DROP`` of their row's sum.
    """

    def __init__(self, chain: Propagator, steps_per_tap: int):
        via_left, via_right = chain.descent()
        n = via_left.size
        sites = np.arange(n)
        self.rest = np.flatnonzero((via_left == sites) & (via_right == sites))
        self.index = np.full(n, -1, dtype=np.int64)
        self.index[self.rest] = np.arange(self.rest.size)
        n_rest = self.rest.size
        width = min(n_rest, 2 * steps_per_tap + 3)  # see kernels.rest_chain_rows
        if steps_per_tap < ROW_DIRECT_STEPS:
            cols = np.empty((n_rest, width), dtype=np.int64)
            vals = np.empty((n_rest, width))
            in_threads(kernels.rest_chain_rows, n_rest, chain.left, chain.right, chain.periodic, steps_per_tap,
                       via_left, via_right, self.rest, self.index, cols, vals)
            used = cols >= 0
            rows = np.broadcast_to(np.arange(n_rest)[:, None], cols.shape)[used]
            cols, vals = cols[used], vals[used]
        else:
            rows, cols, vals = self._contour_rows(chain, steps_per_tap, via_left, via_right)
        self.matrix = scipy.sparse.csr_matrix((vals, (rows, cols)), shape=(n_rest, n_rest))
        #: Bound on the probability the dropped entries took from any distribution
        #: ``advance`` returned so far (l1; see the module docs).
        self.error_bound = 0.0

    def _contour_rows(self, chain, steps, via_left, via_right):
        """The rows of ``__init__`` by the contour, each on its window of sites (walled at
        both ends, as in ``kernels.rest_chain_rows``; a ring shorter than it, whole)."""
        n, n_rest = via_left.size, self.rest.size
        whole = chain.periodic and 2 * steps + 1 >= n
        rows, cols, vals = [], [], []
        for a, x0 in enumerate(self.rest):
            if whole:
                window, left, right, start = np.arange(n), chain.left, chain.right, x0
            else:
                first = x0 - steps if chain.periodic else max(0, x0 - steps)
                last = x0 + steps if chain.periodic else min(n - 1, x0 + steps)
                window = np.arange(first, last + 1) % n
                left, right, start = chain.left[window], chain.right[window], x0 - first
                left[0] = right[-1] = 0.0
            p = np.zeros(window.size)
            p[start] = 1.0
            p = _steps(p, left, right, whole, steps)
            targets = self.index[np.concatenate([via_left[window], via_right[window]])]
            share = np.bincount(targets, weights=np.concatenate([p, p]) * 0.5, minlength=n_rest)
            hit = np.flatnonzero(share > 0.0)
            rows.append(np.full(hit.size, a))
            cols.append(hit)
            vals.append(share[hit])
        return np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)

    def advance(self, q: np.ndarray, taps) -> list[np.ndarray]:
        """``q M^k`` for every k of ``taps`` (a distribution over the rest sites).

        Power j serves every k with bit j set, then is squared into power j + 1, so only
        one power is held and ``max(taps)`` costs ``log2`` squarings, not taps."""
        out = [q.copy() for _ in taps]
        bounds = np.zeros(len(taps))
        power, lost, j = self.matrix, 0.0, 0  # lost: bound on a row's dropped mass
        while True:
            for i, k in enumerate(taps):
                if (k >> j) & 1:
                    q = out[i] @ power
                    drop = q < REST_CHAIN_DROP * q.sum()  # also keeps subnormals, which are slow, out
                    bounds[i] += lost + q.sum(where=drop)
                    q[drop] = 0.0
                    out[i] = q
            if not any(k >> (j + 1) for k in taps):
                break
            power, dropped = _square(power)
            lost = 2.0 * lost + dropped
            j += 1
        self.error_bound = max(self.error_bound, float(bounds.max(initial=0.0)))
        return out


def _square(power):
    """``power @ power`` without the entries below ``REST_CHAIN_DROP`` of their row's sum,
    and the largest mass dropped from a row; dense (BLAS) once fuller than ``DENSE_FILL``."""
    n = power.shape[0]
    if scipy.sparse.issparse(power):
        power = power @ power
        sums = np.repeat(np.asarray(power.sum(axis=1)).ravel(), np.diff(power.indptr))
        drop = power.data < REST_CHAIN_DROP * sums
        dropped = np.bincount(np.repeat(np.arange(n), np.diff(power.indptr))[drop], weights=power.data[drop],
                              minlength=n)
        power.data[drop] = 0.0
        power.eliminate_zeros()
        if power.nnz > DENSE_FILL * n * n:
            power = power.toarray()
        return power, float(dropped.max(initial=0.0))
    power = power @ power
    drop = power < REST_CHAIN_DROP * power.sum(axis=1)[:, None]
    dropped = power.sum(axis=1, where=drop)
    power[drop] = 0.0
    return power, float(dropped.max(initial=0.0))


def _rest_chain_shape(landscape, steps_per_tap: int):
    """The rest sites, how many of them the powers of M can fill in each row (at most:
    the rest sites a walker from that row's site can ever reach, taking every move as
    possible) and the farthest one tap reaches (in rest sites), from the descent map."""
    n, periodic = landscape.n_sites, landscape.boundary == "periodic"
    via_left, via_right = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
    kernels.descent_targets(landscape.energy, periodic, via_left, via_right)
    sites = np.arange(n)
    rest = np.flatnonzero((via_left == sites) & (via_right == sites))
    n_rest = rest.size
    if periodic and 2 * steps_per_tap + 1 >= n:
        return rest, np.full(n_rest, n_rest), n_rest
    index = np.full(n, -1, dtype=np.int64)
    index[rest] = np.arange(n_rest)
    first, last = rest - steps_per_tap, rest + steps_per_tap
    if not periodic:
        first, last = np.maximum(first, 0), np.minimum(last, n - 1)
    # the descent map is monotone: a tap ends between the ends of its window's first and last sites
    reach_left = (np.arange(n_rest) - index[via_left[first % n]]) % n_rest
    reach_right = (index[via_right[last % n]] - np.arange(n_rest)) % n_rest
    lo, hi = np.empty(n_rest, dtype=np.int64), np.empty(n_rest, dtype=np.int64)
    kernels.rest_chain_closure(reach_left, reach_right, periodic, lo, hi)
    return rest, np.minimum(hi - lo + 1, n_rest), int(max(reach_left.max(), reach_right.max()))


def rest_chain_estimate(landscape, stage, targets: int) -> tuple[float, int]:
    """Seconds and peak bytes of a quenched ``stage`` recorded at ``targets`` taps, by the
    rest chain on ``landscape`` (a Landscape): its rows, ``log2(taps)`` squarings and the
    targets' products.

    An upper bound: a row of ``M^(2^j)`` is taken to fill the rest sites its walker can
    reach at all, up to ``2^j`` times the farthest one tap goes; a squaring costs the sum
    of its rows' squared widths in sparse multiply-adds, or ``n_rest^3`` dense ones once
    fuller than ``DENSE_FILL``. With few steps per tap most minima are traps a walker
    never leaves (it must pass the maximum within the tap), so the rows stay narrow."""
    rest, block, reach = _rest_chain_shape(landscape, stage.steps_per_tap)
    n, n_rest, spt = landscape.n_sites, rest.size, stage.steps_per_tap
    width = min(n_rest, 2 * spt + 3)
    if spt < ROW_DIRECT_STEPS:
        seconds = n_rest * spt * min(n, 2 * spt + 1) / QUENCHED_SITE_UPDATES_PER_SECOND
    else:
        seconds = n_rest * (propagation_cost(landscape) * min(n, 2 * spt + 1) / n / CONTOUR_ROW_SITE_UPDATES_PER_SECOND
                            + CONTOUR_ROW_SECONDS)
    memory = 28 * n_rest * width
    squarings = max(0, (stage.taps - 1).bit_length() - 1)
    for j in range(squarings + 1):
        rows = np.minimum(block, 2 * min(reach << j, n_rest) + 1)
        nnz = int(rows.sum())
        dense = nnz > DENSE_FILL * n_rest**2
        seconds += targets * (n_rest**2 if dense else nnz) / SPARSE_MULTIPLY_ADDS_PER_SECOND
        if j == squarings:
            break
        if dense:
            seconds += n_rest**3 / DENSE_MULTIPLY_ADDS_PER_SECOND
            memory = max(memory, 17 * n_rest**2)
        else:  # the power, its square before and after the drop, the drop's masks and sums
            after = int(np.minimum(block, 2 * min(reach << (j + 1), n_rest) + 1).sum())
            seconds += float(np.sum(rows.astype(float)**2)) / SPARSE_MULTIPLY_ADDS_PER_SECOND
            memory = max(memory, 12 * nnz + 30 * after + 8 * n_rest**2 * (after > DENSE_FILL * n_rest**2))
    return seconds, memory + 16 * n_rest * targets + 32 * n


def propagation_cost(landscape) -> int:  # a Landscape or a Recipe
    """Site-updates of one contour propagation: two solves per node (four on a ring)."""
    solves = 4 if landscape.boundary == "periodic" else 2
    return (kernels.TALBOT_NODES // 2) * solves * landscape.n_sites


def _landscape(scene):
    """The scene's landscape, or its recipe's first realization (as ``montecarlo.run``
    builds it), for the estimates that depend on the energies."""
    if isinstance(scene.landscape, Landscape):
        return scene.landscape
    return scene.landscape.build(child_seed(scene.seed, "landscape", 0))


def _stage_plans(scene, ls):
    """``segments(scene)``'s plan, each stage with how it is propagated ("steps", "tap by
    tap" or "rest chain": the cheaper of the two for a quenched stage, the rest chain only
    where its arrays fit in memory), its seconds and the bytes per site it needs beyond the
    engine's base (a rest chain's bytes divided by the sites), and for a quenched stage a
    note of both ways' estimates."""
    plan, _ = segments(scene)
    out = []
    for stage, taps, record in plan:
        if not stage.quench:
            seconds = (len(scene.sample_taps) + 1) * propagation_cost(ls) / SITE_UPDATES_PER_SECOND
            out.append((stage, taps, record, "steps", seconds, 0, ""))
            continue
        tap_seconds = stage.taps * (stage.steps_per_tap + 1) * ls.n_sites / QUENCHED_SITE_UPDATES_PER_SECOND
        rest_seconds, rest_bytes = rest_chain_estimate(ls, stage, len(taps))
        note = (f"tap by tap about {tap_seconds:.3g} s; by the rest chain about {rest_seconds:.3g} s "
                f"and {rest_bytes / 1e9:.3g} GB")
        if rest_seconds < tap_seconds and rest_bytes <= 0.8 * available_memory():
            out.append((stage, taps, record, "rest chain", rest_seconds, rest_bytes / ls.n_sites + 4 * 8, note))
        else:
            out.append((stage, taps, record, "tap by tap", tap_seconds, 4 * 8, note))
    return out


def cost(scene, ls=None) -> int:
    """Site-updates the exact engine does for ``scene`` (per landscape; an upper bound), a
    rest chain counted as the contour site-updates that take as long (so "auto" gives it
    the contour's budget); ``ls``: the landscape the estimate uses (default: the scene's,
    or its recipe's first)."""
    stages = scene.protocol.stages()
    if not any(stage.quench for stage in stages):
        return len(stages) * (len(scene.sample_taps) + 1) * propagation_cost(scene.landscape)
    total = 0
    for stage, taps, _, how, seconds, _, _ in _stage_plans(scene, _landscape(scene) if ls is None else ls):
        if how == "rest chain":
            total += int(seconds * SITE_UPDATES_PER_SECOND)
        elif how == "tap by tap":
            total += stage.taps * (stage.steps_per_tap + 1) * scene.n_sites
        else:
            total += (len(scene.sample_taps) + 1) * propagation_cost(scene.landscape)
    return total


def _start_distribution(scene, n: int) -> np.ndarray:
    """The walkers' start as a distribution over sites (uniform, one site, or the
    empirical distribution of the given start sites)."""
    if isinstance(scene.start, str):
        return np.full(n, 1.0 / n)
    if isinstance(scene.start, int):
        p = np.zeros(n)
        p[scene.start] = 1.0
        return p
    return np.bincount(scene.start, minlength=n) / scene.walkers


def _rest_chain_stage(chain, stage, p, taps, record, sample):
    """A quenched stage by the rest chain: its first tap tap by tap (from any start, it
    ends at rest), then ``M^(k - 1)`` for every segment's end k, each from that first tap.
    Calls ``sample(distribution, r, blas=False)`` for the recorded ends; returns the
    distribution at the stage's end and the rest chain's ``error_bound``."""
    rest = RestChain(chain, stage.steps_per_tap)
    ends = np.cumsum(taps)
    after_one = chain.quenched_taps(p, 1, stage.steps_per_tap)
    powers = iter(rest.advance(after_one[rest.rest], [int(k) - 1 for k in ends if k >= 1]))
    for k, r in zip(ends, record):
        if k >= 1:
            p = np.zeros(after_one.size)
            p[rest.rest] = next(powers)
        if r >= 0:
            sample(p, r, blas=False)
    return p, rest.error_bound


class Exact(Engine):
    """The master equation: ensemble means with no sampling noise."""

    name = "exact"
    observables = ("energy", "density", "occupation", "valleys")  # valleys: their means over the distribution

    def refusal(self, scene):
        extra = [o for o in scene.observables if o not in self.observables]
        if extra:
            return (f"engine 'exact' returns ensemble means only ({', '.join(self.observables)}); "
                    f"observables {extra} need a sampling engine ('metropolis' or 'rejection_free')")
        if not any(stage.quench for stage in scene.protocol.stages()):
            return None
        for stage, _, _, how, seconds, _, note in _stage_plans(scene, _landscape(scene)):
            if how != "steps" and seconds > QUENCH_SECONDS:
                return (f"engine 'exact' would take about {seconds:.3g} s on a quenched stage of {stage.taps} taps "
                        f"({note}; the rest chain only where it fits in memory), beyond QUENCH_SECONDS = "
                        f"{QUENCH_SECONDS:g} s; use 'rejection_free' or fewer taps")
        return None

    def seconds(self, scene, ls):
        if not any(stage.quench for stage in scene.protocol.stages()):
            return len(scene.protocol.stages()) * (len(scene.sample_taps) + 1) * propagation_cost(ls) \
                / SITE_UPDATES_PER_SECOND
        return sum(plan[4] for plan in _stage_plans(scene, ls))

    def memory(self, scene) -> int:
        """Counted allocation by allocation: the start and current distributions, the
        scaled energies, the move probabilities and a temporary (6 floats per site), then
        the largest of what the stages need: the contour's per-node sums (12 floats per
        site) and the complex work vectors of the node each thread solves (4 per site, 6
        on a ring); direct steps' two buffers; a quench's descent map and buffers (4 per
        site), and a rest chain's rows, powers and targets (``rest_chain_estimate``, an
        upper bound); and the recorded occupation."""
        n, s = scene.n_sites, len(scene.sample_taps)
        parts = [0]
        stages = scene.protocol.stages()
        if any(stage.quench for stage in stages):
            per_stage = [plan[5] for plan in _stage_plans(scene, _landscape(scene))]
        for j, stage in enumerate(stages):
            if stage.quench:
                parts.append(per_stage[j])
            elif stage.taps * stage.steps_per_tap >= DIRECT_STEPS:
                work = 6 if scene.landscape.boundary == "periodic" else 4
                parts.append((kernels.TALBOT_NODES // 2) * 8 + numba.get_num_threads() * work * 16)
            else:
                parts.append(2 * 8)
        recorded = sum(o in scene.observables for o in ("occupation", "valleys"))  # a distribution per sample
        return int((6 * 8 + max(parts)) * n + 8 * n * s * recorded)

    def run(self, scene, ls, key, progress: bool):
        n = ls.n_sites
        scaled = ls.energy / ls.energy_scale
        sample_steps = segments(scene)[1]
        n_samples = len(scene.sample_taps)
        mean, var = np.empty(n_samples), np.empty(n_samples)
        occupation = np.empty((n_samples, n)) if "occupation" in scene.observables else None
        distributions = np.empty((n_samples, n)) if "valleys" in scene.observables else None
        p = _start_distribution(scene, n)

        def sample(p, r, blas=True):
            total = p.sum()
            if blas:
                mean[r] = p @ scaled / total
                var[r] = p @ (scaled - mean[r]) ** 2 / total
            else:  # after the rest chain's kernels BLAS threads queue on a busy machine
                mean[r] = (p * scaled).sum() / total
                var[r] = (p * (scaled - mean[r]) ** 2).sum() / total
            if occupation is not None:
                occupation[r] = scene.walkers * p / total
            if distributions is not None:
                distributions[r] = p / total

        bound = None
        with progress_bar(cost(scene, ls), "exact", progress, unit="site-update") as bar:
            for stage, taps, record, how, seconds, _, _ in _stage_plans(scene, ls):
                chain = Propagator(ls, stage.temperature)
                if how == "rest chain":
                    p, stage_bound = _rest_chain_stage(chain, stage, p, taps, record, sample)
                    bound = stage_bound if bound is None else max(bound, stage_bound)
                    bar.update(int(seconds * SITE_UPDATES_PER_SECOND))
                    continue
                stage_start, done = p, 0
                for n_taps, r in zip(taps, record):
                    done += n_taps
                    gap = n_taps * stage.steps_per_tap
                    if how == "tap by tap":  # from the previous segment, in ~0.1 s pieces
                        per_tap = (stage.steps_per_tap + 1) * n
                        piece = max(1, _CHUNK_SITE_UPDATES // per_tap)
                        for first in range(0, n_taps, piece):
                            p = chain.quenched_taps(p, min(piece, n_taps - first), stage.steps_per_tap)
                            bar.update(min(piece, n_taps - first) * per_tap)
                    elif gap < DIRECT_STEPS:  # a few steps on from the previous sample: cheaper than the contour
                        p = chain.steps(p, gap)
                        bar.update(propagation_cost(ls))
                    else:  # from the stage's start: errors do not pile up over samples
                        p = chain.steps(stage_start, done * stage.steps_per_tap)
                        bar.update(propagation_cost(ls))
                    if r >= 0:
                        sample(p, r)
        data = energy_observables(scene, ls, mean, var)
        if occupation is not None:
            data["occupation"] = (("tap", "site"), occupation)
        attrs = {"exact_method": METHOD}
        if distributions is not None:  # one temperature stage (the scene checks): Gamma = T ln(t / t0)
            gammas = scale(scene.protocol.stages()[0].temperature, sample_steps, DEFAULT_LOG_T0)
            depth, barrier = valley_means(ls, distributions, gammas)
            data.update(valley_scale=(("tap",), gammas), valley_depth_mean=(("tap",), depth),
                        valley_barrier_mean=(("tap",), barrier))
            attrs["valley_log_t0"] = DEFAULT_LOG_T0
        if bound is not None:
            attrs["exact_rest_chain_bound"] = bound
        return data, sample_steps, attrs
