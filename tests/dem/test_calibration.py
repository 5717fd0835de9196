"""dem_link.calibrate: the model calibrated on jamming-point histories, against KWW."""

import numpy as np
import pytest
import xarray as xr

import dem_link
import landscape
import montecarlo
from dem_link.calibration import history_series

AMPLITUDES = np.array([0.70, 0.73, 0.76, 0.80])
CYCLES = np.arange(1, 31)
TRUE = {"temperature_ref": 0.6, "temperature_exponent": 3.0, "rho_loose": 0.655, "rho_dense": 0.675}
NOISE = 2e-4


@pytest.fixture(scope="module")
def scene():
    return montecarlo.Scene(landscape=landscape.sinai(300, seed=5), walkers=1000, seed=5,
                            protocol=montecarlo.Tapping(temperature=1.0, taps=1, steps_per_tap=10))


def model_history(scene, seed):
    """phi_J over (phi_max, cycle) made by the model with the power map, plus noise."""
    ref = float(np.exp(np.log(AMPLITUDES).mean()))
    rows = []
    for a in AMPLITUDES:
        t = TRUE["temperature_ref"] * (a / ref) ** TRUE["temperature_exponent"]
        one = scene.replace(protocol=montecarlo.Tapping(temperature=t, taps=int(CYCLES.max()), steps_per_tap=10),
                            samples=list(CYCLES))
        rows.append(montecarlo.run(one, engine="exact").density.sel(tap=CYCLES).values)
    nu = np.array(rows)
    rng = np.random.default_rng(seed)
    phi = TRUE["rho_loose"] + (TRUE["rho_dense"] - TRUE["rho_loose"]) * nu + rng.normal(0, NOISE, nu.shape)
    dims = ("phi_max", "cycle")
    return xr.Dataset({"phi_J_mean": (dims, phi), "phi_J_stderr": (dims, np.full(phi.shape, NOISE))},
                      coords={"phi_max": AMPLITUDES, "cycle": CYCLES})


@pytest.fixture(scope="module")
def calibrated(scene):
    history = model_history(scene, 1)
    return history, dem_link.calibrate(history, scene=scene)


def test_a_history_made_by_the_model_is_recovered(calibrated):
    _, cal = calibrated
    assert bool(cal.converged.sel(fit="model")), str(cal.reason.sel(fit="model").values)
    for name, true in TRUE.items():  # within 3 standard errors (a 0.3 % chance each to fail)
        assert abs(float(cal.value.sel(parameter=name)) - true) < 3 * float(cal.stderr.sel(parameter=name)), name
    assert np.all(np.diff(cal.model_temperature.values) > 0)  # the map is monotone, rising here
    # chi-square of n - 4 degrees of freedom within 4 of its standard deviations
    n = AMPLITUDES.size * CYCLES.size
    assert abs(float(cal.chi_square.sel(fit="model")) - (n - 4)) < 4 * np.sqrt(2 * (n - 4))


def test_margins_and_prediction_are_reported(calibrated):
    history, cal = calibrated
    assert float(cal.aic_margin) == pytest.approx(float(cal.aic.sel(fit="kww") - cal.aic.sel(fit="model")))
    assert float(cal.bic_margin) == pytest.approx(float(cal.bic.sel(fit="kww") - cal.bic.sel(fit="model")))
    assert int(cal.n_parameters.sel(fit="model")) == 4 and int(cal.n_parameters.sel(fit="kww")) == 8  # tau, beta fixed
    assert cal.predicted.dims == ("fit", "phi_max", "cycle")
    # The model predicts a held-out amplitude of its own history to within a few noise
    # levels (the map is the generating one; only the calibration's errors remain).
    assert float(cal.prediction_rms.sel(fit="model").max()) < 5 * NOISE
    assert np.all(np.isfinite(cal.valley_depth)) and np.all(cal.valley_scale >= 0)
    # higher temperature, larger scale, deeper valleys
    assert np.all(np.diff(cal.valley_depth.values) > 0)
    for name in cal.variables:
        assert {"units", "long_name"} <= set(cal[name].attrs), name


def test_the_shipped_history_calibrates_deterministically():
    ref = dem_link.load_reference()
    one = dem_link.calibrate(ref, predict=False)
    two = dem_link.calibrate(ref, predict=False)
    xr.testing.assert_identical(one, two)
    margin = float(one.aic_margin)
    assert np.isfinite(margin)
    # which of the two wins is what the data say; the margin says by how much
    winner = "model" if margin > 0 else "kww"
    assert float(one.aic.sel(fit=winner)) == float(one.aic.min())


def test_shear_lowers_phi_j_in_the_dem_and_heating_in_the_model(calibrated, scene):
    history, cal = calibrated
    shear = xr.Dataset({"shear_eps_sj_mean": ("shear_phi", [0.30, 0.12, 0.05, np.nan])},
                       coords={"shear_phi": [0.62, 0.64, 0.65, 0.60]})
    out = dem_link.shear_comparison(cal, shear, scene=scene, taps_after=30)
    assert int(out.dem_drop_sign) == -1
    assert int(out.model_drop_sign) == -1  # heating loosens the calibrated state at first
    assert 0 < float(out.model_half_taps) <= 30
    with pytest.raises(ValueError, match="temperature_factor must be > 1"):
        dem_link.shear_comparison(cal, shear, temperature_factor=0.5)


def test_history_series_refuses_what_it_cannot_calibrate():
    with pytest.raises(ValueError, match="at least 2 amplitudes"):
        history_series(xr.DataArray(np.ones((1, 3)), dims=("phi_max", "cycle"), coords={"phi_max": [0.7]}))
    with pytest.raises(ValueError, match="must be finite"):
        history_series(xr.DataArray([[0.66, np.nan], [0.66, 0.67]], dims=("phi_max", "cycle"),
                                    coords={"phi_max": [0.7, 0.8], "cycle": [1, 2]}))
    with pytest.raises(TypeError, match="history must be an xarray"):
        history_series([0.66])
    averaged, sigma = history_series(xr.DataArray(np.array([[[0.66, 0.67], [0.662, 0.671]]] * 2),
                                                  dims=("phi_max", "packing", "cycle"),
                                                  coords={"phi_max": [0.7, 0.8], "cycle": [1, 2]}))
    assert averaged.dims == ("phi_max", "tap") and float(averaged[0, 0]) == pytest.approx(0.661)
    # the variance over packings pooled over the cycles of the amplitude, over the 2 packings
    pooled = (np.var([0.66, 0.662], ddof=1) + np.var([0.67, 0.671], ddof=1)) / 2
    assert float(sigma[0, 0]) == pytest.approx(np.sqrt(pooled / 2)) == float(sigma[0, 1])
