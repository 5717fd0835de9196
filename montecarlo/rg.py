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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from landscape import Landscape
from _mesocompaction.seeding import as_seed_sequence, child_key

from . import _rg_kernels as kernels
from ._engine import (POSITION_OBSERVABLES, Engine, energy_observables, initial_state, keeps_positions,
                      position_memory, position_observables, sites_of)
from ._random import seed_walkers
from ._sampling_kernels import descend_walkers

__all__ = ["RG", "Decimation", "decimate", "descend_sites", "valley_bottoms", "extrema_at", "DEFAULT_LOG_T0",
           "scale", "SITES_PER_SECOND", "WALKER_SAMPLES_PER_SECOND"]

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


def _check(landscape: Landscape):
    if not isinstance(landscape, Landscape):
        raise TypeError(f"landscape must be a landscape.Landscape, got {type(landscape).__name__}")
    v = landscape.energy
    steps = np.diff(np.append(v, v[0])) if landscape.boundary == "periodic" else np.diff(v)
    flat = np.flatnonzero(steps == 0)
    if flat.size:
        raise ValueError(f"the RG needs no equal neighbouring energies; sites {flat[0]} and "
                         f"{(flat[0] + 1) % v.size} have energy {v[flat[0]]}")


def decimate(landscape: Landscape) -> Decimation:
    """Run the decimation of ``landscape`` to the end (one minimum left).

    >>> import landscape
    >>> d = decimate(landscape.sinai(10_000, seed=1))
    >>> bool(np.all(np.diff(d.gamma) >= 0))
    True
    """
    _check(landscape)
    periodic = landscape.boundary == "periodic"
    ext = kernels.extrema(landscape.energy, periodic)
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
                        decimation.shift, basins, gammas, out)
    return out


def scale(temperature: float, steps, log_t0: float = DEFAULT_LOG_T0) -> np.ndarray:
    """Gamma = T (ln t - ln t0) for step counts ``steps`` (0 where t <= t0)."""
    t = np.asarray(steps, dtype=np.float64)
    with np.errstate(divide="ignore"):
        g = temperature * (np.log(t) - log_t0)
    return np.where(t > 0, np.maximum(g, 0.0), 0.0)


def descend_sites(landscape: Landscape, sites, seed=0) -> np.ndarray:
    """The local minimum each site reaches by zero-temperature descent (unwrapped);
    a site on a local maximum goes left or right by a draw from ``seed``."""
    positions = np.array(sites, dtype=np.int64)
    state = np.empty((positions.size, 4), dtype=np.uint64)
    seed_walkers(child_key(as_seed_sequence(seed)), 0, state)
    winding = np.zeros(positions.size, dtype=np.int64)
    descend_walkers(positions, winding, state, landscape.energy, landscape.boundary == "periodic")
    return positions + winding * landscape.n_sites


class RG(Engine):
    """Each walker at the bottom of its Gamma-valley, Gamma = T ln(t / t0): asymptotic,
    never chosen by "auto"."""

    name = "rg"
    observables = ("energy", "density") + POSITION_OBSERVABLES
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
        """Counted allocation by allocation: the decimation (35 bytes per site between
        walls, where one pass suffices; 61 on a ring, with its heap), the walkers' state and
        basins, their bottoms at every sample, then the larger of their energies (with a
        temporary) and what the position observables build."""
        n, w, s = scene.n_sites, scene.walkers, len(scene.sample_taps)
        decimation = (61 if scene.landscape.boundary == "periodic" else 35) * n
        total = decimation + w * (8 + 8 + 8 + 8 + 32) + 8 * w * s
        energies = 2 * 8 * w * s + (8 * w * s if scene.landscape.boundary == "periodic" else 0)
        return total + max(energies, position_memory(scene) if keeps_positions(scene) else 0)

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
        if keeps_positions(scene):
            data.update(position_observables(scene, start, unwrapped, periodic))
        return data, sample_steps, {"rg_log_t0": log_t0}
