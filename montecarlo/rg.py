"""The real-space renormalisation group of Sinai landscapes (Fisher, Le Doussal,
Monthus, PRL 80, 3539 (1998); PRE 59, 4795 (1999)).

At scale Gamma every barrier smaller than Gamma has been crossed: a walker sits
at the bottom of the Gamma-valley holding its start, and at temperature T after
t steps the scale is Gamma = T ln(t / t0). The decimation is computed once per
landscape (O(L log L)), after which the valley of every walker at every scale
costs a union-find lookup, so compaction curves reach astronomically many taps.

It is asymptotic: exact as Gamma >> step, T (for Gamma of a few step sizes the
thermal packet still spreads over several minima). ``t0`` absorbs the
microscopic time scale; ``DEFAULT_LOG_T0 = 4.0`` (t0 = e^4 ≈ 55 steps) is the
shift with which Metropolis at T = step = 1 matches the RG best (``docs/model.md``,
measured); give ``t0`` for other temperatures and step sizes.
Landscapes with equal neighbouring energies are refused (their extrema are
not defined).

The renormalised valleys themselves (``valleys``: the intervals between consecutive
surviving maxima, with each valley's bottom and barrier) are defined here once and give
the valley observables of every engine (``valley_observables``, ``valley_means``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from landscape import Landscape
from _mesocompaction.seeding import as_seed_sequence, child_key

from . import _rg_kernels as kernels
from ._engine import (POSITION_OBSERVABLES, VALLEY_OBSERVABLES, Engine, decimation_memory, energy_observables,
                      initial_state, keeps_positions, position_memory, position_observables, sites_of)
from ._random import seed_walkers
from ._sampling_kernels import descend_walkers

__all__ = ["RG", "Decimation", "decimate", "descend_sites", "valley_bottoms", "extrema_at", "DEFAULT_LOG_T0",
           "scale", "Valleys", "valleys", "valley_means", "valley_observables", "aging_law", "flat_bond",
           "SITES_PER_SECOND", "WALKER_SAMPLES_PER_SECOND"]

#: ln t0 of Gamma = T ln(t / t0): Metropolis at T = step = 1 matches the RG with Gamma = T ln t - 4.0.
DEFAULT_LOG_T0 = 4.0
#: Measured on a 2-core machine: sites decimated per second (``benchmarks/time_vs_error.py``:
#: 1e7 sites, 1e4 walkers at 50 samples in 1.2 s) and walker-samples looked up per second
#: (2^16 sites, 1e5 walkers at 20 samples).
SITES_PER_SECOND = 1e7
WALKER_SAMPLES_PER_SECOND = 3e7


@dataclass(frozen=True)
class Decimation:
    """The whole RG flow of one landscape: the initial extrema and, in order of
    increasing barrier ``gamma``, each removed minimum and maximum, the minimum the
    removed one joins and the signed displacement to it [sites]."""

    n_sites: int
    extrema: np.ndarray
    gamma: np.ndarray
    removed_min: np.ndarray
    removed_max: np.ndarray
    into: np.ndarray
    shift: np.ndarray


def flat_bond(landscape: Landscape) -> str | None:
    """Which two neighbouring sites of ``landscape`` have equal energies (the first
    such pair, in words), or None: the extrema, and so the RG and its valleys, are
    defined only where there is none.

    >>> from landscape import Landscape
    >>> flat_bond(Landscape(energy=[0.0, 1.0, 1.0, 0.5]))
    'sites 1 and 2 have energy 1.0'
    """
    v = landscape.energy
    steps = np.diff(np.append(v, v[0])) if landscape.boundary == "periodic" else np.diff(v)
    flat = np.flatnonzero(steps == 0)
    if flat.size:
        return f"sites {flat[0]} and {(flat[0] + 1) % v.size} have energy {v[flat[0]]}"
    return None


def _check(landscape: Landscape):
    if not isinstance(landscape, Landscape):
        raise TypeError(f"landscape must be a landscape.Landscape, got {type(landscape).__name__}")
    flat = flat_bond(landscape)
    if flat is not None:
        raise ValueError(f"the RG needs no equal neighbouring energies; {flat}")


def _extrema(energy: np.ndarray, periodic: bool) -> np.ndarray:
    """Sites of the strict local extrema of ``energy``, in order; they alternate min/max.
    With reflecting walls an end site that is a maximum is left out (the wall is an
    infinite barrier), so the sequence starts and ends with a minimum. (numpy, not a
    kernel: a few milliseconds on 2^20 sites, and no cold compile.)

    >>> _extrema(np.array([3.0, 1.0, 2.0, 0.0, 4.0]), periodic=False)
    array([1, 2, 3])
    """
    if periodic:
        left, right = np.roll(energy, 1), np.roll(energy, -1)
    else:
        wall = np.array([np.inf])
        left, right = np.concatenate((wall, energy[:-1])), np.concatenate((energy[1:], wall))
    return np.flatnonzero(((energy < left) & (energy < right)) | ((energy > left) & (energy > right)))


def decimate(landscape: Landscape) -> Decimation:
    """Run the decimation of ``landscape`` to the end (one minimum left).

    >>> import landscape
    >>> d = decimate(landscape.sinai(10_000, seed=1))
    >>> bool(np.all(np.diff(d.gamma) >= 0))
    True
    """
    _check(landscape)
    periodic = landscape.boundary == "periodic"
    ext = _extrema(landscape.energy, periodic)
    if periodic:  # a ring has no wall to start a pass from: the min-heap in global order
        gamma, rmin, rmax, into, shift = kernels.decimate_ring(landscape.energy, ext, periodic)
    else:  # one pass, then the global order (a sort) and the joins (~5x faster)
        gamma, key, imin, imax = kernels.decimate_line(landscape.energy, ext)
        order = np.lexsort((key, gamma))
        rmin, rmax, into = kernels.join_line(ext, order, imin, imax)
        gamma, shift = gamma[order], into - rmin
    return Decimation(landscape.n_sites, ext, gamma, rmin, rmax, into, shift)


def extrema_at(decimation: Decimation, gamma: float) -> np.ndarray:
    """Sites of the extrema that survive at scale ``gamma`` (the Gamma-extrema), sorted."""
    gone = decimation.gamma < gamma
    removed = np.concatenate([decimation.removed_min[gone], decimation.removed_max[gone]])
    return np.setdiff1d(decimation.extrema, removed)


def valley_bottoms(decimation: Decimation, basins, gammas) -> np.ndarray:
    """Unwrapped bottom positions, shape (len(gammas), len(basins)), of the Gamma-valleys
    holding the minima ``basins`` (unwrapped positions of local minima) at each scale
    in ``gammas`` (increasing)."""
    basins = np.asarray(basins, dtype=np.int64)
    gammas = np.asarray(gammas, dtype=np.float64)
    out = np.empty((gammas.size, basins.size), dtype=np.int64)
    kernels.bottoms(decimation.n_sites, decimation.gamma, decimation.removed_min, decimation.into,
                        decimation.shift, basins, basins % decimation.n_sites, gammas, out)
    return out


def scale(temperature: float, steps, log_t0: float = DEFAULT_LOG_T0) -> np.ndarray:
    """Gamma = T (ln t - ln t0) for step counts ``steps`` (0 where t <= t0)."""
    t = np.asarray(steps, dtype=np.float64)
    with np.errstate(divide="ignore"):
        g = temperature * (np.log(t) - log_t0)
    return np.where(t > 0, np.maximum(g, 0.0), 0.0)


@dataclass(frozen=True)
class Valleys:
    """The Gamma-valleys of one landscape at one scale ``gamma`` [epsilon]: the intervals
    between consecutive maxima that survive the decimation at Gamma (``extrema_at``).

    Valley k is the sites ``maxima[k-1] <= x < maxima[k]``: a site on a surviving
    maximum counts in the valley to its right (on the lattice the walker there is on
    the boundary; the choice is a convention). Between reflecting walls there are
    ``len(maxima) + 1`` valleys, the first from the left wall, the last to the right
    one; on a ring ``len(maxima)`` (at least one), valley 0 the one across site 0.

    Attributes
    ----------
    gamma : float
        The scale [epsilon].
    n_sites : int
    periodic : bool
    maxima : ndarray of int
        Sites of the surviving maxima, sorted.
    bottom : ndarray of int
        Per valley, the site of its bottom: its surviving minimum, the lowest site of
        the valley.
    barrier : ndarray of float
        Per valley, the lower of its two bounding maxima minus the energy of its
        bottom [epsilon]. A wall is infinitely high: a valley between two walls (the
        whole landscape) has an infinite barrier; on a ring both sides are maxima, and
        when one valley is left both are the same one, so the barrier is the ring's
        global escape barrier V(maximum) - V(minimum).

    Examples
    --------
    >>> from landscape import Landscape
    >>> v = next(valleys(Landscape(energy=[0.0, 3.0, -1.0, 4.0, 2.0, 4.0]), [2.5]))
    >>> v.maxima.tolist(), v.bottom.tolist(), v.barrier.tolist()
    ([1], [0, 2], [3.0, 4.0])
    >>> v.index([0, 1, 3, 5]).tolist()
    [0, 1, 1, 1]
    """

    gamma: float
    n_sites: int
    periodic: bool
    maxima: np.ndarray
    bottom: np.ndarray
    barrier: np.ndarray

    def index(self, positions) -> np.ndarray:
        """The valley (index into ``bottom`` and ``barrier``) of each position
        (unwrapped positions on a ring are folded onto it)."""
        k = np.searchsorted(self.maxima, np.asarray(positions) % self.n_sites, side="right")
        return k % self.maxima.size if self.periodic else k

    def ids(self, positions) -> np.ndarray:
        """A label of the valley of each unwrapped position, equal for two positions
        exactly when they lie in one valley without a surviving maximum between
        them: on a ring a walker that went once round lands in another copy of its
        valley (it crossed a maximum to get there)."""
        positions = np.asarray(positions)
        k = np.searchsorted(self.maxima, positions % self.n_sites, side="right")
        return k + self.maxima.size * (positions // self.n_sites) if self.periodic else k


def valleys(landscape: Landscape, gammas, decimation: Decimation | None = None):
    """The ``Valleys`` of ``landscape`` at each scale in ``gammas`` [epsilon]
    (nondecreasing), one after the other: a generator, so only one scale's valleys
    are held at a time. ``decimation`` (from ``decimate``) is built when not given.

    Examples
    --------
    >>> import landscape
    >>> ls = landscape.sinai(10_000, seed=1)
    >>> [v.bottom.size for v in valleys(ls, [0.0, 5.0, 20.0, 1e9])]
    [2510, 133, 10, 1]
    """
    gammas = np.asarray(gammas, dtype=np.float64).reshape(-1)
    if np.any(np.diff(gammas) < 0):
        raise ValueError(f"gammas must be nondecreasing, got {gammas.tolist()}")
    d = decimate(landscape) if decimation is None else decimation
    v, n, periodic = landscape.energy, landscape.n_sites, landscape.boundary == "periodic"
    ext = d.extrema
    beside = np.where(ext < n - 1, ext + 1, ext - 1) if not periodic else (ext + 1) % n
    is_max = v[ext] > v[beside]  # extrema are strict: one neighbour decides (an end site is a minimum)
    gone_min, gone_max = np.searchsorted(ext, d.removed_min), np.searchsorted(ext, d.removed_max)
    alive = np.ones(ext.size, dtype=bool)
    done = 0
    for g in gammas:
        upto = int(np.searchsorted(d.gamma, g, side="left"))  # every barrier below g is decimated
        alive[gone_min[done:upto]] = False
        alive[gone_max[done:upto]] = False
        done = upto
        maxima, minima = ext[alive & is_max], ext[alive & ~is_max]
        k = np.searchsorted(maxima, minima, side="right")  # the valley of each minimum
        if periodic:
            k %= maxima.size
            top = v[maxima]
            left, right = top[np.arange(maxima.size) - 1], top
        else:
            top = np.concatenate([[np.inf], v[maxima], [np.inf]])
            left, right = top[:-1], top[1:]
        bottom = np.empty(minima.size, dtype=np.int64)
        bottom[k] = minima
        yield Valleys(float(g), n, periodic, maxima, bottom, np.minimum(left, right) - v[bottom])


def valley_means(landscape: Landscape, p, gammas, decimation: Decimation | None = None):
    """Mean depth and barrier of the Gamma-valley holding a site drawn from ``p``: what
    the valley observables "valleys" average, for a site distribution (the exact engine).

    Parameters
    ----------
    landscape : landscape.Landscape
    p : array of float, shape (n_sites,) or (k, n_sites)
        Site weights (>= 0, normalised here), one row per scale.
    gammas : float or array of float, shape (k,)
        The scale of each row [epsilon], nondecreasing.
    decimation : Decimation, optional
        ``decimate(landscape)``, built when not given.

    Returns
    -------
    depth, barrier : ndarray of float, shape (k,) (0-d for a single row)
        ``sum_x p(x) (v_mean - V(bottom of x's valley))`` and ``sum_x p(x) barrier(x's
        valley)`` [epsilon] (inf when p puts weight on a valley with an infinite
        barrier, see ``Valleys``).

    Examples
    --------
    >>> from landscape import Landscape
    >>> ls = Landscape(energy=[0.0, 3.0, -1.0, 4.0, 2.0, 4.0])
    >>> depth, barrier = valley_means(ls, [0.5, 0, 0, 0, 0.5, 0], 2.5)
    >>> float(depth), float(barrier)
    (2.5, 3.5)
    """
    p = np.asarray(p, dtype=np.float64)
    rows = np.atleast_2d(p)
    gammas = np.broadcast_to(np.asarray(gammas, dtype=np.float64), rows.shape[:1])
    if rows.ndim != 2 or rows.shape[1] != landscape.n_sites:
        raise ValueError(f"p must have shape (n_sites,) or (k, n_sites) with n_sites = {landscape.n_sites}, "
                         f"got {p.shape}")
    if not np.all(rows >= 0) or not np.all(rows.sum(axis=1) > 0):
        raise ValueError("p must hold nonnegative weights with a positive sum in every row")
    rows = rows / rows.sum(axis=1, keepdims=True)
    sites = np.arange(landscape.n_sites)
    depth, barrier = np.empty(rows.shape[0]), np.empty(rows.shape[0])
    for j, v in enumerate(valleys(landscape, gammas, decimation)):
        k = v.index(sites)
        depth[j] = rows[j] @ (landscape.v_mean - landscape.energy[v.bottom[k]])
        b = v.barrier[k]
        finite = np.isfinite(b)
        barrier[j] = np.inf if np.any(rows[j][~finite] > 0) else rows[j][finite] @ b[finite]
    return (depth[0], barrier[0]) if p.ndim == 1 else (depth, barrier)


def aging_law(h):
    """The same-valley two-time overlap of Sinai diffusion (Fisher, Le Doussal, Monthus,
    PRE 59, 4795 (1999)): Pi(h) = h^-2 [5/3 - (2/3) exp(-(h - 1))], h = Gamma / Gamma' >= 1.

    >>> float(aging_law(1.0)), round(float(aging_law(2.0)), 4)
    (1.0, 0.3554)
    """
    h = np.asarray(h, dtype=np.float64)
    return h**-2 * (5 / 3 - 2 / 3 * np.exp(-(h - 1)))


def valley_observables(scene, ls: Landscape, unwrapped, sample_steps, log_t0: float = DEFAULT_LOG_T0,
                       decimation: Decimation | None = None):
    """The valley observables of ``scene`` ("valley_overlap", "valleys") from the
    walkers' unwrapped positions at the samples (rows); the scale of sample j is
    Gamma_j = T ln(t_j / t0), t_j = ``sample_steps[j]`` (0 up to t0). Returns the
    result variables and attrs (``valley_log_t0``).

    - ``valley_overlap`` (tap_w, tap): Pi(t', t), t' the steps of tap_w and t those
      of tap >= tap_w, the fraction of walkers whose position at t lies in the
      Gamma(t')-valley that holds their position at t' (they have not left the valley
      they occupied at the earlier time; unwrapped on a ring, so going once round
      counts as leaving). The earlier scale Gamma(t') is the right one: Pi(t', t') = 1
      exactly, and as t grows the walker's own valley at Gamma(t) swallows the
      Gamma(t') one, which it leaves with the h^-2 decay of ``aging_law``. NaN for
      tap < tap_w.
    - ``valley_depth``, ``valley_barrier`` (tap, walker): v_mean - V(bottom) and the
      barrier (``Valleys``) of the Gamma_j-valley holding the walker at sample j
      [epsilon]; ``valley_depth_mean``, ``valley_barrier_mean`` their means over the
      walkers (tap).
    - ``valley_scale`` (tap): Gamma_j [epsilon].
    """
    temperature = scene.protocol.stages()[0].temperature
    gammas = scale(temperature, sample_steps, log_t0)
    s = unwrapped.shape[0]
    data = {"valley_scale": (("tap",), gammas)}
    overlap = np.full((s, s), np.nan) if "valley_overlap" in scene.observables else None
    keep = "valleys" in scene.observables
    depth, barrier = (np.empty(unwrapped.shape), np.empty(unwrapped.shape)) if keep else (None, None)
    for j, v in enumerate(valleys(ls, gammas, decimation)):
        if overlap is not None:
            own = v.ids(unwrapped[j])
            for i in range(j, s):
                overlap[j, i] = np.mean(v.ids(unwrapped[i]) == own)
        if keep:
            k = v.index(unwrapped[j])
            depth[j] = ls.v_mean - ls.energy[v.bottom[k]]
            barrier[j] = v.barrier[k]
    if overlap is not None:
        data["valley_overlap"] = (("tap_w", "tap"), overlap)
    if keep:
        data.update(valley_depth=(("tap", "walker"), depth), valley_barrier=(("tap", "walker"), barrier),
                    valley_depth_mean=(("tap",), depth.mean(axis=1)),
                    valley_barrier_mean=(("tap",), barrier.mean(axis=1)))
    return data, {"valley_log_t0": log_t0}


def descend_sites(landscape: Landscape, sites, seed=0) -> np.ndarray:
    """The local minimum each site reaches by zero-temperature descent (unwrapped);
    a site on a local maximum goes left or right by a draw from ``seed``."""
    positions = np.array(sites, dtype=np.int64)
    state = np.empty((positions.size, 4), dtype=np.uint64)
    seed_walkers(child_key(as_seed_sequence(seed)), 0, state, 0, positions[:0])
    winding = np.zeros(positions.size, dtype=np.int64)
    descend_walkers(positions, winding, state, landscape.energy, landscape.boundary == "periodic")
    return positions + winding * landscape.n_sites


class RG(Engine):
    """Each walker at the bottom of its Gamma-valley, Gamma = T ln(t / t0): asymptotic,
    never chosen by "auto"."""

    name = "rg"
    observables = ("energy", "density") + POSITION_OBSERVABLES + VALLEY_OBSERVABLES
    asymptotic = True

    def refusal(self, scene):
        stages = scene.protocol.stages()
        if len(stages) != 1:
            return f"engine 'rg' needs one temperature (a Tapping protocol), got {len(stages)} stages"
        if stages[0].quench:
            return ("engine 'rg' cannot quench: its valleys are those of continuous exploration at one "
                    "temperature, and a zero-temperature relaxation after every tap changes the dynamics "
                    "(it stalls compaction); use 'exact' (means) or 'rejection_free' / 'metropolis'")
        return super().refusal(scene)

    def seconds(self, scene, ls):
        return ls.n_sites / SITES_PER_SECOND + scene.walkers * len(scene.sample_taps) / WALKER_SAMPLES_PER_SECOND

    def memory(self, scene) -> int:
        """Counted allocation by allocation: the decimation's peak (``decimation_memory``),
        or, if larger, what it keeps, the walkers' state and basins, their bottoms at every
        sample, then the larger of their energies (with a temporary) and what the position
        and valley observables build."""
        w, s = scene.walkers, len(scene.sample_taps)
        peak, kept = decimation_memory(scene)
        total = kept + w * (8 + 8 + 8 + 8 + 32) + 8 * w * s
        energies = 2 * 8 * w * s + (8 * w * s if scene.landscape.boundary == "periodic" else 0)
        return max(peak, total + max(energies, position_memory(scene) if keeps_positions(scene) else 0))

    def run(self, scene, ls, key, progress: bool, log_t0: float = DEFAULT_LOG_T0):
        stage = scene.protocol.stages()[0]
        decimation = decimate(ls)
        positions, state = initial_state(scene, key)
        start = positions.copy()
        winding = np.zeros(scene.walkers, dtype=np.int64)
        descend_walkers(positions, winding, state, ls.energy, ls.boundary == "periodic")
        basins = positions + winding * ls.n_sites
        sample_steps = [t * stage.steps_per_tap for t in scene.sample_taps]
        unwrapped = valley_bottoms(decimation, basins, scale(stage.temperature, sample_steps, log_t0))
        if scene.sample_taps[0] == 0:
            unwrapped[0] = start  # tap 0 is the initial state itself
        periodic = ls.boundary == "periodic"
        scaled = ls.energy[sites_of(unwrapped, ls.n_sites, periodic)] / ls.energy_scale
        data = energy_observables(scene, ls, scaled.mean(axis=1), scaled.var(axis=1))
        del scaled  # before the position observables build theirs
        attrs = {"rg_log_t0": log_t0}
        if keeps_positions(scene):
            data.update(position_observables(scene, start, unwrapped, periodic))
        if any(o in scene.observables for o in VALLEY_OBSERVABLES):
            valley_data, valley_attrs = valley_observables(scene, ls, unwrapped, sample_steps, log_t0, decimation)
            data.update(valley_data)
            attrs.update(valley_attrs)
        return data, sample_steps, attrs
