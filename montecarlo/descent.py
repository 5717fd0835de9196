"""The zero-temperature descent's basins, and the acceptance of walkers at rest."""

from __future__ import annotations

import weakref

import numpy as np

from landscape import Landscape

from ._exact_kernels import descent_targets, move_probabilities

__all__ = ["basin_weights", "resting_acceptance", "acceptance_at_rest"]


#: basin_weights of each live landscape (immutable, so computed once: an engine choice and
#: the run that follows, or a scan's runs, share it; 0.1-0.2 s at 2^20 sites)
_BASINS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def basin_weights(ls: Landscape) -> np.ndarray:
    """The share of sites whose zero-temperature descent ends at each site (the local
    minima's basins; a local maximum counts half to each side). Read-only."""
    weights = _BASINS.get(ls)
    if weights is None:
        n = ls.n_sites
        via_left, via_right = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
        descent_targets(ls.energy, ls.boundary == "periodic", via_left, via_right)
        weights = (np.bincount(via_left, minlength=n) + np.bincount(via_right, minlength=n)) / (2.0 * n)
        weights.setflags(write=False)
        _BASINS[ls] = weights
    return weights


def resting_acceptance(scene, ls: Landscape) -> float:
    """The acceptance of a walker at rest: the chance that a proposal is accepted at the
    local minima where the descent from a uniform start ends (each weighted by its basin),
    averaged over all the protocol's steps. Walkers spend most steps near such minima, so
    this is the acceptance that decides what rejections cost (about ``exp(-step / T)``
    on a Sinai landscape, while the plain site average stays near 1/2 at any T)."""
    weighted, steps = 0.0, 0
    for stage in scene.protocol.stages():
        k = stage.taps * stage.steps_per_tap
        weighted += k * acceptance_at_rest(ls, stage.temperature)
        steps += k
    return weighted / steps


#: acceptance_at_rest of each live landscape, by temperature: every run plans with it
#: (``estimate_seconds``) and rejection_free sizes its kernel calls with it, so the plan and
#: the run, repeated runs, an engine choice, or a scan's runs at one temperature share it
#: (20 ms at 2^20 sites, 2.5 % of a rejection_free run of the throughput benchmark's scene)
_AT_REST: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def acceptance_at_rest(ls: Landscape, temperature: float) -> float:
    """The acceptance at rest of one temperature (see ``resting_acceptance``)."""
    by_temperature = _AT_REST.setdefault(ls, {})
    if temperature not in by_temperature:
        n = ls.n_sites
        left, right = np.empty(n), np.empty(n)
        move_probabilities(ls.energy, temperature, ls.boundary == "periodic", left, right)
        by_temperature[temperature] = float(basin_weights(ls) @ (left + right))
    return by_temperature[temperature]
