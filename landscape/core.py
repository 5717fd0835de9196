"""The ``Landscape`` type: a validated 1-D energy profile and its statistics."""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field

import numpy as np
import xarray as xr

from _mesocompaction.checks import as_float_array, check_choice

__all__ = ["Landscape", "BOUNDARIES", "ENERGY_UNITS"]

BOUNDARIES = ("reflecting", "periodic")
#: Landscape energies (and temperatures, T = tap amplitude) are in one unit, written so.
ENERGY_UNITS = "epsilon"


def _power_of_two_above(x: float) -> float:
    """The smallest power of two >= x (1 for x = 0), capped at 2**1023."""
    if x == 0.0:
        return 1.0
    return math.ldexp(1.0, min(math.frexp(x)[1], 1023))


@dataclass(frozen=True, eq=False, kw_only=True)
class Landscape:
    """A random energy landscape ``energy[i]`` on sites ``i = 0 .. n_sites - 1``.

    Parameters
    ----------
    energy : array_like
        1-D, finite, at least 2 sites [epsilon]. Stored as a read-only float64 copy.
    boundary : {"reflecting", "periodic"}
        "reflecting": a proposal past an end is rejected; "periodic": sites wrap.
    recipe : dict, optional
        How the landscape was made (generator name and parameters, seed entropy),
        recorded as provenance instead of the energies themselves. Set by the
        generators; leave it out for a hand-made landscape, which is then
        described by its size and a content hash.

    Examples
    --------
    >>> ls = Landscape(energy=[0.0, 2.0, 1.0, 3.0], boundary="periodic")
    >>> ls.n_sites, ls.v_min, ls.v_mean
    (4, 0.0, 1.5)
    >>> float(ls.density(1.5)), float(ls.density(0.0))
    (0.0, 1.0)
    """

    energy: np.ndarray
    boundary: str = "reflecting"
    recipe: dict | None = field(default=None, repr=False)

    def __post_init__(self):
        energy = as_float_array("energy", self.energy, min_size=2)
        object.__setattr__(self, "energy", energy)
        check_choice("boundary", self.boundary, BOUNDARIES)
        if self.recipe is not None and not isinstance(self.recipe, dict):
            raise TypeError(f"recipe must be a dict or None, got {type(self.recipe).__name__}")
        # Statistics are computed once (the energy is immutable), on energies scaled by a
        # power of two (exact), so sums of values near the float range never overflow.
        scale = _power_of_two_above(float(np.max(np.abs(energy))))
        object.__setattr__(self, "_scale", scale)
        object.__setattr__(self, "_v_min", float(energy.min()))
        object.__setattr__(self, "_v_mean", float(np.mean(energy / scale)) * scale)

    def __repr__(self):
        return (
            f"Landscape(n_sites={self.n_sites}, boundary={self.boundary!r}, "
            f"v_min={self.v_min:.6g}, v_mean={self.v_mean:.6g})"
        )

    @property
    def n_sites(self) -> int:
        """Number of sites."""
        return self.energy.size

    @property
    def v_min(self) -> float:
        """Lowest energy [epsilon]."""
        return self._v_min

    @property
    def v_mean(self) -> float:
        """Mean energy over sites [epsilon]: the mean energy of a uniform (loosest) start."""
        return self._v_mean

    @property
    def energy_scale(self) -> float:
        """A power of two of the size of the largest |energy| [epsilon]: dividing by it is
        exact and keeps every energy within [-2, 2], so sums and differences never overflow."""
        return self._scale

    @property
    def is_flat(self) -> bool:
        """True when every site has the same energy (the density is then undefined)."""
        return self._v_mean == self._v_min

    def density(self, energy):
        """Density ν = 1 - (E - v_min) / (v_mean - v_min) of a mean energy E [epsilon].

        ν = 0 for a uniform start (E = v_mean) and ν = 1 with every walker at the
        lowest site. Vectorised: works on scalars, numpy arrays and xarray objects
        (a DataArray keeps its dims and gets ``units``/``long_name``).
        """
        if self.is_flat:
            raise ValueError("density is undefined on a flat landscape (v_mean == v_min)")
        # nu = (v_mean - E) / (v_mean - v_min), in units of a power of two >= |V| so the
        # differences cannot overflow however large the energies are.
        s = self._scale
        nu = (self._v_mean / s - energy / s) / (self._v_mean / s - self._v_min / s)
        if isinstance(nu, xr.DataArray):
            nu.attrs = {"units": "1", "long_name": "packing density nu"}
        return nu

    def to_dataarray(self) -> xr.DataArray:
        """The energy profile as an ``xarray.DataArray`` over ``site``."""
        return xr.DataArray(
            self.energy,
            dims=("site",),
            coords={"site": ("site", np.arange(self.n_sites), {"units": "1", "long_name": "site index"})},
            name="landscape_energy",
            attrs={
                "units": ENERGY_UNITS,
                "long_name": "landscape energy",
                "boundary": self.boundary,
                "landscape": json.dumps(self.describe()),
            },
        )

    def describe(self) -> dict:
        """Provenance: the recipe if there is one, else size, boundary and a content hash."""
        if self.recipe is not None:
            return {**self.recipe, "boundary": self.boundary}
        digest = hashlib.sha256(np.ascontiguousarray(self.energy).tobytes()).hexdigest()
        return {"n_sites": self.n_sites, "boundary": self.boundary, "sha256": digest}
