"""Scans: a grid of runs as one Dataset, seeds by identity."""

import numpy as np
import pytest
import xarray as xr

import landscape
import montecarlo
from montecarlo import Scene, Tapping
from montecarlo.scans import _point_scene, scan

SCENE = Scene(landscape=landscape.sinai(300, seed=1), walkers=300,
              protocol=Tapping(temperature=1.0, taps=200), samples=10, seed=17)


def test_grid_dimensions_and_points_equal_single_runs():
    ds = scan(SCENE, temperature=[0.5, 1.5], steps_per_tap=[1, 3], progress=False)
    assert ds.density.dims == ("temperature", "steps_per_tap", "tap")
    assert ds.temperature.attrs["units"] == "epsilon"
    point = {"temperature": 1.5, "steps_per_tap": 3}
    single = montecarlo.run(_point_scene(SCENE, point))
    np.testing.assert_array_equal(ds.energy.sel(**point).values, single.energy.values)


def test_adding_points_leaves_the_others_unchanged():
    small = scan(SCENE, temperature=[1.0, 2.0], progress=False)
    large = scan(SCENE, temperature=[0.3, 2.0, 1.0, 4.0], progress=False)
    xr.testing.assert_equal(small.energy, large.energy.sel(temperature=[1.0, 2.0]))
    assert not np.array_equal(large.energy.sel(temperature=1.0), large.energy.sel(temperature=2.0))


@pytest.mark.parametrize(
    "grid, words",
    [
        ({}, "at least one field"),
        ({"taps": [1, 2]}, "scan field must be one of"),
        ({"temperature": []}, "non-empty sequence"),
        ({"temperature": [1.0, 1.0]}, "must not repeat"),
        ({"temperature": [1.0, -1.0]}, "temperature must be > 0"),
    ],
)
def test_bad_scans(grid, words):
    with pytest.raises(ValueError, match=words):
        scan(SCENE, progress=False, **grid)
