"""The ``Scene``: everything a run needs and nothing more."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, replace

import numpy as np

from landscape import Landscape, Recipe
from _mesocompaction.checks import check_integer
from _mesocompaction.seeding import as_seed_sequence, seed_entropy

from ._engine import VALLEY_OBSERVABLES
from .protocols import Tapping
from .rg import flat_bond
from .schedules import sample_taps

__all__ = ["Scene", "OBSERVABLES"]

#: Observables a scene can ask for, and the variables each one adds to the result.
OBSERVABLES = {
    "energy": ("energy", "energy_var"),
    "density": ("density", "density_var"),
    "positions": ("positions",),
    "msd": ("msd",),
    "mad": ("mad",),
    "two_time": ("two_time_msd", "two_time_overlap"),
    "occupation": ("occupation",),
    "valley_overlap": ("valley_overlap", "valley_scale"),
    "valleys": ("valley_depth", "valley_barrier", "valley_depth_mean", "valley_barrier_mean", "valley_scale"),
}
@dataclass(frozen=True, kw_only=True, eq=False)
class Scene:
    """A Monte Carlo scene: landscape, walkers, protocol, observables, samples, seed.

    Parameters
    ----------
    landscape : landscape.Landscape or landscape.Recipe
        The energy landscape the walkers explore, or a recipe (generator and
        parameters) from which ``realizations`` independent landscapes are built.
    walkers : int
        Number of independent walkers, >= 1.
    protocol : Tapping, Annealing, Jump or Schedule
        The schedule of temperatures [epsilon] and taps.
    start : "uniform", int or array of int
        "uniform": every walker's site drawn uniformly and independently (the
        loosest packing, E = v_mean on average); an int: every walker starts on
        that site; an array of ``walkers`` sites: one per walker.
    observables : sequence of str
        Any of ``OBSERVABLES``: "energy" and "density" (mean and variance over
        walkers), "positions" (per walker), "msd" and "mad" (mean squared and
        mean absolute displacement from the start, unwrapped on a ring),
        "two_time" (between every pair of samples: mean squared displacement
        and the overlap, the fraction of walkers on the same site at both),
        "occupation" (walkers per site), and of the renormalised valleys at the
        scale Gamma = T ln(t / t0) of each sample (t its steps, ln t0 =
        ``rg.DEFAULT_LOG_T0`` or engine "rg"'s ``log_t0``, recorded as the attr
        ``valley_log_t0``; see ``rg.valley_observables``): "valley_overlap" (between
        every pair of samples, the fraction of walkers still in the valley of the
        earlier one) and "valleys" (per walker the depth and barrier of its valley,
        and their means). Only these are computed. The valley observables need one
        temperature stage (a Tapping protocol: the scale is ambiguous across
        stages) and no equal neighbouring energies (the valleys' extrema are
        undefined there; a recipe's realizations are checked when each is run,
        before its walkers move). With a quench they are measured at the same
        scale, though the RG's laws do not hold there.
    samples : int, sequence of int or None
        An int n: n distinct log-spaced taps including 0 and the last; a
        sequence: those taps (0 = the initial state); None: the protocol's
        default (the end of each stage for Annealing and Schedule, log-spaced
        around the jump for Jump) or 50 log-spaced taps.
    seed : int, numpy.random.SeedSequence or None
        None draws fresh entropy now, recorded in the scene, so a scene always
        reruns identically.
    realizations : int
        Independent landscape realizations (needs a ``Recipe``); results gain a
        ``realization`` dimension and quenched averages. Realization r's landscape
        and walkers derive from the seed and r alone.

    Examples
    --------
    >>> import landscape
    >>> scene = Scene(landscape=landscape.sinai(1000, seed=1), walkers=100,
    ...               protocol=Tapping(temperature=1.0, taps=1000), samples=5, seed=2)
    >>> scene.sample_taps
    (0, 1, 10, 100, 1000)
    """

    landscape: Landscape
    walkers: int
    protocol: Tapping
    start: object = "uniform"
    observables: tuple = ("density", "energy")
    samples: object = None
    seed: object = None
    realizations: int = 1

    def __post_init__(self):
        if not isinstance(self.landscape, (Landscape, Recipe)):
            raise TypeError(
                f"landscape must be a landscape.Landscape or landscape.Recipe, got {type(self.landscape).__name__}")
        realizations = check_integer("realizations", self.realizations, minimum=1)
        if realizations > 1 and not isinstance(self.landscape, Recipe):
            raise ValueError(f"realizations must be 1 for a fixed Landscape (give a landscape.Recipe), got {realizations}")
        object.__setattr__(self, "realizations", realizations)
        walkers = check_integer("walkers", self.walkers, minimum=1)
        object.__setattr__(self, "walkers", walkers)
        if not hasattr(self.protocol, "stages"):
            raise TypeError(f"protocol must be a protocol object such as Tapping, got {type(self.protocol).__name__}")
        total_steps = sum(s.taps * s.steps_per_tap for s in self.protocol.stages())
        if total_steps > np.iinfo(np.int64).max:
            raise ValueError(f"protocol: the total number of steps must fit in 64 bits (<= 9.2e18), got {total_steps:.3g}")
        object.__setattr__(self, "start", self._check_start(self.start, walkers))
        object.__setattr__(self, "observables", self._check_observables(self.observables))
        if isinstance(self.landscape, Landscape) and self.landscape.is_flat and "density" in self.observables:
            raise ValueError("observables: 'density' is undefined on a flat landscape (v_mean == v_min)")
        self._check_valleys()
        object.__setattr__(self, "_sample_taps", sample_taps(self.samples, self.protocol.total_taps,
                                                               self.protocol.default_samples()))
        object.__setattr__(self, "seed", as_seed_sequence(self.seed))

    def _check_start(self, start, walkers):
        n = self.n_sites
        if isinstance(start, str):
            if start != "uniform":
                raise ValueError(f"start must be 'uniform', a site or an array of sites, got {start!r}")
            return start
        if isinstance(start, (int, np.integer)) and not isinstance(start, bool):
            if not 0 <= start < n:
                raise ValueError(f"start must be a site in 0..{n - 1}, got {start}")
            return int(start)
        sites = np.asarray(start)
        if sites.dtype.kind not in "iu":
            raise TypeError(f"start must be 'uniform', an int site or an array of int sites, got dtype {sites.dtype}")
        if sites.shape != (walkers,):
            raise ValueError(f"start must hold one site per walker, shape ({walkers},), got shape {sites.shape}")
        outside = (sites < 0) | (sites >= n)
        if outside.any():
            raise ValueError(f"start must hold sites in 0..{n - 1}, got {sites[outside][:5].tolist()}")
        sites = sites.astype(np.int64)
        sites.setflags(write=False)
        return sites

    @staticmethod
    def _check_observables(observables):
        if isinstance(observables, str):
            observables = (observables,)
        try:
            observables = tuple(observables)
        except TypeError:  # a number: say which field, not "object is not iterable"
            raise TypeError(f"observables must be a name or a list of names, got {observables!r} "
                            f"({type(observables).__name__})") from None
        valid = ", ".join(repr(o) for o in OBSERVABLES)
        for o in observables:
            if o not in OBSERVABLES:
                raise ValueError(f"observables must be among {valid}, got {o!r}")
        if not observables:
            raise ValueError(f"observables must name at least one of {valid}")
        return tuple(dict.fromkeys(observables))

    def _check_valleys(self):
        asked = [o for o in self.observables if o in VALLEY_OBSERVABLES]
        if not asked:
            return
        stages = self.protocol.stages()
        if len(stages) != 1:
            raise ValueError(f"observables: {asked[0]!r} needs a protocol with one temperature stage (Tapping), "
                             f"got {len(stages)} stages: its valleys are at the scale Gamma = T ln(t / t0), "
                             f"which has no single T across stages")
        if isinstance(self.landscape, Landscape):
            flat = flat_bond(self.landscape)
            if flat is not None:
                raise ValueError(f"observables: {asked[0]!r} needs a landscape with no equal neighbouring "
                                 f"energies (the extrema bounding its valleys are undefined there); {flat}")

    @property
    def sample_taps(self) -> tuple[int, ...]:
        """The sampled taps, sorted (0 = the initial state)."""
        return self._sample_taps

    @property
    def n_sites(self) -> int:
        """Sites of the landscape (of every realization of a recipe)."""
        return self.landscape.n_sites

    def replace(self, **changes) -> "Scene":
        """A copy with some fields changed, validated again."""
        return replace(self, **changes)

    def to_dict(self) -> dict:
        """The scene's parameters (the landscape by recipe or content hash), JSON-ready."""
        if isinstance(self.start, np.ndarray):
            start = {"sites_sha256": hashlib.sha256(self.start.tobytes()).hexdigest()}
        else:
            start = self.start
        return {
            "landscape": self.landscape.describe(),
            "walkers": self.walkers,
            "protocol": self.protocol.to_dict(),
            "start": start,
            "observables": list(self.observables),
            "samples": list(self._sample_taps),
            "seed_entropy": seed_entropy(self.seed),
            "realizations": self.realizations,
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict())
