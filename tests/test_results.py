"""Result conventions: units, provenance attrs, NetCDF round trip."""

import json
import numbers

import numpy as np
import xarray as xr

import landscape
import montecarlo
from montecarlo import Scene, Tapping


def _run(**kw):
    ls = landscape.sinai(200, seed=2)
    scene = Scene(landscape=ls, walkers=300, protocol=Tapping(temperature=0.7, taps=500, steps_per_tap=2),
                  observables=("energy", "density", "positions"), samples=12, seed=8, **kw)
    return scene, montecarlo.run(scene)


def test_every_variable_and_coordinate_has_units_and_long_name():
    _, ds = _run()
    for name, var in {**ds.data_vars, **ds.coords}.items():
        assert var.attrs.get("units"), name
        assert var.attrs.get("long_name"), name
    assert set(ds.data_vars) == {"energy", "energy_var", "density", "density_var", "positions"}
    assert ds.positions.dims == ("tap", "walker")
    np.testing.assert_array_equal(ds.step.values, 2 * ds.tap.values)


def test_only_requested_observables():
    ls = landscape.sinai(200, seed=2)
    scene = Scene(landscape=ls, walkers=10, protocol=Tapping(temperature=1.0, taps=10), observables=("density",))
    ds = montecarlo.run(scene)
    assert set(ds.data_vars) == {"density", "density_var"} and "walker" not in ds.dims


def test_provenance_attrs_are_netcdf_safe_and_describe_the_scene():
    scene, ds = _run()
    for key, value in ds.attrs.items():
        assert isinstance(value, (str, numbers.Number)) and not isinstance(value, bool), key
    assert ds.attrs["engine"] == "metropolis"
    assert ds.attrs["version"] == montecarlo.__version__
    assert ds.attrs["seed_entropy"] == "8"
    recorded = json.loads(ds.attrs["scene"])
    assert recorded["landscape"]["generator"] == "sinai" and recorded["landscape"]["n_sites"] == 200
    assert recorded["protocol"] == {"kind": "tapping", "temperature": 0.7, "taps": 500, "steps_per_tap": 2,
                                    "quench": False}
    assert recorded["samples"] == list(ds.tap.values)
    assert "energy" not in json.dumps(recorded["landscape"])  # described, never embedded


def test_netcdf_round_trip(tmp_path):
    _, ds = _run()
    path = tmp_path / "run.nc"
    ds.to_netcdf(path)
    with xr.open_dataset(path) as back:
        xr.testing.assert_identical(ds, back.load())


def test_hand_made_landscape_is_described_by_hash():
    ls = landscape.Landscape(energy=np.linspace(0.0, 1.0, 30) ** 2)
    scene = Scene(landscape=ls, walkers=5, protocol=Tapping(temperature=1.0, taps=3), seed=1)
    recorded = json.loads(montecarlo.run(scene).attrs["scene"])
    assert recorded["landscape"]["n_sites"] == 30 and len(recorded["landscape"]["sha256"]) == 64
