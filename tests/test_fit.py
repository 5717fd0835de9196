"""Fits of the compaction laws: parameter recovery with honest errors, broadcasting, failures, bad input."""

import logging

import numpy as np
import pytest
import xarray as xr

from montecarlo import fit

# The laws as REFERENCE.md section 2 writes them, independent of montecarlo.fit.
LAWS = {
    "knight": lambda t, rho_f, delta, b, tau: rho_f - delta / (1 + b * np.log(1 + t / tau)),
    "kww": lambda n, rho_inf, rho_0, tau, beta: rho_inf - (rho_inf - rho_0) * np.exp(-((n / tau) ** beta)),
    "loglinear": lambda t, a, b: a + b * np.log(t),
}
# Experiment-like values (REFERENCE.md 2: densities 0.58 to 0.64, up to 1e5 taps).
TRUE = {
    "knight": (0.635, 0.05, 0.6, 8.0),
    "kww": (0.63, 0.585, 300.0, 0.55),
    "loglinear": (0.59, 0.004),
}
TAPS = np.concatenate([[0.0], np.unique(np.geomspace(1, 1e5, 40).round())])
NOISE = 0.001


def taps_for(law):
    return TAPS[1:] if law == "loglinear" else TAPS


def synthetic(law, realizations, seed):
    t = taps_for(law)
    rng = np.random.default_rng(seed)
    y = LAWS[law](t, *TRUE[law]) + NOISE * rng.standard_normal((realizations, t.size))
    return xr.DataArray(
        y, dims=("realization", "tap"),
        coords={"tap": ("tap", t, {"units": "1", "long_name": "tap number"})},
        attrs={"units": "1", "long_name": "packing fraction"},
    )


@pytest.mark.parametrize("weighted", [True, False], ids=["sigma", "no-sigma"])
@pytest.mark.parametrize("law", sorted(LAWS))
def test_true_values_within_three_standard_errors(law, weighted):
    realizations = 200
    data = synthetic(law, realizations, seed=2024)
    result = getattr(fit, law)(data, sigma=NOISE if weighted else None)
    assert bool(result.converged.all())
    truth = xr.DataArray(list(TRUE[law]), dims="parameter", coords={"parameter": result.parameter})
    z = (result.value - truth) / result.stderr
    coverage = (abs(z) < 3).mean("realization")
    # With a correct covariance |z| < 3 has probability 0.9973 (Student-t with
    # >= 35 dof when sigma is estimated: about 0.995), so >= 95 % of 200 fits is a
    # loose bound; a covariance too small by 1.7x gives P(|z| < 1.76) = 0.92 and fails.
    assert bool((coverage >= 0.95).all()), coverage.to_series().to_dict()
    # The fitted curve is the reference formula at the fitted values.
    np.testing.assert_allclose(
        result.fitted.isel(realization=0), LAWS[law](taps_for(law), *result.value.isel(realization=0).values)
    )
    if weighted:
        # Correct noise: chi-square / dof has mean 1 and, over 200 fits, SE sqrt(2 / dof / 200).
        dof = int(result.degrees_of_freedom)
        assert abs(float(result.reduced_chi_square.mean()) - 1) < 5 * np.sqrt(2 / dof / realizations)


def test_broadcasts_over_other_dims_like_single_fits():
    data = synthetic("knight", 6, seed=3)
    grid = data.rename(realization="run").assign_coords(run=("run", np.arange(6), {"units": "1", "long_name": "run"}))
    grid = grid.coarsen(run=3).construct(run=("amplitude", "repeat")).transpose("tap", "repeat", "amplitude")
    result = fit.knight(grid, sigma=NOISE)
    assert result.value.dims == ("repeat", "amplitude", "parameter")
    assert result.covariance.dims == ("repeat", "amplitude", "parameter", "parameter_2")
    assert result.fitted.dims == ("repeat", "amplitude", "tap")
    for amplitude in range(2):
        for repeat in range(3):
            single = fit.knight(grid.isel(amplitude=amplitude, repeat=repeat), sigma=NOISE)
            point = result.isel(amplitude=amplitude, repeat=repeat)
            np.testing.assert_allclose(point.value, single.value, rtol=1e-10)
            np.testing.assert_allclose(point.covariance, single.covariance, rtol=1e-8)


def test_sigma_scales_errors_only_when_absolute():
    data = synthetic("kww", 1, seed=4).isel(realization=0)
    one = fit.kww(data, sigma=NOISE)
    two = fit.kww(data, sigma=2 * NOISE)
    along_tap = fit.kww(data, sigma=xr.full_like(data["tap"], 2 * NOISE, dtype=float))
    np.testing.assert_allclose(two.value, one.value, rtol=1e-6)
    np.testing.assert_allclose(two.stderr, 2 * one.stderr, rtol=1e-5)
    np.testing.assert_allclose(along_tap.stderr, two.stderr, rtol=1e-10)
    assert one.attrs["absolute_sigma"] == 1 and one.chi_square.attrs["units"] == "1"
    relative = fit.kww(data)
    assert relative.attrs["absolute_sigma"] == 0 and relative.chi_square.attrs["units"] == "(1)^2"


def test_a_failed_fit_is_flagged_not_silent(caplog):
    good = synthetic("knight", 1, seed=5).isel(realization=0)
    flat = xr.full_like(good, 0.6)  # no compaction: B and tau are undetermined
    data = xr.concat([good, flat], dim="run")
    with caplog.at_level(logging.WARNING, logger="montecarlo.fit"):
        result = fit.knight(data, sigma=NOISE)
    assert result.converged.values.tolist() == [True, False]
    assert np.isfinite(result.value.isel(run=0)).all()
    for name in ("value", "stderr", "covariance", "fitted", "chi_square", "r_squared"):
        assert np.isnan(result[name].isel(run=1)).all(), name
    assert "knight fit" in caplog.text and "1 of 2 fits failed" in caplog.text


def test_result_is_labelled_and_round_trips(tmp_path):
    result = fit.knight(synthetic("knight", 2, seed=6), sigma=NOISE)
    assert result.parameter.values.tolist() == ["rho_f", "delta_rho_inf", "B", "tau"]
    assert result.parameter_units.values.tolist() == ["1", "1", "1", "1"]
    for name in list(result.variables):
        assert {"units", "long_name"} <= set(result[name].attrs), name
    assert 0.99 < float(result.r_squared.min()) <= 1
    assert int(result.degrees_of_freedom) == TAPS.size - 4
    path = tmp_path / "fit.nc"
    result.to_netcdf(path)
    xr.testing.assert_identical(xr.load_dataset(path), result)


def test_user_start_and_bounds():
    data = synthetic("kww", 1, seed=7).isel(realization=0)
    result = fit.kww(data, sigma=NOISE, p0={"beta": 0.3}, bounds={"beta": (0.2, 0.5)})
    assert bool(result.converged)
    # True beta (0.55) lies outside the bounds: the fit ends on the upper one.
    assert float(result.value.sel(parameter="beta")) == pytest.approx(0.5, abs=1e-6)


@pytest.mark.parametrize(
    "call, error, words",
    [
        (lambda d: fit.knight(d.values), TypeError, "data must be an xarray.DataArray"),
        (lambda d: fit.knight(d, dim="time"), ValueError, "dim must be one of the data's dimensions"),
        (lambda d: fit.knight(d.drop_vars("tap")), ValueError, "must have a coordinate along dim 'tap'"),
        (lambda d: fit.knight(d.isel(tap=slice(0, 4))), ValueError, "at least 5 distinct values of 'tap'"),
        (lambda d: fit.knight(d.where(d.tap != d.tap[5])), ValueError, "data must be finite everywhere"),
        (lambda d: fit.knight(d.assign_coords(tap=-d.tap)), ValueError, r"data\['tap'\] must be >= 0"),
        (lambda d: fit.loglinear(d), ValueError, r"data\['tap'\] must be > 0 for the loglinear law"),
        (lambda d: fit.knight(d, sigma=0.0), ValueError, "sigma must be finite and > 0"),
        (lambda d: fit.knight(d, sigma="0.1"), TypeError, "sigma must be a positive number"),
        (lambda d: fit.knight(d, sigma=xr.DataArray([1.0], dims="x")), ValueError, "sigma must only have dimensions"),
        (lambda d: fit.knight(d, p0={"rho": 0.6}), ValueError, "p0 must be keyed by parameters"),
        (lambda d: fit.knight(d, p0={"tau": -1.0}), ValueError, r"p0\['tau'\] must lie within its bounds"),
        (lambda d: fit.knight(d, p0={"tau": float("nan")}), ValueError, r"p0\['tau'\] must not be NaN"),
        (lambda d: fit.knight(d, bounds={"B": (2.0, 1.0)}), ValueError, r"bounds\['B'\] must have lower < upper"),
        (lambda d: fit.knight(d, bounds={"B": 1.0}), ValueError, r"bounds\['B'\] must be a \(lower, upper\) pair"),
        (lambda d: fit.fit_law(d, "knight"), TypeError, "law must be a montecarlo.fit.Law"),
    ],
)
def test_bad_input(call, error, words):
    data = synthetic("knight", 2, seed=8)
    with pytest.raises(error, match=words):
        call(data)
