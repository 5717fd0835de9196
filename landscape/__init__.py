"""Random energy landscapes: data and seeded generators, no dynamics.

>>> import landscape
>>> ls = landscape.sinai(10_000, step=1.0, seed=7)
>>> ls.density(ls.v_mean)
0.0
"""

from _mesocompaction import __version__

from .core import BOUNDARIES, ENERGY_UNITS, Landscape
from .generators import INCREMENTS, sinai
from .random_fields import gaussian_field, traps
from .recipes import GENERATORS, Recipe

__all__ = ["Landscape", "Recipe", "GENERATORS", "sinai", "traps", "gaussian_field", "BOUNDARIES", "INCREMENTS", "ENERGY_UNITS", "__version__"]
