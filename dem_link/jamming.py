"""Jamming points, jamming-point histories and fits of the seed's laws.

Definition of the jamming point of an unloading (used throughout):
    Along the samples of one unloading (from phi_max down to phi_min, the
    sample at phi_max included), ``phi_J`` is where the dimensionless static
    pressure ``p* = 2 <r> p_static / k_n`` first falls below the threshold
    ``p*_th`` (default :data:`P_STAR_THRESHOLD` = 1e-5), located by linear
    interpolation of p* in phi between the last sample above and the first
    sample below. Since p* is linear in phi - phi_J just above jamming with
    slope of order 0.1 to 1, the threshold biases phi_J by about 1e-4 or less.
    ``coordination_J`` is C* interpolated (in p*) where p* falls through
    :data:`P_STAR_COORD` = 1e-3, slightly above jamming.

The shear-jamming strain of an unjammed packing is, along a shear trace,
the deviatoric strain eps_d where p* first rises above the threshold
(linear interpolation in eps_d).
"""

from __future__ import annotations

import json
import logging
import warnings

import numpy as np
import xarray as xr
from scipy.optimize import OptimizeWarning, curve_fit

from landscape import __version__
from _mesocompaction.checks import check_real

from .packing import Packing
from .protocols import STAGE_UNLOAD, CyclicCompression
from .simulation import run

log = logging.getLogger(__name__)

#: Default threshold on p* = 2 <r> p / k_n below which a packing counts as unjammed.
P_STAR_THRESHOLD = 1e-5

#: ``coordination_J`` is C* interpolated where p* falls through this value during
#: the unloading (phi about 0.002 above phi_J): the contact network is still
#: complete there, whereas in the last few 1e-4 above phi_J it is already
#: opening at finite strain rate.
P_STAR_COORD = 1e-3


def _crossing_down(x, p, th):
    """First downward crossing of ``th`` by ``p`` (linear interpolation in ``x``)."""
    above = p >= th
    if not above[0]:
        return np.nan, -1
    below = np.nonzero(~above)[0]
    if below.size == 0:
        return np.nan, -1
    k = below[0]
    x0, x1, p0, p1 = x[k - 1], x[k], p[k - 1], p[k]
    return float(x0 + (th - p0) * (x1 - x0) / (p1 - p0)), k - 1


def _crossing_up(x, p, th):
    above = np.nonzero(p >= th)[0]
    if above.size == 0:
        return np.nan
    k = above[0]
    if k == 0:
        return float(x[0])
    x0, x1, p0, p1 = x[k - 1], x[k], p[k - 1], p[k]
    return float(x0 + (th - p0) * (x1 - x0) / (p1 - p0))


def jamming_points(trace: xr.Dataset, *, threshold: float = P_STAR_THRESHOLD) -> xr.Dataset:
    """Jamming point of every unloading of a cyclic-compression trace.

    Args:
        trace (xarray.Dataset): trace from :func:`dem_link.run` with a
            :class:`CyclicCompression` protocol.
        threshold (float): [1] p* threshold (see the module docstring).

    Returns:
        xarray.Dataset over ``cycle``: ``phi_J``, ``coordination_J``,
        ``p_slope`` (d p*/d phi fitted on the samples with th < p* < 1e3 th).

    Example:
        >>> # hist = jamming_points(run(packing, CyclicCompression(...)).trace)
    """
    threshold = check_real("threshold", threshold, positive=True)
    cyc = trace["cycle"].values
    stage = trace["stage"].values
    phi = trace["phi"].values
    ps = trace["p_star"].values
    cs = trace["coordination"].values
    cycles = np.unique(cyc[(stage == STAGE_UNLOAD) & (cyc > 0)])
    phij = np.full(cycles.size, np.nan)
    cj = np.full(cycles.size, np.nan)
    slope = np.full(cycles.size, np.nan)
    for n, m in enumerate(cycles):
        idx = np.nonzero((cyc == m) & (stage == STAGE_UNLOAD))[0]
        idx = np.concatenate([[idx[0] - 1], idx]) if idx[0] > 0 else idx
        x, p = phi[idx], ps[idx]
        phij[n], k = _crossing_down(x, p, threshold)
        if k >= 0:
            _, kc = _crossing_down(x, p, P_STAR_COORD)
            if kc >= 0:
                c0, c1 = cs[idx[kc]], cs[idx[kc + 1]]
                p0, p1 = p[kc], p[kc + 1]
                cj[n] = c0 + (P_STAR_COORD - p0) * (c1 - c0) / (p1 - p0)
            sel = (p > threshold) & (p < 1e3 * threshold)
            sel[k + 1:] = False
            if sel.sum() >= 2:
                slope[n] = np.polyfit(x[sel], p[sel], 1)[0]
        else:
            log.warning("no jamming point found in the unloading of cycle %d", m)
    ds = xr.Dataset(
        {"phi_J": ("cycle", phij, {"units": "1", "long_name": "jamming volume fraction "
                                   "of the unloading (p* threshold, interpolated)"}),
         "coordination_J": ("cycle", cj, {"units": "1", "long_name":
                                          "C* where p* falls through 1e-3, "
                                          "slightly above jamming"}),
         "p_slope": ("cycle", slope, {"units": "1", "long_name":
                                      "d p*/d phi just above jamming"})},
        coords={"cycle": ("cycle", cycles.astype(np.int64),
                          {"units": "1", "long_name": "cycle number M"})})
    ds.attrs.update({k: v for k, v in trace.attrs.items()
                     if k in ("version", "seed", "parameters", "n_particles", "dt")})
    ds.attrs.update(title="DEM jamming-point history", software="mesocompaction.dem_link",
                    function="dem_link.jamming_points", threshold=threshold)
    return ds


def shear_jamming_strain(trace: xr.Dataset, *, threshold: float = P_STAR_THRESHOLD) -> float:
    """Deviatoric strain [1] at which p* first rises above ``threshold`` (NaN if never).

    Returns 0.0 when the packing is jammed at the start of the trace.
    """
    threshold = check_real("threshold", threshold, positive=True)
    return _crossing_up(trace["eps_d"].values, trace["p_star"].values, threshold)


def cyclic_history(packing: Packing, *, phi_min: float, phi_max, cycles: int,
                   strain_rate: float, unload_strain_rate: float | None = None,
                   sample_every: int = 100, dt: float | None = None,
                   threshold: float = P_STAR_THRESHOLD, progress: bool = False,
                   checkpoint_prefix=None) -> tuple[xr.Dataset, dict]:
    """Jamming-point histories for one or several over-compression amplitudes.

    Every amplitude starts from the same ``packing``.

    Returns:
        (history, traces): ``history`` over (``phi_max``, ``cycle``) with the
        variables of :func:`jamming_points`; ``traces`` maps each phi_max to
        its trace Dataset.
    """
    amps = np.atleast_1d(np.asarray(phi_max, dtype=float))
    hists, traces = [], {}
    for a in amps:
        proto = CyclicCompression(phi_min=phi_min, phi_max=float(a), cycles=cycles,
                                  strain_rate=strain_rate,
                                  unload_strain_rate=unload_strain_rate)
        ck = None if checkpoint_prefix is None else f"{checkpoint_prefix}_{a:.4f}.npz"
        res = run(packing, proto, dt=dt, sample_every=sample_every, progress=progress,
                  checkpoint=ck)
        traces[float(a)] = res.trace
        hists.append(jamming_points(res.trace, threshold=threshold))
    hist = xr.concat(hists, dim=xr.DataArray(amps, dims="phi_max"), combine_attrs="override")
    hist.attrs.clear()
    hist["phi_max"].attrs.update(units="1", long_name="over-compression amplitude phi_max")
    params = json.loads(traces[float(amps[0])].attrs["parameters"])
    params["protocol"]["phi_max"] = [float(a) for a in amps]
    hist.attrs.update(title="DEM jamming-point history", software="mesocompaction.dem_link",
                      function="dem_link.cyclic_history", version=__version__,
                      seed=packing.seed, n_particles=packing.n, threshold=threshold,
                      parameters=json.dumps(params))
    return hist, traces


# -- fits ------------------------------------------------------------------------

def stretched_exponential(m, phi_inf, phi_c, mu, beta):
    """phi_J(M) = phi_inf - (phi_inf - phi_c) exp[-(M / mu)^beta] (REFERENCE 3)."""
    return phi_inf - (phi_inf - phi_c) * np.exp(-(np.asarray(m, float) / mu) ** beta)


def shear_law(eps_d, phi, phi_sj, eps_sj, alpha, eps_0):
    """phi_J(eps_d) = phi_SJ + (phi - phi_SJ) exp[(eps_SJ^a - eps_d^a) / eps_0^a] (REFERENCE 3)."""
    e = np.asarray(eps_d, float)
    return phi_sj + (phi - phi_sj) * np.exp((eps_sj ** alpha - e ** alpha) / eps_0 ** alpha)


def shear_jamming_law(phi, phi_j0, phi_sj, eps_0, alpha):
    """Shear-jamming strain of a packing at ``phi`` whose unsheared jamming point is ``phi_j0``.

    Setting eps_d = 0 in :func:`shear_law` (phi_J(0) = phi_j0) and solving for
    eps_SJ: eps_SJ = eps_0 [ln((phi_j0 - phi_SJ) / (phi - phi_SJ))]^(1/alpha),
    for phi_SJ < phi < phi_j0.
    """
    phi = np.asarray(phi, float)
    arg = np.log((phi_j0 - phi_sj) / np.maximum(phi - phi_sj, 1e-300))
    return eps_0 * np.maximum(arg, 0.0) ** (1.0 / alpha)


def _fit(model, x, y, names, p0, fixed, bounds):
    free = [n for n in names if n not in fixed]
    idx = [names.index(n) for n in free]

    def f(xx, *q):
        full = []
        it = iter(q)
        for n in names:
            full.append(fixed[n] if n in fixed else next(it))
        return model(xx, *full)

    lo = [bounds[n][0] for n in free]
    hi = [bounds[n][1] for n in free]
    val = np.full(len(names), np.nan)
    err = np.full(len(names), np.nan)
    for n, v in fixed.items():
        val[names.index(n)] = v
        err[names.index(n)] = 0.0
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() > len(free):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", OptimizeWarning)
                popt, pcov = curve_fit(f, x[ok], y[ok], p0=[p0[n] for n in free],
                                       bounds=(lo, hi), maxfev=20000)
            val[idx] = popt
            err[idx] = np.sqrt(np.diag(pcov))
        except (RuntimeError, ValueError) as exc:
            log.warning("fit failed: %s", exc)
    else:
        log.warning("fit needs more than %d finite points, got %d", len(free), ok.sum())
    return val, err


def _fit_dataset(val, err, names, law, extra_dims=None):
    dims = (() if extra_dims is None else (extra_dims[0],)) + ("param",)
    coords = {"param": ("param", np.array(names), {"units": "1", "long_name": "parameter"})}
    if extra_dims is not None:
        coords[extra_dims[0]] = (extra_dims[0], extra_dims[1],
                                 {"units": "1", "long_name": extra_dims[2]})
    return xr.Dataset(
        {"value": (dims, val, {"units": "1", "long_name": "fitted value"}),
         "stderr": (dims, err, {"units": "1", "long_name":
                                "standard error from the covariance (0: fixed)"})},
        coords=coords, attrs={"law": law, "software": "mesocompaction.dem_link",
                              "version": __version__,
                              "function": "scipy.optimize.curve_fit"})


def fit_stretched_exponential(history: xr.Dataset, *, fixed: dict | None = None) -> xr.Dataset:
    """Fit phi_J(M) = phi_inf - (phi_inf - phi_c) exp[-(M/mu)^beta] per ``phi_max``.

    Args:
        history: Dataset with ``phi_J`` over ``cycle`` (and optionally ``phi_max``).
        fixed: parameters held fixed, e.g. ``{"mu": 1.0}`` (the seed's value).

    Returns:
        Dataset with ``value`` and ``stderr`` over (``phi_max``,) ``param``.
    """
    names = ["phi_inf", "phi_c", "mu", "beta"]
    fixed = dict(fixed or {})
    for k in fixed:
        if k not in names:
            raise ValueError(f"fixed must name parameters among {names}, got {k!r}")
    bounds = {"phi_inf": (0.3, 1.0), "phi_c": (0.3, 1.0), "mu": (1e-3, 1e4),
              "beta": (0.02, 5.0)}
    m = history["cycle"].values.astype(float)
    law = "phi_J(M) = phi_inf - (phi_inf - phi_c) exp[-(M/mu)^beta]"

    def one(y):
        p0 = {"phi_inf": float(np.nanmax(y)) + 1e-3, "phi_c": float(np.nanmin(y)) - 1e-3,
              "mu": 1.0, "beta": 0.5}
        return _fit(stretched_exponential, m, y, names, p0, fixed, bounds)

    if "phi_max" in history["phi_J"].dims:
        h = history["phi_J"].transpose("phi_max", "cycle")
        res = [one(y) for y in h.values]
        return _fit_dataset(np.array([r[0] for r in res]), np.array([r[1] for r in res]),
                            names, law, ("phi_max", h["phi_max"].values,
                                         "over-compression amplitude phi_max"))
    val, err = one(history["phi_J"].values)
    return _fit_dataset(val, err, names, law)


def fit_shear_law(phi, eps_sj, *, phi_j0: float, fixed: dict | None = None) -> xr.Dataset:
    """Fit the shear-jamming strains ``eps_sj`` of packings at ``phi`` to the seed's law.

    Model :func:`shear_jamming_law` with free ``phi_SJ``, ``eps_0``, ``alpha``
    (``phi_j0``, the unsheared jamming point, given).
    """
    names = ["phi_sj", "eps_0", "alpha"]
    fixed = dict(fixed or {})
    phi = np.asarray(phi, float)
    eps_sj = np.asarray(eps_sj, float)
    phi_j0 = check_real("phi_j0", phi_j0, positive=True)
    lo_phi = float(np.nanmin(phi))
    bounds = {"phi_sj": (0.3, lo_phi - 1e-9), "eps_0": (1e-4, 10.0), "alpha": (0.1, 10.0)}
    p0 = {"phi_sj": lo_phi - 0.01, "eps_0": 0.1, "alpha": 1.37}
    val, err = _fit(lambda x, a, b, c: shear_jamming_law(x, phi_j0, a, b, c), phi, eps_sj,
                    names, p0, fixed, bounds)
    ds = _fit_dataset(val, err, names,
                      "eps_SJ(phi) = eps_0 [ln((phi_J0 - phi_SJ)/(phi - phi_SJ))]^(1/alpha)")
    ds.attrs["phi_j0"] = phi_j0
    return ds


def shear_jamming_series(packing: Packing, *, phi, strain_rate: float, max_strain: float,
                         compress_rate: float = 1000.0, relax_steps: int = 20000,
                         sample_every: int = 200, threshold: float = P_STAR_THRESHOLD,
                         progress: bool = False) -> xr.Dataset:
    """Shear-jamming strain of ``packing`` brought to each volume fraction in ``phi``.

    For every phi (below the packing's jamming point): isotropic compression
    from the packing at ``compress_rate`` [1/s] to phi, ``relax_steps`` steps at
    fixed box, then volume-conserving shear :class:`DeviatoricShear` at
    ``strain_rate`` [1/s] up to ``max_strain``; the shear-jamming strain is
    where p* first rises above ``threshold`` (:func:`shear_jamming_strain`).

    Returns:
        Dataset over ``phi`` with ``eps_sj`` (NaN: not jammed by max_strain),
        ``p_star_end`` and ``coordination_end`` (at the end of the shear).
    """
    from .protocols import DeviatoricShear
    from .simulation import prepare

    phis = np.atleast_1d(np.asarray(phi, dtype=float))
    eps, p_end, c_end = [], [], []
    for ph in phis:
        q = prepare(packing, phi=float(ph), strain_rate=compress_rate, relax_steps=relax_steps)
        tr = run(q, DeviatoricShear(strain_rate=strain_rate, max_strain=max_strain),
                 sample_every=sample_every, progress=progress).trace
        eps.append(shear_jamming_strain(tr, threshold=threshold))
        p_end.append(float(tr["p_star"][-1]))
        c_end.append(float(tr["coordination"][-1]))
    return xr.Dataset(
        {"eps_sj": ("phi", np.array(eps), {"units": "1", "long_name":
                                           "deviatoric strain at which p* exceeds the threshold"}),
         "p_star_end": ("phi", np.array(p_end), {"units": "1", "long_name":
                                                 "p* at the end of the shear"}),
         "coordination_end": ("phi", np.array(c_end), {"units": "1", "long_name":
                                                       "C* at the end of the shear"})},
        coords={"phi": ("phi", phis, {"units": "1", "long_name": "volume fraction"})},
        attrs={"title": "DEM shear-jamming strains", "software": "mesocompaction.dem_link",
               "function": "dem_link.shear_jamming_series", "version": __version__,
               "seed": packing.seed, "threshold": threshold,
               "parameters": json.dumps({"strain_rate": strain_rate, "max_strain": max_strain,
                                         "compress_rate": compress_rate,
                                         "relax_steps": relax_steps,
                                         "material": packing.material.to_dict(),
                                         "n": packing.n})})
