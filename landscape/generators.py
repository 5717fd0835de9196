"""Seeded generators of random energy landscapes."""

from __future__ import annotations

import numpy as np

from _mesocompaction.checks import check_choice, check_integer, check_memory, check_real
from .core import BOUNDARIES, Landscape
from _mesocompaction.seeding import as_seed_sequence, seed_entropy

__all__ = ["sinai", "INCREMENTS"]

INCREMENTS = ("gaussian", "binary")


def sinai(
    n_sites: int,
    step: float = 1.0,
    drift: float = 0.0,
    boundary: str = "reflecting",
    increments: str = "gaussian",
    seed=None,
) -> Landscape:
    """A Sinai (Brownian) potential: a random walk in energy along the sites.

    ``V[0] = 0`` and ``V[i+1] = V[i] + xi_i`` with independent increments

    - ``increments="gaussian"``: ``xi ~ N(-drift, step**2)``;
    - ``increments="binary"``: ``xi = -step`` with probability ``(1 + drift/step)/2``,
      else ``+step`` (exactly ``±step``, mean ``-drift``; needs ``|drift| <= step``).

    Sign convention: a positive ``drift`` tilts the potential *downwards* to the
    right (mean increment ``-drift``), so walkers drift towards larger sites.
    With ``boundary="periodic"`` the last site is joined to the first as it
    stands (no bridge), so for ``drift != 0`` the ring carries one large step.

    Parameters
    ----------
    n_sites : int
        Number of sites, at least 2.
    step : float
        Standard deviation (gaussian) or size (binary) of the increments [epsilon], > 0.
    drift : float
        Minus the mean increment [epsilon per site].
    boundary : {"reflecting", "periodic"}
    increments : {"gaussian", "binary"}
    seed : int, numpy.random.SeedSequence or None

    Examples
    --------
    >>> ls = sinai(1000, seed=1)
    >>> ls.n_sites, float(ls.energy[0])
    (1000, 0.0)
    """
    n_sites = check_integer("n_sites", n_sites, minimum=2)
    step = check_real("step", step, positive=True)
    drift = check_real("drift", drift)
    check_choice("boundary", boundary, BOUNDARIES)
    check_choice("increments", increments, INCREMENTS)
    if increments == "binary" and abs(drift) > step:
        raise ValueError(f"drift must satisfy |drift| <= step for binary increments, got drift={drift}, step={step}")
    check_memory("landscape.sinai", 3 * 8 * n_sites)
    seq = as_seed_sequence(seed)
    rng = np.random.default_rng(seq)
    energy = np.empty(n_sites)
    energy[0] = 0.0
    if increments == "gaussian":
        xi = rng.normal(-drift, step, size=n_sites - 1)
    else:
        down = rng.random(n_sites - 1) < 0.5 * (1.0 + drift / step)
        xi = np.where(down, -step, step)
    np.cumsum(xi, out=energy[1:])
    recipe = {
        "generator": "sinai",
        "n_sites": n_sites,
        "step": step,
        "drift": drift,
        "increments": increments,
        "seed_entropy": seed_entropy(seq),
    }
    return Landscape(energy=energy, boundary=boundary, recipe=recipe)
