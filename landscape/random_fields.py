"""Seeded random-field landscapes beside the Sinai potential: traps and Gaussian fields.

Both return the toolkit's one ``Landscape`` type with a ``recipe`` (generator,
parameters, seed entropy), so scenes, engines and results treat them exactly
like ``landscape.sinai``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.fft import next_fast_len

from _mesocompaction.checks import check_choice, check_integer, check_memory, check_real
from .core import BOUNDARIES, Landscape
from _mesocompaction.seeding import as_seed_sequence, seed_entropy

__all__ = ["traps", "gaussian_field"]

#: The reflecting field is cut from a ring this many correlation lengths longer
#: than the landscape: the two ends are then correlated through the wrap by at
#: most exp(-PADDING**2 / 2) = exp(-32) of the variance.
PADDING = 8.0


def traps(n_sites: int, depth: float = 1.0, boundary: str = "reflecting", seed=None) -> Landscape:
    """A trap model: independent site energies ``V[i] = -E_i``, ``E_i ~ Exponential(mean=depth)``.

    Every site is a trap of depth ``E_i >= 0`` below the zero level, so every
    energy is ``<= 0`` and ``v_mean`` is about ``-depth``.

    Under the toolkit's Metropolis dynamics (a proposal to a nearest neighbour,
    accepted with probability ``min(1, exp(-(V(x') - V(x)) / T))``) a walker
    always steps into a deeper neighbour and leaves a trap of depth ``E_i``
    for a shallower neighbour ``j`` with probability ``exp(-(E_i - E_j) / T)``:
    there are no barriers besides the depths themselves, so escape times grow
    like ``exp(E_i / T)`` and, the depths being exponential, their mean over
    traps is finite only for ``T > depth``. The equilibrium (Boltzmann)
    occupation is ``p_i ∝ exp(E_i / T)``; on a long landscape its mean energy
    is ``-depth * T / (T - depth)`` for ``T > depth``, while for ``T <= depth``
    it is dominated by the few deepest traps (Bouchaud's glass transition at
    ``T = depth``): below it the walkers age, their mean energy falling without
    a plateau.

    Parameters
    ----------
    n_sites : int
        Number of sites, at least 2.
    depth : float
        Mean trap depth [epsilon], > 0.
    boundary : {"reflecting", "periodic"}
    seed : int, numpy.random.SeedSequence or None

    Examples
    --------
    >>> ls = traps(1000, depth=2.0, seed=1)
    >>> ls.n_sites, bool(ls.energy.max() <= 0.0), ls.recipe["generator"]
    (1000, True, 'traps')
    """
    n_sites = check_integer("n_sites", n_sites, minimum=2)
    depth = check_real("depth", depth, positive=True)
    check_choice("boundary", boundary, BOUNDARIES)
    check_memory("landscape.traps", 2 * 8 * n_sites)
    seq = as_seed_sequence(seed)
    rng = np.random.default_rng(seq)
    energy = -rng.exponential(depth, size=n_sites)
    recipe = {"generator": "traps", "n_sites": n_sites, "depth": depth, "seed_entropy": seed_entropy(seq)}
    return Landscape(energy=energy, boundary=boundary, recipe=recipe)


def gaussian_field(
    n_sites: int,
    correlation_length: float,
    amplitude: float = 1.0,
    boundary: str = "reflecting",
    seed=None,
) -> Landscape:
    """A stationary Gaussian random field with Gaussian covariance, by the spectral method.

    Mean 0, variance ``amplitude**2`` and covariance
    ``C(r) = amplitude**2 * exp(-r**2 / (2 * correlation_length**2))`` between
    sites ``r`` apart. White noise on a ring of ``L`` sites is filtered by the
    square root of the discrete spectral density of ``C`` (its FFT, ``rfft`` /
    ``irfft``), which gives exactly the covariance ``C`` wrapped onto the ring,
    ``sum over m of C(r + m L)``:

    - ``"periodic"``: the ring is the landscape (``L = n_sites``), so the last
      site is correlated with the first like neighbours are; at lags up to
      ``n_sites / 2`` the wrapped terms add about
      ``amplitude**2 * exp(-n_sites**2 / (8 correlation_length**2))`` at most,
      negligible unless the correlation length approaches ``n_sites / 4``;
    - ``"reflecting"``: the field is cut from a ring at least
      ``n_sites + 8 correlation_length`` long, so the ends are not correlated
      through the wrap (by at most ``exp(-32)`` of the variance).

    Parameters
    ----------
    n_sites : int
        Number of sites, at least 2.
    correlation_length : float
        ξ of the Gaussian covariance [sites], > 0 and <= n_sites.
    amplitude : float
        Standard deviation of the energy [epsilon], > 0.
    boundary : {"reflecting", "periodic"}
    seed : int, numpy.random.SeedSequence or None

    Examples
    --------
    >>> ls = gaussian_field(2000, correlation_length=5.0, seed=1)
    >>> ls.n_sites, ls.recipe["generator"], ls.recipe["correlation_length"]
    (2000, 'gaussian_field', 5.0)
    """
    n_sites = check_integer("n_sites", n_sites, minimum=2)
    correlation_length = check_real("correlation_length", correlation_length, positive=True)
    if correlation_length > n_sites:
        raise ValueError(
            f"correlation_length must be <= n_sites ({n_sites}) so the field varies along the landscape, "
            f"got {correlation_length}"
        )
    amplitude = check_real("amplitude", amplitude, positive=True)
    check_choice("boundary", boundary, BOUNDARIES)
    if boundary == "periodic":
        ring = n_sites
    else:
        ring = next_fast_len(n_sites + math.ceil(PADDING * correlation_length), real=True)
    # Noise, covariance, lags and the complex spectrum: about six float64 rings.
    check_memory("landscape.gaussian_field", 6 * 8 * ring)
    seq = as_seed_sequence(seed)
    rng = np.random.default_rng(seq)
    noise = rng.standard_normal(ring)
    spectral_density = np.fft.rfft(_wrapped_covariance(ring, correlation_length, amplitude)).real
    # The wrapped Gaussian's spectrum is positive (Poisson summation); clip round-off.
    filtered = np.fft.rfft(noise) * np.sqrt(np.clip(spectral_density, 0.0, None))
    energy = np.fft.irfft(filtered, n=ring)[:n_sites]
    recipe = {
        "generator": "gaussian_field",
        "n_sites": n_sites,
        "correlation_length": correlation_length,
        "amplitude": amplitude,
        "seed_entropy": seed_entropy(seq),
    }
    return Landscape(energy=energy, boundary=boundary, recipe=recipe)


def _wrapped_covariance(ring: int, correlation_length: float, amplitude: float) -> np.ndarray:
    """``sum over m of C(r + m ring)`` for r = 0 .. ring - 1, images beyond 10 ξ dropped (< e^-50)."""
    lags = np.arange(ring, dtype=np.float64)
    reach = math.ceil(10.0 * correlation_length / ring) + 1
    covariance = np.zeros(ring)
    for image in range(-reach, reach + 1):
        covariance += np.exp(-0.5 * ((lags + image * ring) / correlation_length) ** 2)
    return amplitude**2 * covariance
