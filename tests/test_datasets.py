"""The shipped synthetic datasets: loaders, ranges, provenance, regeneration, and the fits on them."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from montecarlo import datasets, fit

ROOT = Path(__file__).resolve().parents[1]
LOADERS = {"knight": datasets.load_knight, "kww": datasets.load_kww, "annealing": datasets.load_annealing}


def test_list_datasets_names_every_loader():
    assert datasets.list_datasets() == sorted(LOADERS)


@pytest.mark.parametrize("name", sorted(LOADERS))
def test_labelled_synthetic_and_in_range(name):
    ds = LOADERS[name]()
    assert isinstance(ds, xr.Dataset)
    for var in ds.variables:
        assert {"units", "long_name"} <= set(ds[var].attrs), var
    assert ds.attrs["synthetic"] == 1 and "synthetic" in ds.attrs["title"]
    assert json.loads(ds.attrs["generating_parameters"])
    assert ds.attrs["generating_law"] and "Gaussian" in ds.attrs["noise_model"]
    assert isinstance(ds.attrs["seed"], (int, np.integer))
    # docs/model.md: Gamma about 1.4 to 6.8, densities about 0.58 to 0.64;
    # the noise (sd 0.001) may carry a value up to ~0.004 past that.
    amplitude = ds["tap_amplitude"]
    assert amplitude.min() == pytest.approx(1.4) and amplitude.max() == pytest.approx(6.8)
    assert 0.575 < float(ds["density"].min()) and float(ds["density"].max()) < 0.645
    assert (Path(datasets.__file__).parent / f"{name}.nc").stat().st_size < 500_000


@pytest.mark.parametrize("name", ["knight", "kww"])
def test_tapping_series_layout(name):
    ds = LOADERS[name]()
    assert ds["density"].dims == ("tap_amplitude", "tap")
    assert ds.sizes["tap_amplitude"] >= 5
    taps = ds["tap"].values
    assert taps[0] == 0 and taps[-1] == 100_000
    # Log-sampled: each decade from 10 to 1e5 holds several samples.
    assert all(np.sum((taps >= 10**k) & (taps < 10 ** (k + 1))) >= 5 for k in range(1, 5))


def test_annealing_branches():
    ds = datasets.load_annealing()
    gamma, branch, density = ds["tap_amplitude"].values, ds["branch"].values, ds["density"].values
    first = branch == "irreversible"
    # The irreversible branch is the first ramp up; then the amplitude goes down and back up.
    assert first[: first.sum()].all() and np.all(np.diff(gamma[first]) > 0)
    assert set(ds["ramp"].values) == {"up", "down"}
    # Irreversible branch: from a loose start (below 0.59) the density rises on the first ramp.
    assert density[first][0] < 0.59 and density[first][0] + 0.02 < density[first].max()
    # Reversible branch: the steady density falls as the amplitude rises; slope
    # more than 5 of its standard errors below zero (least-squares line, noise from residuals).
    slope, cov = np.polyfit(gamma[~first], density[~first], 1, cov=True)
    assert slope[0] < -5 * np.sqrt(cov[0, 0])
    # Loose start lies well below the reversible density at the same amplitude (> 10 noise sd).
    at_start = (~first) & np.isclose(gamma, gamma[first][0])
    assert density[at_start].min() - density[first][0] > 10 * float(ds["noise_sd"])


def test_script_regenerates_the_shipped_files(tmp_path):
    subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "make_datasets.py"), "--out", str(tmp_path)],
        check=True, capture_output=True, timeout=120,
    )
    assert sorted(p.stem for p in tmp_path.glob("*.nc")) == datasets.list_datasets()
    for name, load in LOADERS.items():
        xr.testing.assert_identical(xr.load_dataset(tmp_path / f"{name}.nc"), load())


@pytest.mark.parametrize("name", ["knight", "kww"])
def test_fits_recover_the_generating_parameters(name):
    ds = LOADERS[name]()
    result = getattr(fit, name)(ds["density"], sigma=ds["noise_sd"])
    assert bool(result.converged.all())
    assert result.parameter.values.tolist() == ds.parameter.values.tolist()
    # Each |z| < 3 with probability 0.9973 for a correct fit; the seed is fixed, so this is deterministic.
    z = (result["value"] - ds["generating_value"]) / result["stderr"]
    assert bool((abs(z) < 3).all()), z.to_pandas()
