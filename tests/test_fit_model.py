"""fit.model, fit.compare and fit.read_series: recovery, coverage, identifiability, errors."""

import numpy as np
import pytest
import xarray as xr

import landscape
import montecarlo
from montecarlo import fit

TAPS = np.unique(np.geomspace(1, 3000, 10).round().astype(int))
TAPS = np.concatenate([[0], TAPS])
TRUE = {"temperature": 0.6, "rho_loose": 0.58, "rho_dense": 0.64}
NOISE = 5e-4


def small_scene(**changes):
    scene = montecarlo.Scene(landscape=landscape.sinai(100, seed=1), walkers=1000,
                             protocol=montecarlo.Tapping(temperature=1.0, taps=int(TAPS.max())), seed=1)
    return scene.replace(**changes)


def model_curve(scene, temperature, taps=TAPS, engine="exact"):
    one = scene.replace(protocol=montecarlo.Tapping(temperature=temperature, taps=int(taps.max()),
                                                    steps_per_tap=scene.protocol.steps_per_tap),
                        samples=list(taps))
    nu = montecarlo.run(one, engine=engine).density.sel(tap=taps)
    if "realization" in nu.dims:
        nu = nu.isel(realization=0)
    return nu.drop_vars([c for c in nu.coords if c not in nu.dims])


def measured(nu, seed, noise=NOISE):
    rng = np.random.default_rng(seed)
    rho = TRUE["rho_loose"] + (TRUE["rho_dense"] - TRUE["rho_loose"]) * nu
    return (rho + rng.normal(0.0, noise, nu.shape)).assign_attrs(units="1")


@pytest.fixture(scope="module")
def truth():
    return model_curve(small_scene(), TRUE["temperature"])


def test_recovery_and_coverage_over_50_seeds(truth):
    # Each of the three parameters must lie within 2 stderr of the truth in at least 90 % of
    # 50 noisy copies (the requirement; 95.4 % expected for Gaussian errors, and a
    # binomial standard deviation of 3 % on 50 trials) and within 3 stderr in every one of
    # them but at most 2 (0.27 % expected each, so 2 of 150 is already 5x the expectation).
    scene = small_scene()
    within2 = {name: 0 for name in TRUE}
    beyond3 = 0
    for seed in range(50):
        result = fit.model(measured(truth, seed), scene, free={"temperature": (0.05, 5.0)}, sigma=NOISE)
        assert bool(result.converged), str(result.reason.values)
        for name, true in TRUE.items():
            pull = abs(float(result.value.sel(parameter=name)) - true) / float(result.stderr.sel(parameter=name))
            within2[name] += pull <= 2
            beyond3 += pull > 3
    assert min(within2.values()) >= 45, within2
    assert beyond3 <= 2


def test_chi_square_aic_and_bic_of_a_good_fit(truth):
    result = fit.model(measured(truth, 99), small_scene(), free={"temperature": (0.05, 5.0)}, sigma=NOISE)
    n, k = TAPS.size, 3
    assert int(result.degrees_of_freedom) == n - k
    # chi-square of n - k degrees of freedom: within 4 standard deviations sqrt(2 (n - k)).
    assert abs(float(result.chi_square) - (n - k)) < 4 * np.sqrt(2 * (n - k))
    assert float(result.aic) == pytest.approx(float(result.chi_square) + 2 * k)
    assert float(result.bic) == pytest.approx(float(result.chi_square) + k * np.log(n))
    assert result.fitted.dims == ("tap",) and result.model_stderr.max() == 0  # exact: no sampling noise
    assert result.attrs["engine"] == "exact"
    for name in result.variables:
        assert {"units", "long_name"} <= set(result[name].attrs), name


def test_fixed_ends_are_kept_and_not_counted(truth):
    result = fit.model(measured(truth, 3), small_scene(), free={"temperature": (0.05, 5.0)}, sigma=NOISE,
                       fixed={"rho_loose": TRUE["rho_loose"]})
    assert float(result.value.sel(parameter="rho_loose")) == TRUE["rho_loose"]
    assert float(result.stderr.sel(parameter="rho_loose")) == 0
    assert bool(result.parameter_fixed.sel(parameter="rho_loose"))
    assert int(result.degrees_of_freedom) == TAPS.size - 2


def test_a_degenerate_set_up_is_reported_with_the_determined_combination():
    # On a Sinai landscape the energies scale with the step, so the chain depends on
    # temperature / step only: both free is degenerate by construction.
    recipe = landscape.Recipe(generator="sinai", params={"n_sites": 100, "step": 1.0})
    scene = small_scene(landscape=recipe)
    data = measured(model_curve(scene, TRUE["temperature"]), 5)
    result = fit.model(data, scene, free={"temperature": (0.05, 5.0), "step": (0.2, 5.0)}, sigma=NOISE)
    assert not bool(result.converged)
    assert "temperature, step undetermined" in str(result.reason.values)
    assert result.identifiable.values.tolist() == [False, False, True, True]
    assert np.isnan(result.value.sel(parameter=["temperature", "step"])).all()
    assert np.isfinite(result.best_fit).all()
    assert result.combination.values.tolist() == ["temperature^1 * step^-1"]
    ratio, se = float(result.combination_value[0]), float(result.combination_stderr[0])
    assert abs(ratio - TRUE["temperature"]) < 3 * se


def test_steps_per_tap_trades_off_with_temperature_in_the_log_regime():
    # Only the logarithmic stretch of the curve (taps 100 to 1e4, far from equilibrium on
    # 2000 sites): nu ~ (4/3) T / dV ln(t s / t0), so steps_per_tap is not determined.
    scene = montecarlo.Scene(landscape=landscape.sinai(2000, seed=3), walkers=1000, seed=1,
                             protocol=montecarlo.Tapping(temperature=0.5, taps=10**4, steps_per_tap=10))
    taps = np.unique(np.geomspace(100, 1e4, 8).round().astype(int))
    data = measured(model_curve(scene, 0.5, taps), 1, noise=3e-4)
    result = fit.model(data, scene, free={"temperature": (0.05, 5.0), "steps_per_tap": (1, 1000)},
                       sigma=3e-4, candidates=4, progress=False)
    assert not bool(result.converged)
    assert not bool(result.identifiable.sel(parameter="steps_per_tap"))
    assert "steps_per_tap" in str(result.reason.values) and "undetermined" in str(result.reason.values)
    profile = result.profile_chi_square.values
    assert profile.size == 4 and np.ptp(profile) < 10  # flat within a few units over 3 decades of s


def test_global_fit_with_a_power_map_over_amplitudes():
    scene = small_scene()
    amplitudes = np.array([1.0, 2.0, 4.0])
    exponent, t_ref = 0.8, 0.5  # the reference amplitude is the geometric mean, 2
    curves = [model_curve(scene, t_ref * (a / 2.0) ** exponent) for a in amplitudes]
    nu = xr.concat(curves, dim="tap_amplitude").assign_coords(tap_amplitude=amplitudes)
    data = measured(nu, 11)
    result = fit.model(data, scene, free={"temperature_ref": (0.05, 5.0), "temperature_exponent": (-3.0, 3.0)},
                       temperature_map="power", sigma=NOISE)
    assert bool(result.converged), str(result.reason.values)
    assert result.attrs["curve_ref"] == pytest.approx(2.0)
    for name, true in (("temperature_ref", t_ref), ("temperature_exponent", exponent)):
        assert abs(float(result.value.sel(parameter=name)) - true) < 3 * float(result.stderr.sel(parameter=name))
    assert result.fitted.dims == ("tap_amplitude", "tap")
    assert result.model_temperature.dims == ("tap_amplitude",)
    assert np.all(np.diff(result.model_temperature.values) > 0)


def test_a_sampling_engine_puts_its_noise_in_the_budget(truth):
    scene = small_scene(walkers=2000)
    data = measured(truth, 21)
    result = fit.model(data, scene, free={"temperature": (0.05, 5.0)}, sigma=NOISE, engine="metropolis")
    assert result.attrs["engine"] == "metropolis"
    assert float(result.model_stderr.max()) > 0
    value, se = float(result.value.sel(parameter="temperature")), float(result.stderr.sel(parameter="temperature"))
    assert abs(value - TRUE["temperature"]) < 3 * se
    # the errors include the model's: wider than the noise-free engine's on the same data
    exact = fit.model(data, small_scene(), free={"temperature": (0.05, 5.0)}, sigma=NOISE)
    assert se > float(exact.stderr.sel(parameter="temperature"))


@pytest.mark.parametrize("kwargs, message", [
    (dict(free={"temprature": (0.1, 1)}), "free must be keyed by parameters among"),
    (dict(free={"temperature": (1.0, 0.1)}), "must have low < high"),
    (dict(free={"temperature": (0.1, 1)}, fixed={"temperature": 0.5}), "either free or fixed"),
    (dict(free={"step": (0.1, 1)}), "needs scene.landscape to be a landscape.Recipe"),
    (dict(free={"temperature": (0.1, 1)}, temperature_map="power"), "needs several curves"),
    (dict(free={"quench": (True,)}), "free['quench'] must be (False, True)"),
    (dict(free={"rho_loose": (0.5, 0.6)}), "always fitted"),
    (dict(free={"temperature": (0.1, 1)}, p0={"temperature": 7.0}), "p0['temperature'] must lie within"),
    (dict(free={"temperature": (0.1, 1)}, sigma=-1.0), "sigma must be finite and > 0"),
])
def test_bad_input_is_refused_before_any_run(truth, kwargs, message):
    with pytest.raises(ValueError) as info:
        fit.model(measured(truth, 0), small_scene(), **kwargs)
    assert message in str(info.value)


def test_taps_must_be_integers(truth):
    data = measured(truth, 0).assign_coords(tap=TAPS + 0.5)
    with pytest.raises(ValueError, match="must hold taps, integers >= 0"):
        fit.model(data, small_scene(), free={"temperature": (0.1, 1)})


def test_compare_ranks_the_model_first_on_its_own_curves(truth):
    data = measured(truth, 7)
    table = fit.compare(data, small_scene(), free={"temperature": (0.05, 5.0)}, sigma=NOISE)
    assert table.fit.values.tolist() == ["model", "knight", "kww", "loglinear"]
    assert table.attrs["points"].startswith("tap > 0 only")
    assert int(table.aic_rank.sel(fit="model")) == 1
    assert np.all(np.isfinite(table.chi_square.sel(fit=["model", "loglinear"])))
    assert not np.any(np.isnan(table.chi_square)) and not np.any(np.isnan(table.aic))
    assert float(table.delta_aic.sel(fit="model")) == 0
    xr.testing.assert_allclose(table.residual.sel(fit="model"), data.sel(tap=data.tap > 0)
                               - table.fitted.sel(fit="model"))


def test_compare_never_gives_a_nan_chi_square():
    # Knight's law cross-fitted to the stretched-exponential series: several curves leave
    # its parameters undetermined; the table says so with finite (or, for a failed fit,
    # infinite) chi-square, never NaN.
    ds = montecarlo.datasets.load_kww()
    table = fit.compare(ds.density, sigma=float(ds.noise_sd))
    assert not np.any(np.isnan(table.chi_square.values))
    for name in table.fit.values:
        converged = bool(table.converged.sel(fit=name))
        assert converged == (str(table.reason.sel(fit=name).values) == "")
    assert not bool(table.converged.sel(fit="knight"))
    assert "undetermined" in str(table.reason.sel(fit="knight").values)


def test_read_series_one_and_several_curves(tmp_path):
    path = tmp_path / "one.csv"
    path.write_text("taps,phi,err,note\n100,0.601,0.001,x\n0,0.580,0.002,y\n10,0.592,0.001,z\n")
    ds = fit.read_series(path, time="taps", value="phi", stderr="err")
    assert ds.phi.dims == ("tap",) and ds.tap.values.tolist() == [0, 10, 100]
    assert ds.phi.values.tolist() == [0.580, 0.592, 0.601] and ds.stderr.values.tolist() == [0.002, 0.001, 0.001]
    path = tmp_path / "two.csv"
    path.write_text("gamma,tap,rho\n2,0,0.58\n2,10,0.59\n4,10,0.60\n4,0,0.58\n")
    ds = fit.read_series(path, value="rho", curve="gamma")
    assert ds.rho.dims == ("gamma", "tap") and ds.rho.sel(gamma=4, tap=10) == 0.60


@pytest.mark.parametrize("text, kwargs, message", [
    ("tap,rho\n0,0.5\n", dict(value="density"), "must have the columns ['density']"),
    ("tap,density\n0,abc\n", {}, "line 2, column 'density': not a number"),
    ("tap,density,e\n0,0.5,0\n", dict(stderr="e"), "standard errors must be > 0"),
    ("tap,density\n0,0.5\n0,0.6\n", {}, "a time appears twice"),
    ("g,tap,density\n1,0,0.5\n2,1,0.6\n", dict(curve="g"), "every curve must have the same times"),
])
def test_read_series_refuses_bad_files(tmp_path, text, kwargs, message):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ValueError) as info:
        fit.read_series(path, **kwargs)
    assert message in str(info.value)
