"""Walkers on random energy landscapes: scenes, protocols, engines, results.

>>> import landscape, montecarlo
>>> scene = montecarlo.Scene(
...     landscape=landscape.sinai(10_000, seed=1),
...     walkers=1_000,
...     protocol=montecarlo.Tapping(temperature=1.0, taps=10_000),
...     samples=20,
...     seed=42,
... )
>>> ds = montecarlo.run(scene, engine="metropolis")
>>> ds.sizes["tap"]
20
"""

from landscape import __version__

from . import datasets, fit, plotting
from .engines import ENGINES, Plan, plan, run
from .protocols import PROTOCOLS, Annealing, Jump, Schedule, Stage, Tapping
from .scans import SCAN_FIELDS, scan
from .scene import OBSERVABLES, Scene
from .schedules import DEFAULT_SAMPLES, log_spaced_taps

__all__ = [
    "Scene", "Tapping", "Annealing", "Jump", "Schedule", "Stage", "run", "plan", "Plan", "scan", "plotting", "fit", "datasets", "ENGINES", "SCAN_FIELDS", "OBSERVABLES", "PROTOCOLS",
    "DEFAULT_SAMPLES", "log_spaced_taps", "__version__",
]
