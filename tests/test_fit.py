"""Fits of the compaction laws: parameter recovery with honest errors, broadcasting, failures, bad input."""

import logging

import numpy as np
import pytest
import xarray as xr

from montecarlo import fit

# The laws as docs/model.md writes them, independent of montecarlo.fit.
LAWS = {
    "knight": lambda t, rho_f, delta, b, tau: rho_f - delta / (1 + b * np.log(1 + t / tau)),
    "kww": lambda n, rho_inf, rho_0, tau, beta: rho_inf - (rho_inf - rho_0) * np.exp(-((n / tau) ** beta)),
    "loglinear": lambda t, a, b: a + b * np.log(t),
}
# Experiment-like values (docs/model.md: densities 0.58 to 0.64, up to 1e5 taps).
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
    assert set(result.reason.values.tolist()) == {""}
    assert bool(np.isfinite(result.chi_square).all())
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
    assert result.reason.values.tolist()[0] == ""
    assert "undetermined" in result.reason.values.tolist()[1]
    assert np.isfinite(result.value.isel(run=0)).all()
    # The best curve of the flat run stands (finite values, curve and chi-square, so a
    # comparison of laws never meets a NaN); only the errors of its parameters are unknown.
    for name in ("value", "fitted", "chi_square", "aic", "bic"):
        assert np.isfinite(result[name].isel(run=1)).all(), name
    for name in ("stderr", "covariance"):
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


def test_a_fit_at_a_bound_is_kept_but_not_converged(caplog):
    data = synthetic("kww", 1, seed=7).isel(realization=0)
    with caplog.at_level(logging.WARNING, logger="montecarlo.fit"):
        result = fit.kww(data, sigma=NOISE, p0={"beta": 0.3}, bounds={"beta": (0.2, 0.5)})
    # True beta (0.55) lies outside the bounds: the best fit within them ends on the
    # upper one, which the data did not choose.
    assert not bool(result.converged)
    assert str(result.reason.values) == "beta at its upper bound 0.5"
    assert float(result.value.sel(parameter="beta")) == pytest.approx(0.5, rel=fit.BOUND_RTOL)
    # The constrained fit is kept, so every summary is finite.
    for name in ("value", "stderr", "covariance", "fitted", "chi_square", "reduced_chi_square", "r_squared"):
        assert bool(np.isfinite(result[name]).all()), name
    assert "beta at its upper bound 0.5" in caplog.text


def test_doubt_rules_at_a_bound_and_huge_stderr():
    # The rules of fit_law's converged flag, checked directly: no well-posed series of the
    # shipped laws lands on a huge-but-finite standard error.
    doubts = fit._laws._doubts
    args = dict(names=["tau", "b"], lower=np.array([0.0, -np.inf]), upper=np.array([np.inf, np.inf]))
    # A bound at 0 takes its scale from the starting value: 1e-6 * 300.
    assert doubts(value=np.array([2e-4, 1.0]), stderr=np.array([1e-4, 1.0]), start=np.array([300.0, 1.0]), **args) \
        == "tau at its lower bound 0.0"
    assert doubts(value=np.array([4e-4, 1.0]), stderr=np.array([1e-4, 1.0]), start=np.array([300.0, 1.0]), **args) == ""
    assert doubts(value=np.array([10.0, 1e-3]), stderr=np.array([1.0, 1.1]), start=np.array([300.0, 1.0]), **args) \
        == "b undetermined (stderr 1.1 > 1000 |value|, value 0.001)"
    # the shipped DEM reference's free KWW fit at phi_max = 0.8: beta = 4.73 +- 2250 within bounds 0.02..5
    bounded = dict(names=["beta"], lower=np.array([0.02]), upper=np.array([5.0]))
    assert doubts(value=np.array([4.73]), stderr=np.array([2250.0]), start=np.array([1.0]), **bounded) \
        == "beta undetermined (stderr 2.25e+03 wider than its bounds 0.02..5, value 4.73)"
    assert doubts(value=np.array([4.73]), stderr=np.array([2.0]), start=np.array([1.0]), **bounded) == ""


def test_fixed_parameters_stay_at_their_value_with_zero_stderr():
    data = synthetic("kww", 50, seed=9)
    tau = TRUE["kww"][2]
    result = fit.kww(data, sigma=NOISE, fixed={"tau": tau})
    assert bool(result.converged.all())
    assert bool((result.value.sel(parameter="tau") == tau).all())
    assert bool((result.stderr.sel(parameter="tau") == 0).all())
    covariance = result.covariance
    assert bool((covariance.sel(parameter="tau") == 0).all() and (covariance.sel(parameter_2="tau") == 0).all())
    assert int(result.degrees_of_freedom) == TAPS.size - 3
    assert result.parameter_fixed.values.tolist() == [False, False, True, False]
    free = result.sel(parameter=["rho_inf", "rho_0", "beta"])
    truth = xr.DataArray([TRUE["kww"][k] for k in (0, 1, 3)], dims="parameter", coords={"parameter": free.parameter})
    # Gaussian errors, fixed seed: each free parameter within 3 standard errors of the truth
    # in at least 95 % of the 50 fits (|z| < 3 has probability 0.9973 for a right covariance).
    coverage = (abs(free.value - truth) / free.stderr < 3).mean("realization")
    assert bool((coverage >= 0.95).all()), coverage.to_series().to_dict()


def test_any_dim_name_with_a_law_of_ones_own():
    line = fit.Law(
        name="line", formula="y(x) = a + b x", parameters=("a", "b"), long_names=("intercept", "slope"),
        parameter_units=("data", "data"), function=lambda x, a, b: a + b * x,
        start=lambda x, y, w: [0.0, 0.0], bounds=((-np.inf, np.inf), (-np.inf, np.inf)),
    )
    x = np.linspace(0.1, 1.0, 12)
    noise = 0.01 * np.random.default_rng(10).standard_normal(x.size)
    data = xr.DataArray(2.0 + 0.5 * x + noise, dims="phi", coords={"phi": x})
    result = fit.fit_law(data, line, dim="phi", sigma=0.01, fixed={"b": 0.5})
    assert bool(result.converged) and result.fitted.dims == ("phi",)
    assert float(result.value.sel(parameter="a")) == pytest.approx(2.0, abs=3 * float(result.stderr.sel(parameter="a")))
    assert float(result.stderr.sel(parameter="b")) == 0.0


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
        (lambda d: fit.knight(d, fixed={"rho": 0.6}), ValueError, "fixed must be keyed by parameters"),
        (lambda d: fit.knight(d, fixed={"tau": float("nan")}), ValueError, r"fixed\['tau'\] must not be NaN"),
        (lambda d: fit.knight(d, fixed={"tau": -1.0}), ValueError, r"fixed\['tau'\] must lie within its bounds"),
        (lambda d: fit.knight(d, p0={"tau": 5.0}, fixed={"tau": 5.0}), ValueError,
         r"p0\['tau'\] must not be given for a fixed parameter"),
        (lambda d: fit.loglinear(d.isel(tap=slice(1, None)), fixed={"a": 0.6, "b": 0.0}), ValueError,
         "fixed must leave at least one parameter of the loglinear law free"),
    ],
)
def test_bad_input(call, error, words):
    data = synthetic("knight", 2, seed=8)
    with pytest.raises(error, match=words):
        call(data)
