"""Landscape recipes: a generator and its parameters, built anew for each realization.

A scene that asks for R independent landscape realizations holds a ``Recipe``
instead of one array; realization r is built with a seed derived from the
scene's seed and r, so adding realizations leaves the others unchanged.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass, field

from _mesocompaction.checks import check_choice, check_integer, check_memory
from .core import Landscape
from .generators import sinai
from .random_fields import gaussian_field, traps

__all__ = ["Recipe", "GENERATORS"]

#: Generators a recipe (or a scene file) can name.
GENERATORS = {"sinai": sinai, "traps": traps, "gaussian_field": gaussian_field}


@dataclass(frozen=True, kw_only=True, eq=False)
class Recipe:
    """How to make a landscape: ``generator`` (a name in ``GENERATORS``) and its
    parameters (everything but ``seed``).

    Parameters are checked at construction: names against the generator's
    signature, the size against memory, and every value by a trial build when
    the landscape is small (up to 1e5 sites, milliseconds); a larger recipe's
    values are checked by the generator when realization 0 is built, still
    before any walker moves.

    >>> r = Recipe(generator="sinai", params={"n_sites": 1000, "step": 0.5})
    >>> ls = r.build(seed=3)
    >>> ls.n_sites, ls.recipe["step"]
    (1000, 0.5)
    """

    generator: str
    params: dict = field(default_factory=dict)

    def __post_init__(self):
        check_choice("generator", self.generator, tuple(GENERATORS))
        if not isinstance(self.params, dict):
            raise TypeError(f"params must be a dict of the generator's parameters, got {type(self.params).__name__}")
        params = dict(self.params)
        if "seed" in params:
            raise ValueError("params must not hold a seed: each realization's seed derives from the scene's seed")
        signature = inspect.signature(GENERATORS[self.generator])
        try:
            signature.bind(**params)
        except TypeError as exc:
            raise ValueError(f"params of generator {self.generator!r}: {exc}") from None
        if "n_sites" not in params:
            raise ValueError(f"params of generator {self.generator!r} must give n_sites")
        n_sites = check_integer("params.n_sites", params["n_sites"], minimum=2)
        params["n_sites"] = n_sites  # 1e3 written as a float describes the same recipe as 1000
        check_memory(f"a {self.generator} landscape", 3 * 8 * n_sites)
        if n_sites <= 100_000:
            GENERATORS[self.generator](**params, seed=0)  # the generator checks every value
        object.__setattr__(self, "params", params)

    @property
    def n_sites(self) -> int:
        return self.params["n_sites"]

    @property
    def boundary(self) -> str:
        """The boundary of every realization: the parameter, else the generator's default."""
        default = inspect.signature(GENERATORS[self.generator]).parameters["boundary"].default
        return self.params.get("boundary", default)

    def build(self, seed) -> Landscape:
        """The landscape of this recipe for ``seed`` (int, SeedSequence or None)."""
        return GENERATORS[self.generator](**self.params, seed=seed)

    def describe(self) -> dict:
        return {"generator": self.generator, **self.params}
