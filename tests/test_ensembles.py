"""Landscape ensembles: realizations from a recipe, seeds by identity, quenched averages."""

import numpy as np
import pytest
import xarray as xr

import landscape
import montecarlo
from landscape import Recipe
from montecarlo import Scene, Tapping

RECIPE = Recipe(generator="sinai", params={"n_sites": 500, "step": 1.0})


def _scene(realizations, **kw):
    fields = dict(landscape=RECIPE, realizations=realizations, walkers=300, seed=21, samples=6,
                  protocol=Tapping(temperature=1.0, taps=300), observables=("energy", "density", "positions"))
    fields.update(kw)
    return Scene(**fields)


def test_realization_dimension_and_quenched_averages(tmp_path):
    ds = montecarlo.run(_scene(3))
    assert ds.density.dims == ("realization", "tap") and ds.positions.dims == ("realization", "tap", "walker")
    np.testing.assert_allclose(ds.density_quenched, ds.density.mean("realization"))
    np.testing.assert_allclose(ds.density_quenched_sem, ds.density.std("realization", ddof=1) / np.sqrt(3))
    # Each realization's density uses its own landscape's v_min and v_mean.
    nu = 1 - (ds.energy - ds.v_min) / (ds.v_mean - ds.v_min)
    np.testing.assert_allclose(ds.density, nu)
    assert len(set(ds.v_min.values)) == 3  # independent landscapes
    ds.to_netcdf(tmp_path / "r.nc")
    with xr.open_dataset(tmp_path / "r.nc") as back:
        xr.testing.assert_identical(ds, back.load())


def test_adding_realizations_leaves_the_others_unchanged():
    two, four = montecarlo.run(_scene(2)), montecarlo.run(_scene(4))
    xr.testing.assert_identical(two.positions, four.positions.isel(realization=slice(0, 2)))


def test_a_realization_is_the_run_on_its_landscape():
    """Realization r is exactly a run on the landscape the recipe builds from the
    scene's seed child (0, r), with walkers from the child (1, r)."""
    scene = _scene(2)
    ds = montecarlo.run(scene)
    seq = np.random.SeedSequence(21, spawn_key=(0, 1))
    ls = landscape.sinai(500, step=1.0, seed=seq)
    np.testing.assert_array_equal(ds.v_min.values[1], ls.v_min)
    from montecarlo import engines
    from _mesocompaction.seeding import child_key

    single = engines._run_on(scene, ls, child_key(scene.seed, 1, 1), "metropolis", False)
    np.testing.assert_array_equal(ds.positions.values[1], single.positions.values)


@pytest.mark.parametrize("generator, params", [
    ("traps", {"n_sites": 400, "depth": 1.0}),
    ("gaussian_field", {"n_sites": 400, "correlation_length": 5.0, "amplitude": 2.0}),
])
def test_other_landscapes_run(generator, params):
    scene = _scene(2, landscape=Recipe(generator=generator, params=params))
    ds = montecarlo.run(scene, engine="rejection_free")
    assert np.isfinite(ds.density).all() and ds.sizes["realization"] == 2


@pytest.mark.parametrize("kwargs, error, words", [
    ({"realizations": 0}, ValueError, "realizations must be >= 1"),
    ({"realizations": 2, "landscape": landscape.sinai(50, seed=1)}, ValueError, "realizations must be 1 for a fixed"),
    ({"realizations": 1.5}, TypeError, "realizations must be an integer"),
    ({"start": 600}, ValueError, r"start must be a site in 0..499"),
])
def test_bad_ensembles(kwargs, error, words):
    with pytest.raises(error, match=words):
        _scene(**{"realizations": 2, **kwargs})


@pytest.mark.parametrize("kwargs, words", [
    ({"generator": "perlin"}, "generator must be one of 'sinai', 'traps', 'gaussian_field'"),
    ({"generator": "sinai", "params": {"n_sites": 10, "stepp": 1.0}}, "unexpected keyword argument 'stepp'"),
    ({"generator": "sinai", "params": {"n_sites": 10, "seed": 3}}, "must not hold a seed"),
    ({"generator": "sinai", "params": {"step": 1.0}}, "missing a required argument: 'n_sites'"),
    ({"generator": "sinai", "params": {"n_sites": 10, "step": -1.0}}, "step must be > 0"),
    ({"generator": "sinai", "params": {"n_sites": 10**13}}, "needs about"),
])
def test_bad_recipes(kwargs, words):
    with pytest.raises(ValueError, match=words):
        Recipe(**kwargs)
