"""``montecarlo.run``: one scene, one engine, one Dataset.

Engines are objects behind one small interface (``_engine.Engine``: name, observables,
refusal, time and memory estimates, run); this module holds the registry, the choice of
engine "auto", and the checks every run passes before any work starts.
"""

from __future__ import annotations

import logging
import warnings
from typing import NamedTuple

import xarray as xr

from landscape import Landscape
from _mesocompaction.checks import check_choice, check_memory, check_real
from _mesocompaction.progress import progress_bar
from _mesocompaction.seeding import child_seed, walker_key

from . import exact
from .descent import resting_acceptance
from .exact import Exact
from .metropolis import Metropolis
from .rejection_free import RejectionFree
from .results import build_dataset, combine_realizations
from .rg import DEFAULT_LOG_T0, RG
from .scene import Scene

__all__ = ["run", "plan", "Plan", "ENGINES", "ENGINE_CHOICES", "choose_engine", "estimate_seconds", "resting_acceptance",
           "EXACT_BUDGET", "REJECTION_FREE_BELOW", "WARN_SECONDS"]

log = logging.getLogger(__name__)

#: Engines by name.
ENGINES = {engine.name: engine for engine in (Metropolis(), RejectionFree(), Exact(), RG())}
#: What ``engine=`` accepts: "auto" or an engine's name.
ENGINE_CHOICES = ("auto",) + tuple(ENGINES)

#: Acceptance at rest (``resting_acceptance``) below which "auto" samples with holding
#: times: the measured crossover of the two samplers' wall times on a Sinai landscape
#: (``benchmarks/throughput.py``, 2 threads: rejection_free 1.69x metropolis at an
#: acceptance of 0.118, 0.92x at 0.223; log-interpolated, equal near 0.2).
REJECTION_FREE_BELOW = 0.2
#: Largest exact propagation (site-updates) "auto" chooses: about 10 s of contour solves
#: (4e7 site-updates/s measured on 2^20 sites), 2 s of quenched taps.
EXACT_BUDGET = 4 * 10**8
#: A run estimated to take longer than this [s] warns before it starts.
WARN_SECONDS = 600.0


def _first_landscape(scene: Scene) -> Landscape:
    """The scene's landscape, or its recipe's first realization."""
    if isinstance(scene.landscape, Landscape):
        return scene.landscape
    return scene.landscape.build(child_seed(scene.seed, "landscape", 0))


def choose_engine(scene: Scene, ls: Landscape | None = None) -> tuple[str, str]:
    """The engine "auto" runs for ``scene``, and why (see ``run``)."""
    means_only = all(o in ENGINES["exact"].observables for o in scene.observables)
    work = exact.cost(scene, ls)
    if means_only and work <= EXACT_BUDGET:
        return "exact", (f"only ensemble means asked and the master equation costs {work:.2g} site-updates "
                         f"(<= {EXACT_BUDGET:.0e}): no sampling noise")
    why_not = (f"observables {[o for o in scene.observables if o not in ENGINES['exact'].observables]} need "
               f"sampling" if not means_only
               else f"the master equation would cost {work:.2g} site-updates (> {EXACT_BUDGET:.0e})")
    acceptance = resting_acceptance(scene, _first_landscape(scene) if ls is None else ls)
    if acceptance < REJECTION_FREE_BELOW:
        return "rejection_free", (f"{why_not}; acceptance at rest {acceptance:.3g} < {REJECTION_FREE_BELOW}: "
                                  f"holding times skip the rejected proposals")
    return "metropolis", f"{why_not}; acceptance at rest {acceptance:.3g} >= {REJECTION_FREE_BELOW}"


def estimate_seconds(scene: Scene, engine: str, ls: Landscape | None = None) -> float:
    """Estimated wall time [s] of ``run(scene, engine=engine)`` on 2 threads, from rates
    measured on a 2-core machine (each engine's module names its rates and their source):
    a guide to within a factor of about 2, not a promise."""
    ls = _first_landscape(scene) if ls is None else ls
    return ENGINES[engine].seconds(scene, ls) * scene.realizations


def _advice(scene: Scene, ls: Landscape, engine: str) -> str:
    """Which engine that solves the chain exactly runs ``scene`` fastest, for a message."""
    able = [e.name for e in ENGINES.values() if not e.asymptotic and e.refusal(scene) is None]
    times = {name: estimate_seconds(scene, name, ls) for name in able}
    best = min(times, key=times.get)
    if best == engine:
        return f"no engine is faster: {', '.join(f'{n!r} about {_duration(t)}' for n, t in times.items())}"
    return f"the fastest engine for it is {best!r}, about {_duration(times[best])}"


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.3g} s"
    if seconds < 7200:
        return f"{seconds / 60:.3g} min"
    return f"{seconds / 3600:.3g} h"


class Plan(NamedTuple):
    """What ``run`` will do with a scene, decided before any work (see ``plan``)."""

    engine: str            #: the engine that runs (what "auto" chose)
    reason: str | None     #: why "auto" chose it; None when the engine was named
    seconds: float         #: estimated wall time [s] on 2 threads (``estimate_seconds``)
    memory: int            #: estimated peak memory [bytes] per landscape (the engine's ``memory``)
    options: dict          #: the engine's options (``log_t0`` for "rg")
    landscape: Landscape   #: the scene's landscape, or its recipe's first realization


def plan(scene: Scene, *, engine: str = "metropolis", log_t0: float | None = None,
         max_seconds: float | None = None) -> Plan:
    """Check a run of ``scene`` with ``engine`` and return its ``Plan``, or raise before
    any work: a ``ValueError`` names an engine that cannot run the scene and why, a run
    beyond the memory available, or one estimated beyond ``max_seconds`` [s] (with the
    fastest engine for the scene). ``run`` calls it first; ``scan`` calls it for every
    point before the first starts.

    >>> import landscape, montecarlo
    >>> scene = montecarlo.Scene(landscape=landscape.sinai(1000, seed=1), walkers=1000,
    ...                          protocol=montecarlo.Tapping(temperature=1.0, taps=100), seed=3)
    >>> p = montecarlo.plan(scene, engine="auto")
    >>> p.engine, p.seconds < 1
    ('exact', True)
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a montecarlo.Scene, got {type(scene).__name__}")
    check_choice("engine", engine, ENGINE_CHOICES)
    if max_seconds is not None:
        max_seconds = check_real("max_seconds", max_seconds, positive=True)
    options = {}
    if engine == "rg":
        options["log_t0"] = DEFAULT_LOG_T0 if log_t0 is None else check_real("log_t0", log_t0)
    elif log_t0 is not None:
        raise ValueError(f"log_t0 is an option of engine 'rg' only, not of {engine!r}")
    first = _first_landscape(scene)
    reason = None
    if engine == "auto":
        engine, reason = choose_engine(scene, first)
        log.info("engine 'auto' chose %r: %s", engine, reason)
    chosen = ENGINES[engine]
    refusal = chosen.refusal(scene)
    if refusal is not None:
        raise ValueError(refusal)
    memory = chosen.memory(scene)
    check_memory(f"engine {engine!r} on this scene", memory)
    seconds = estimate_seconds(scene, engine, first)
    if max_seconds is not None and seconds > max_seconds:
        raise ValueError(f"engine {engine!r} would take about {_duration(seconds)} on this scene, beyond "
                         f"max_seconds={max_seconds:g}; {_advice(scene, first, engine)}")
    return Plan(engine, reason, seconds, memory, options, first)


def run(scene: Scene, *, engine: str = "metropolis", progress: bool | None = None,
        log_t0: float | None = None, max_seconds: float | None = None) -> xr.Dataset:
    """Run ``scene`` with ``engine`` and return the observables as an ``xarray.Dataset``.

    Parameters
    ----------
    scene : Scene
    engine : str
        "auto" or one of ``ENGINES``, which all obey the chain of ``docs/model.md``:

        - "metropolis" samples the chain step by step;
        - "rejection_free" samples the same chain exactly by drawing, at each
          visit, the geometric number of steps before the walker moves and the
          direction of the move: far faster when acceptance is low (cold
          scenes), slower when most proposals are accepted;
        - "exact" propagates the site distribution (the master equation, see
          ``montecarlo.exact``): energy, density and occupation with no sampling
          noise, at a cost independent of the number of steps (with a quench,
          by the rest-to-rest chain: one tap a Markov matrix over the rest sites,
          raised to the number of taps);
        - "rg" puts every walker at the bottom of its renormalised valley at
          Gamma = T ln(t / t0) (asymptotic, Gamma >> step, T; cost independent of
          t; see ``montecarlo.rg``);
        - "auto" runs the cheapest engine that is exact for the request:
          "exact" when only energy, density or occupation are asked and the
          propagation costs at most ``EXACT_BUDGET`` site-updates, else
          "rejection_free" when the acceptance at rest (``resting_acceptance``)
          is below ``REJECTION_FREE_BELOW``, else "metropolis". Never "rg" (it is
          asymptotic). The choice and the reason are in the attrs
          ``engine`` and ``engine_reason``.
    progress : bool or None
        Show a progress bar with the time remaining (tqdm, if installed); None shows
        one when the run is estimated to take a second or more.
    log_t0 : float, optional
        ln t0 for engine "rg" (default ``rg.DEFAULT_LOG_T0`` = 4.0, calibrated
        against Metropolis at T = step = 1).
    max_seconds : float, optional
        Refuse (``ValueError``, before any work) a run estimated to take longer
        [s], naming the fastest engine for the scene. Every run is estimated
        (``estimate_seconds``) and one above ``WARN_SECONDS`` (10 min) warns.

    Raises
    ------
    ValueError
        An engine that cannot run the scene (e.g. "rg" with a quench, "exact"
        with per-walker observables), a run beyond the memory available or
        beyond ``max_seconds``.

    Returns
    -------
    xarray.Dataset
        Coordinate ``tap`` (the sampled taps, 0 = initial state) and ``step``;
        ``energy``/``energy_var``, ``density``/``density_var`` over ``tap``, and
        ``positions`` over ``(tap, walker)``, as requested. Attrs record the
        engine, seed entropy and the scene as JSON.

    Examples
    --------
    >>> import landscape, montecarlo
    >>> scene = montecarlo.Scene(landscape=landscape.sinai(1000, seed=1), walkers=1000,
    ...                          protocol=montecarlo.Tapping(temperature=1.0, taps=100), seed=3)
    >>> ds = montecarlo.run(scene)
    >>> ds.density.dims, ds.attrs["engine"]
    (('tap',), 'metropolis')
    >>> montecarlo.run(scene, engine="auto").attrs["engine"]
    'exact'
    """
    chosen = plan(scene, engine=engine, log_t0=log_t0, max_seconds=max_seconds)
    engine, first, options = chosen.engine, chosen.landscape, chosen.options
    if chosen.seconds > WARN_SECONDS:
        warnings.warn(f"engine {engine!r} will take about {_duration(chosen.seconds)} on this scene "
                      f"({_advice(scene, first, engine)}); pass max_seconds= to refuse such runs",
                      RuntimeWarning, stacklevel=2)
    if progress is None:
        progress = chosen.seconds >= 1.0
    log.debug("running %s with engine %s", scene, engine)
    if isinstance(scene.landscape, Landscape):
        ds = _run_on(scene, first, walker_key(scene.seed), engine, bool(progress), options)
    else:
        datasets = []
        with progress_bar(scene.realizations, "realizations", bool(progress) and scene.realizations > 1,
                          unit="landscape") as bar:
            for r in range(scene.realizations):
                ls = first if r == 0 else scene.landscape.build(child_seed(scene.seed, "landscape", r))
                datasets.append(_run_on(scene, ls, walker_key(scene.seed, r), engine, bool(progress), options))
                bar.update()
        ds = combine_realizations(datasets)
    if chosen.reason is not None:
        ds.attrs.update(engine_requested="auto", engine_reason=chosen.reason)
    return ds


def _run_on(scene, ls, key, engine, progress, options=None):
    data, sample_steps, attrs = ENGINES[engine].run(scene, ls, key, progress, **(options or {}))
    return build_dataset(scene, ls, engine=engine, sample_steps=sample_steps, data=data, extra_attrs=attrs)
