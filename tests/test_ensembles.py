"""Landscape ensembles: realizations from a recipe, seeds by identity, quenched averages."""

import numpy as np
import pytest
import xarray as xr

import landscape
import montecarlo
from landscape import Recipe
from montecarlo import Scene, Tapping
from _mesocompaction.seeding import child_seed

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
    scene's seed child (0, r), with walkers from the child (1, r): a scene with that
    fixed landscape and the child (1, r) as its seed (whose walkers use the seed itself)."""
    scene = _scene(2)
    ds = montecarlo.run(scene)
    assert child_seed(scene.seed, "landscape", 1).spawn_key == (0, 1)  # the documented path
    ls = RECIPE.build(np.random.SeedSequence(21, spawn_key=(0, 1)))
    assert ds.v_min.values[1] == ls.v_min and ds.v_mean.values[1] == ls.v_mean
    single = montecarlo.run(scene.replace(landscape=ls, realizations=1, seed=child_seed(scene.seed, "walkers", 1)))
    for name in ("positions", "energy", "energy_var", "density", "density_var"):
        np.testing.assert_array_equal(ds[name].values[1], single[name].values, err_msg=name)


@pytest.mark.parametrize("generator, params", [
    ("traps", {"n_sites": 400, "depth": 1.0}),
    ("gaussian_field", {"n_sites": 400, "correlation_length": 5.0, "amplitude": 2.0}),
])
def test_other_landscapes_run(generator, params):
    scene = _scene(2, landscape=Recipe(generator=generator, params=params), walkers=3000)
    ds = montecarlo.run(scene, engine="rejection_free")
    assert ds.sizes["realization"] == 2
    exact = montecarlo.run(scene.replace(observables=("energy", "density")), engine="exact")
    for r in range(2):
        ls = scene.landscape.build(child_seed(scene.seed, "landscape", r))
        assert ds.v_min.values[r] == ls.v_min and ds.v_mean.values[r] == ls.v_mean
        # The observables are those of the walkers' sites on realization r's own landscape
        # (up to the rounding of a sum of 3000 energies).
        e = ls.energy[ds.positions.values[r]]
        np.testing.assert_allclose(ds.energy.values[r], e.mean(axis=1), rtol=1e-12, atol=1e-12 * ls.energy_scale)
        np.testing.assert_allclose(ds.density.values[r], ls.density(e.mean(axis=1)), rtol=1e-12, atol=1e-12)
        # The master equation on the same landscape: the sampled mean within 5 standard
        # errors of the walkers' variance (independent walkers). Measured: at most 2.0 (traps) and
        # 3.3 (gaussian_field) SE over the 6 samples x 2 realizations; the exact curve at
        # temperature 1.5 instead of 1 would be 14 and 8 SE away.
        se = np.sqrt(ds.density_var.values[r] / scene.walkers)
        assert np.all(np.abs(ds.density.values[r] - exact.density.values[r]) <= 5 * se)
    # A uniform start is the site average: density exactly 0 by the definition of v_mean.
    np.testing.assert_allclose(exact.density.isel(tap=0), 0.0, atol=1e-12)
    # The walkers compact from the uniform start, by more than their standard error.
    gained = exact.density.isel(tap=-1).values
    assert np.all(gained > 5 * np.sqrt(ds.density_var.isel(tap=-1).values / scene.walkers))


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
