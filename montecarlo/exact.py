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
temperature stage, so errors never accumulate from sample to sample.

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

With ``quench=True`` a tap is not a power of one tridiagonal matrix: the engine then
propagates tap by tap (``steps_per_tap`` steps and the quench's descent map), exact but
with a cost that grows with the number of taps; runs that would exceed
``QUENCH_BUDGET`` site-updates are refused before they start.
"""

from __future__ import annotations

import numba
import numpy as np

from _mesocompaction.progress import progress_bar

from . import _exact_kernels as kernels
from ._engine import Engine, energy_observables
from .schedules import segments

__all__ = ["Exact", "Propagator", "DIRECT_STEPS", "QUENCH_BUDGET", "METHOD", "cost", "propagation_cost",
           "SITE_UPDATES_PER_SECOND", "QUENCHED_SITE_UPDATES_PER_SECOND"]

#: Recorded in the result's attrs.
METHOD = ("direct steps below 32 steps, else Talbot contour integral (24 nodes) of p Q^m, Q = P^2; "
          "quenched taps tap by tap")

#: Below this many steps the distribution is stepped directly (the contour needs m >= 16).
DIRECT_STEPS = 32
#: Largest tap-by-tap quench propagation (site-updates) the engine starts: about 8 min
#: at the 2.1e8 site-updates/s measured on 1e4 sites.
QUENCH_BUDGET = 10**11
#: Measured on 2 threads of a 2-core machine: contour solves (2^20 sites,
#: ``benchmarks/time_vs_error.py``) and quenched taps (1e4 sites).
SITE_UPDATES_PER_SECOND = 4e7
QUENCHED_SITE_UPDATES_PER_SECOND = 2.1e8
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
        out = np.empty_like(p)
        if p.size == 1:  # one site: nothing ever moves
            out[:] = p
        elif steps < DIRECT_STEPS:
            kernels.step_distribution(p, self.left, self.right, self.periodic, steps, out)
        else:
            if steps % 2:
                kernels.step_distribution(p, self.left, self.right, self.periodic, 1, out)
                p = out.copy()
            kernels.contour_distribution(p, self.left, self.right, self.periodic, steps // 2, out)
            np.maximum(out, 0.0, out=out)  # rounding-level negatives (see the module docs)
        return out

    def quenched_taps(self, p: np.ndarray, taps: int, steps_per_tap: int) -> np.ndarray:
        """``p (P^steps_per_tap R)^taps`` with R the zero-temperature descent."""
        if self._descent is None:
            n = p.size
            self._descent = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
            kernels.descent_targets(self._energy, self.periodic, *self._descent)
        out = np.empty_like(p)
        kernels.quenched_taps(p, self.left, self.right, self.periodic, steps_per_tap, *self._descent, taps, out)
        return out


def propagation_cost(landscape) -> int:  # a Landscape or a Recipe
    """Site-updates of one contour propagation: two solves per node (four on a ring)."""
    solves = 4 if landscape.boundary == "periodic" else 2
    return (kernels.TALBOT_NODES // 2) * solves * landscape.n_sites


def cost(scene) -> int:
    """Site-updates the exact engine does for ``scene`` (per landscape; an upper bound)."""
    landscape, total = scene.landscape, 0
    for stage in scene.protocol.stages():
        if stage.quench:
            total += stage.taps * (stage.steps_per_tap + 1) * landscape.n_sites
        else:
            total += (len(scene.sample_taps) + 1) * propagation_cost(landscape)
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


class Exact(Engine):
    """The master equation: ensemble means with no sampling noise."""

    name = "exact"
    observables = ("energy", "density", "occupation")

    def refusal(self, scene):
        extra = [o for o in scene.observables if o not in self.observables]
        if extra:
            return (f"engine 'exact' returns ensemble means only ({', '.join(self.observables)}); "
                    f"observables {extra} need a sampling engine ('metropolis' or 'rejection_free')")
        work = cost(scene)
        if any(stage.quench for stage in scene.protocol.stages()) and work > QUENCH_BUDGET:
            return (f"engine 'exact' propagates a quenched protocol tap by tap: this scene needs {work:.2g} "
                    f"site-updates, beyond {QUENCH_BUDGET:.0e}; use 'rejection_free' or fewer taps")
        return None

    def seconds(self, scene, ls):
        total = 0.0
        for stage in scene.protocol.stages():
            if stage.quench:
                total += stage.taps * (stage.steps_per_tap + 1) * ls.n_sites / QUENCHED_SITE_UPDATES_PER_SECOND
            else:
                total += (len(scene.sample_taps) + 1) * propagation_cost(ls) / SITE_UPDATES_PER_SECOND
        return total

    def memory(self, scene) -> int:
        """Counted allocation by allocation: the start and current distributions, the
        scaled energies, the move probabilities and a temporary (6 floats per site), then
        the largest of what the stages need: the contour's per-node sums (12 floats per
        site) and the complex work vectors of the node each thread solves (4 per site, 6
        on a ring); direct steps' two buffers; a quench's descent map and buffers (4 per
        site); and the recorded occupation."""
        n, s = scene.n_sites, len(scene.sample_taps)
        parts = [0]
        for stage in scene.protocol.stages():
            if stage.quench:
                parts.append(4 * 8)
            elif stage.taps * stage.steps_per_tap >= DIRECT_STEPS:
                work = 6 if scene.landscape.boundary == "periodic" else 4
                parts.append((kernels.TALBOT_NODES // 2) * 8 + numba.get_num_threads() * work * 16)
            else:
                parts.append(2 * 8)
        occupation = 8 * n * s if "occupation" in scene.observables else 0
        return (6 * 8 + max(parts)) * n + occupation

    def run(self, scene, ls, key, progress: bool):
        n = ls.n_sites
        scaled = ls.energy / ls.energy_scale
        plan, sample_steps = segments(scene)
        n_samples = len(scene.sample_taps)
        mean, var = np.empty(n_samples), np.empty(n_samples)
        occupation = np.empty((n_samples, n)) if "occupation" in scene.observables else None
        p = _start_distribution(scene, n)
        with progress_bar(cost(scene), "exact", progress, unit="site-update") as bar:
            for stage, taps, record in plan:
                chain = Propagator(ls, stage.temperature)
                stage_start, done = p, 0
                for n_taps, r in zip(taps, record):
                    done += n_taps
                    if stage.quench:  # tap by tap, from the previous segment, in ~0.1 s pieces
                        per_tap = (stage.steps_per_tap + 1) * n
                        piece = max(1, _CHUNK_SITE_UPDATES // per_tap)
                        for first in range(0, n_taps, piece):
                            p = chain.quenched_taps(p, min(piece, n_taps - first), stage.steps_per_tap)
                            bar.update(min(piece, n_taps - first) * per_tap)
                    else:  # from the stage's start: errors do not pile up over samples
                        p = chain.steps(stage_start, done * stage.steps_per_tap)
                        bar.update(propagation_cost(ls))
                    if r >= 0:
                        total = p.sum()
                        mean[r] = p @ scaled / total
                        var[r] = p @ (scaled - mean[r]) ** 2 / total
                        if occupation is not None:
                            occupation[r] = scene.walkers * p / total
        data = energy_observables(scene, ls, mean, var)
        if occupation is not None:
            data["occupation"] = (("tap", "site"), occupation)
        return data, sample_steps, {"exact_method": METHOD}
