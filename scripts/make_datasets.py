"""Generate the synthetic, experiment-like compaction data shipped in ``montecarlo/datasets/``.

SYNTHETIC: every value comes from a closed-form law plus seeded Gaussian
noise, over the experimental ranges of docs/model.md (tap amplitude
Gamma 1.4 to 6.8, up to 1e5 taps, packing fraction 0.58 to 0.64). Nothing here
is a measurement; the parameter rules are chosen to look like the experiments,
not fitted to them.

- ``knight.nc``: Knight et al., PRE 51, 3957 (1995),
  rho(t) = rho_f - delta_rho_inf / [1 + B ln(1 + t/tau)] at six amplitudes;
- ``kww.nc``: Philippe & Bideau, EPL 60, 677 (2002),
  rho(n) = rho_inf - (rho_inf - rho_0) exp[-(n/tau)^beta], Arrhenius-like tau(Gamma);
- ``annealing.nc``: after Nowak et al., PRE 57, 1971 (1998): amplitude ramped
  up (irreversible branch from a loose start), down and up again (reversible
  branch, on which the steady density falls as the amplitude rises).

Run:  python scripts/make_datasets.py [--out DIR]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import xarray as xr

import montecarlo.datasets

AMPLITUDES = np.linspace(1.4, 6.8, 6)
#: Tap 0 (the loose start) and the distinct rounded values of 50 log-spaced numbers from 1 to 1e5.
TAPS = np.concatenate([[0], np.unique(np.geomspace(1, 1e5, 50).round().astype(np.int64))])
NOISE_SD = 0.001
NOISE_MODEL = (
    "independent Gaussian noise of standard deviation {sd} (packing fraction) added to every value; "
    "numpy.random.default_rng(seed).normal"
)
LOOSE_DENSITY = 0.585

KNIGHT_RULES = {
    "rho_f": "0.640 - 0.0025 (Gamma - 1.4)",
    "delta_rho_inf": f"rho_f - {LOOSE_DENSITY}",
    "B": "0.3 Gamma",
    "tau": "30 / Gamma [taps]",
}
KWW_RULES = {
    "rho_inf": "0.642 - 0.003 (Gamma - 1.4)",
    "rho_0": f"{LOOSE_DENSITY}",
    "tau": "20 exp(6 / Gamma) [taps]",
    "beta": "0.5 + 0.05 (Gamma - 1.4)",
}
ANNEALING_RULES = {
    "reversible": "rho_rev(Gamma) = 0.645 - 0.004 Gamma",
    "irreversible": "rho_irr(Gamma) = rho_rev(Gamma) - (rho_rev(Gamma) - 0.58) exp[-(Gamma / 3)^3]",
    "ramp": "Gamma from 1.4 to 6.8 in 19 steps up (irreversible), down (reversible), up again (reversible)",
}

AMPLITUDE_ATTRS = {"units": "1", "long_name": "tap amplitude Gamma = a_peak / g"}
TAP_ATTRS = {"units": "1", "long_name": "tap number"}
DENSITY_ATTRS = {"units": "1", "long_name": "packing fraction rho (synthetic)"}


def knight_parameters(gamma):
    rho_f = 0.640 - 0.0025 * (gamma - 1.4)
    return {"rho_f": rho_f, "delta_rho_inf": rho_f - LOOSE_DENSITY, "B": 0.3 * gamma, "tau": 30.0 / gamma}


def kww_parameters(gamma):
    return {
        "rho_inf": 0.642 - 0.003 * (gamma - 1.4),
        "rho_0": np.full_like(gamma, LOOSE_DENSITY),
        "tau": 20.0 * np.exp(6.0 / gamma),
        "beta": 0.5 + 0.05 * (gamma - 1.4),
    }


def knight_law(t, rho_f, delta_rho_inf, b, tau):
    return rho_f - delta_rho_inf / (1.0 + b * np.log1p(t / tau))


def kww_law(n, rho_inf, rho_0, tau, beta):
    return rho_inf - (rho_inf - rho_0) * np.exp(-((n / tau) ** beta))


def tapping_dataset(*, name, law, formula, rules, parameters, units, reference, seed) -> xr.Dataset:
    """Density over (tap_amplitude, tap) from ``law`` with parameters ``parameters(Gamma)``, plus noise."""
    values = parameters(AMPLITUDES)
    names = list(values)
    generating = np.stack([values[p] for p in names], axis=-1)
    clean = law(TAPS[None, :].astype(np.float64), *(values[p][:, None] for p in names))
    density = clean + NOISE_SD * np.random.default_rng(seed).standard_normal(clean.shape)
    return xr.Dataset(
        {
            "density": (("tap_amplitude", "tap"), density, DENSITY_ATTRS),
            "generating_value": (("tap_amplitude", "parameter"), generating,
                                 {"units": "see parameter_units", "long_name": "parameter of the generating law"}),
            "noise_sd": ((), NOISE_SD, {"units": "1", "long_name": "standard deviation of the added noise"}),
        },
        coords={
            "tap_amplitude": ("tap_amplitude", AMPLITUDES, AMPLITUDE_ATTRS),
            "tap": ("tap", TAPS, TAP_ATTRS),
            "parameter": ("parameter", names, {"units": "1", "long_name": "parameter of the generating law"}),
            "parameter_units": ("parameter", units, {"units": "1", "long_name": "units of each parameter"}),
        },
        attrs=common_attrs(name, formula, rules, reference, seed),
    )


def annealing_dataset(seed) -> xr.Dataset:
    ramp = np.linspace(1.4, 6.8, 19)
    gamma = np.concatenate([ramp, ramp[::-1], ramp])
    branch = ["irreversible"] * 19 + ["reversible"] * 38
    direction = ["up"] * 19 + ["down"] * 19 + ["up"] * 19
    reversible = 0.645 - 0.004 * gamma
    irreversible = reversible - (reversible - 0.58) * np.exp(-((gamma / 3.0) ** 3))
    clean = np.where(np.array(branch) == "irreversible", irreversible, reversible)
    density = clean + NOISE_SD * np.random.default_rng(seed).standard_normal(clean.shape)
    formula = "reversible: " + ANNEALING_RULES["reversible"] + "; irreversible: " + ANNEALING_RULES["irreversible"]
    return xr.Dataset(
        {
            "density": ("step", density,
                        {**DENSITY_ATTRS, "long_name": "steady packing fraction rho at each step (synthetic)"}),
            "noise_sd": ((), NOISE_SD, {"units": "1", "long_name": "standard deviation of the added noise"}),
        },
        coords={
            "step": ("step", np.arange(gamma.size), {"units": "1", "long_name": "annealing step (one amplitude each)"}),
            "tap_amplitude": ("step", gamma, AMPLITUDE_ATTRS),
            "branch": ("step", branch, {"units": "1", "long_name": "branch: irreversible (first ramp) or reversible"}),
            "ramp": ("step", direction, {"units": "1", "long_name": "ramp direction of the amplitude: up or down"}),
        },
        attrs=common_attrs(
            "annealing", formula, ANNEALING_RULES,
            "after Nowak et al., PRE 57, 1971 (1998) (annealing: amplitude ramped up, then down)", seed,
        ),
    )


def common_attrs(name, formula, rules, reference, seed) -> dict:
    return {
        "title": f"synthetic {name} compaction data (generated, not measured)",
        "synthetic": 1,
        "generating_law": formula,
        "generating_parameters": json.dumps(rules),
        "noise_model": NOISE_MODEL.format(sd=NOISE_SD),
        "seed": seed,
        "reference": reference,
        "source": "scripts/make_datasets.py (mesocompaction)",
    }


def build() -> dict[str, xr.Dataset]:
    """Every shipped dataset by name; each has its own seed (the year of its reference)."""
    return {
        "knight": tapping_dataset(
            name="knight", law=knight_law, parameters=knight_parameters, rules=KNIGHT_RULES, seed=1995,
            formula="rho(t) = rho_f - delta_rho_inf / [1 + B ln(1 + t/tau)]", units=["1", "1", "1", "1"],
            reference="Knight et al., PRE 51, 3957 (1995)",
        ),
        "kww": tapping_dataset(
            name="kww", law=kww_law, parameters=kww_parameters, rules=KWW_RULES, seed=2002,
            formula="rho(n) = rho_inf - (rho_inf - rho_0) exp[-(n/tau)^beta]", units=["1", "1", "1", "1"],
            reference="Philippe & Bideau, EPL 60, 677 (2002)",
        ),
        "annealing": annealing_dataset(seed=1998),
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(montecarlo.datasets.__file__).parent,
                        help="directory to write the NetCDF files into")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for name, ds in build().items():
        path = args.out / f"{name}.nc"
        ds.to_netcdf(path)
        print(f"wrote {path} ({path.stat().st_size / 1e3:.1f} kB)")


if __name__ == "__main__":
    main()
