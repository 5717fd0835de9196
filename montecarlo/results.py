"""Building the result Dataset: fixed dimension names, units, provenance."""

from __future__ import annotations

import numpy as np
import xarray as xr

from landscape import ENERGY_UNITS
from _mesocompaction.provenance import provenance

__all__ = ["VARIABLE_ATTRS", "build_dataset", "combine_realizations", "merge_blocks"]

#: units and a short long_name (an axis label) of every variable and coordinate a run can produce;
#: where a variable is defined by a formula, the formula is its ``formula`` attr.
VARIABLE_ATTRS = {
    "tap": {"units": "1", "long_name": "tap number"},
    "step": {"units": "1", "long_name": "Monte Carlo steps since the start"},
    "walker": {"units": "1", "long_name": "walker index"},
    "temperature": {"units": ENERGY_UNITS, "long_name": "temperature (tap amplitude)"},
    "energy": {"units": ENERGY_UNITS, "long_name": "mean energy of the walkers"},
    "energy_var": {"units": f"{ENERGY_UNITS}^2", "long_name": "variance of the energy over the walkers"},
    "density": {"units": "1", "long_name": "density nu",
                "formula": "nu = 1 - (E - v_min) / (v_mean - v_min) (0: walkers uniform, 1: all at v_min)"},
    "density_var": {"units": "1", "long_name": "variance of the per-walker density over the walkers"},
    "positions": {"units": "site", "long_name": "walker position (site index)"},
    "msd": {"units": "site^2", "long_name": "mean squared displacement from the start"},
    "mad": {"units": "site", "long_name": "mean absolute displacement from the start"},
    "two_time_msd": {"units": "site^2", "long_name": "mean squared displacement between taps tap_w and tap"},
    "two_time_overlap": {"units": "1", "long_name": "fraction of walkers on the same site at taps tap_w and tap"},
    "occupation": {"units": "1", "long_name": "number of walkers on each site"},
    "valley_overlap": {"units": "1", "long_name": "valley overlap Pi (walkers still in their tap_w valley)",
                       "formula": ("Pi(h) = h^-2 [5/3 - (2/3) exp(-(h - 1))], h = Gamma(tap) / Gamma(tap_w) "
                                   "(Fisher, Le Doussal, Monthus, PRE 59, 4795 (1999); asymptotic, "
                                   "Gamma >> step, T); NaN for tap < tap_w")},
    "valley_scale": {"units": ENERGY_UNITS, "long_name": "valley scale Gamma",
                     "formula": "Gamma = T ln(t / t0), t the steps of the sample (renormalisation scale)"},
    "valley_depth": {"units": ENERGY_UNITS, "long_name": "valley depth",
                     "formula": "v_mean - V(bottom of the walker's Gamma-valley)"},
    "valley_barrier": {"units": ENERGY_UNITS, "long_name": "escape barrier of the walker's valley"},
    "valley_depth_mean": {"units": ENERGY_UNITS, "long_name": "mean over the walkers of valley_depth"},
    "valley_barrier_mean": {"units": ENERGY_UNITS, "long_name": "mean over the walkers of valley_barrier"},
    "tap_w": {"units": "1", "long_name": "earlier (waiting) tap of a two-time observable"},
    "site": {"units": "1", "long_name": "site index"},
    "stage": {"units": "1", "long_name": "protocol stage of the sample"},
    "cycle": {"units": "1", "long_name": "annealing cycle of the sample (1: the first)"},
    "branch": {"units": "1", "long_name": "annealing branch of the sample (up or down)"},
    "realization": {"units": "1", "long_name": "landscape realization"},
    "v_min": {"units": ENERGY_UNITS, "long_name": "lowest energy of the landscape realization"},
    "v_mean": {"units": ENERGY_UNITS, "long_name": "mean energy of the landscape realization"},
    "energy_quenched": {"units": ENERGY_UNITS, "long_name": "quenched average of the mean energy over realizations"},
    "energy_quenched_sem": {"units": ENERGY_UNITS, "long_name": "standard error of the quenched average energy"},
    "density_quenched": {"units": "1", "long_name": "quenched average of the density over realizations"},
    "density_quenched_sem": {"units": "1", "long_name": "standard error of the quenched average density"},
}


def merge_blocks(mean_blocks: np.ndarray, m2_blocks: np.ndarray, counts: np.ndarray):
    """Merge per-block Welford statistics (rows) in block order (Chan et al.).

    Returns the overall mean and the population variance per column. The fixed
    order makes the result independent of how blocks were spread over threads.
    """
    mean = mean_blocks[0].copy()
    m2 = m2_blocks[0].copy()
    n = float(counts[0])
    for b in range(1, mean_blocks.shape[0]):
        nb = float(counts[b])
        total = n + nb
        delta = mean_blocks[b] - mean
        mean += delta * (nb / total)
        m2 += m2_blocks[b] + delta * delta * (n * nb / total)
        n = total
    return mean, m2 / n


def build_dataset(scene, landscape, *, engine: str, sample_steps, data: dict,
                  extra_attrs: dict | None = None) -> xr.Dataset:
    """The result of one run on one ``landscape`` as an ``xarray.Dataset``: fixed dimension
    names, units and long names on every variable, provenance in the attrs."""
    taps = np.asarray(scene.sample_taps, dtype=np.int64)
    coords = {
        "tap": ("tap", taps, VARIABLE_ATTRS["tap"]),
        "step": ("tap", np.asarray(sample_steps, dtype=np.int64), VARIABLE_ATTRS["step"]),
    }
    stages = scene.protocol.stages()
    if len(stages) == 1:
        coords["temperature"] = ((), stages[0].temperature, VARIABLE_ATTRS["temperature"])
    else:  # the stage each sample belongs to: the one whose taps end at or after it
        ends = np.cumsum([s.taps for s in stages])
        owner = np.minimum(np.searchsorted(ends, taps, side="left"), len(stages) - 1)
        coords["temperature"] = ("tap", np.array([stages[i].temperature for i in owner]), VARIABLE_ATTRS["temperature"])
        for label in dict(stages[0].labels):
            values = np.array([dict(stages[i].labels)[label] for i in owner])
            coords[label] = ("tap", values, VARIABLE_ATTRS[label])
    variables = {}
    for name, (dims, values) in data.items():
        variables[name] = (dims, values, VARIABLE_ATTRS[name])
        if "walker" in dims and "walker" not in coords:
            coords["walker"] = ("walker", np.arange(scene.walkers, dtype=np.int64), VARIABLE_ATTRS["walker"])
        if "site" in dims and "site" not in coords:
            coords["site"] = ("site", np.arange(landscape.n_sites, dtype=np.int64), VARIABLE_ATTRS["site"])
        if "tap_w" in dims and "tap_w" not in coords:
            coords["tap_w"] = ("tap_w", taps, VARIABLE_ATTRS["tap_w"])
    attrs = provenance("Monte Carlo compaction run", "montecarlo.run", engine=engine,
                       seed_entropy=scene.to_dict()["seed_entropy"], landscape_v_min=landscape.v_min,
                       landscape_v_mean=landscape.v_mean, scene=scene.to_json())
    attrs.update(extra_attrs or {})
    return xr.Dataset(variables, coords=coords, attrs=attrs)


def combine_realizations(datasets: list) -> xr.Dataset:
    """Stack per-realization results along ``realization`` and add quenched averages
    (means over realizations; their standard errors when there are at least two)."""
    v_min = [ds.attrs["landscape_v_min"] for ds in datasets]
    v_mean = [ds.attrs["landscape_v_mean"] for ds in datasets]
    out = xr.concat(datasets, dim="realization", coords="minimal", compat="override", join="exact",
                    combine_attrs="drop_conflicts")
    r = len(datasets)
    out = out.assign_coords(realization=("realization", np.arange(r), VARIABLE_ATTRS["realization"]))
    out["v_min"] = ("realization", np.array(v_min), VARIABLE_ATTRS["v_min"])
    out["v_mean"] = ("realization", np.array(v_mean), VARIABLE_ATTRS["v_mean"])
    for name in ("energy", "density"):
        if name in out:
            out[f"{name}_quenched"] = out[name].mean("realization").assign_attrs(VARIABLE_ATTRS[f"{name}_quenched"])
            if r > 1:
                sem = out[name].std("realization", ddof=1) / np.sqrt(r)
                out[f"{name}_quenched_sem"] = sem.assign_attrs(VARIABLE_ATTRS[f"{name}_quenched_sem"])
    return out
