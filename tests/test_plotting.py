"""Figures: montecarlo.plotting (compaction of every result layout, fits) and dem_link.plotting."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import xarray as xr  # noqa: E402

import dem_link  # noqa: E402
import landscape  # noqa: E402
import montecarlo  # noqa: E402
from montecarlo import datasets, fit  # noqa: E402
from montecarlo.plotting import LOG_LAW, plot_compaction, plot_fit  # noqa: E402


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def tapping_scene(**changes):
    scene = montecarlo.Scene(landscape=landscape.sinai(400, seed=3), walkers=200, samples=15, seed=1,
                             protocol=montecarlo.Tapping(temperature=1.0, taps=2000))
    return scene.replace(**changes)


def by_gid(ax, gid):
    return [line for line in ax.get_lines() if line.get_gid() == gid]


@pytest.fixture(scope="module")
def annealing():
    protocol = montecarlo.Annealing(temperatures=[0.5, 1.0, 2.0], taps_per_temperature=40, cycles=2)
    ends = np.cumsum([stage.taps for stage in protocol.stages()]).tolist()
    return montecarlo.run(tapping_scene(protocol=protocol, samples=[0] + ends), engine="exact", progress=False)


def test_annealing_against_temperature_one_line_per_ramp(annealing):
    ax = plot_compaction(annealing)
    lines = ax.get_lines()
    labels = [line.get_label() for line in lines]
    # two cycles, each up and down; only the first ramp up is the irreversible branch
    assert labels == ["cycle 1, branch up (irreversible)", "cycle 1, branch down (reversible)",
                      "cycle 2, branch up (reversible)", "cycle 2, branch down (reversible)"]
    assert lines[0].get_linewidth() > lines[2].get_linewidth()
    assert lines[1].get_linestyle() == "--" and lines[2].get_linestyle() == "-"
    np.testing.assert_array_equal(lines[0].get_xdata(), [0.5, 1.0, 2.0])  # one point per stage
    np.testing.assert_array_equal(lines[1].get_xdata(), [2.0, 1.0, 0.5])  # from the top of the ramp up
    final = float(annealing.density.isel(tap=-1))
    assert lines[-1].get_ydata()[-1] == pytest.approx(final)
    assert "temperature" in ax.get_xlabel()


def test_annealing_against_taps_and_refusals(annealing):
    ax = plot_compaction(annealing, x="tap")
    assert len(ax.get_lines()) == 4 and ax.get_xscale() == "linear"
    with pytest.raises(ValueError, match="log_law is a line against taps"):
        plot_compaction(annealing, log_law=True)
    tapping = montecarlo.run(tapping_scene(), engine="exact", progress=False)
    with pytest.raises(ValueError, match="x='temperature' needs a temperature that changes"):
        plot_compaction(tapping, x="temperature")
    with pytest.raises(ValueError, match="'density' variable"):
        plot_compaction(tapping.drop_vars("density"))
    no_stats = tapping.copy()
    no_stats.attrs = {}
    with pytest.raises(ValueError, match="landscape_v_min"):
        plot_compaction(no_stats, log_law=True)


def test_jump_against_taps_and_schedule_against_temperature():
    jump = montecarlo.Jump(temperature_before=0.5, temperature_after=1.0, taps_before=100, taps_after=100)
    ds = montecarlo.run(tapping_scene(protocol=jump), engine="exact", progress=False)
    ax = plot_compaction(ds)  # memory experiments: against taps, log axis
    (line,) = ax.get_lines()
    assert ax.get_xscale() == "log" and line.get_label() == "T = 0.5 → 1 epsilon"
    np.testing.assert_array_equal(line.get_xdata(), ds.tap.values[1:])
    schedule = montecarlo.Schedule(stages=[(0.5, 20), (1.0, 20), (0.7, 20)])
    ds = montecarlo.run(tapping_scene(protocol=schedule, samples=[0, 20, 40, 60]), engine="exact", progress=False)
    (line,) = plot_compaction(ds, x="temperature").get_lines()
    np.testing.assert_array_equal(line.get_xdata(), [0.5, 1.0, 0.7])


def test_realizations_band_thin_lines_and_log_law():
    recipe = landscape.Recipe(generator="sinai", params={"n_sites": 400})
    ds = montecarlo.run(tapping_scene(landscape=recipe, realizations=3), engine="exact", progress=False)
    ax = plot_compaction(ds, realizations=True, log_law=True)
    assert len(ax.collections) == 1  # the band of +- the standard error
    band = ax.collections[0].get_paths()[0].vertices[:, 1]
    mean, sem = ds.density_quenched.sel(tap=ds.tap > 0), ds.density_quenched_sem.sel(tap=ds.tap > 0)
    assert band.min() == pytest.approx(float((mean - sem).min()))
    assert band.max() == pytest.approx(float((mean + sem).max()))
    assert len(by_gid(ax, "realization")) == 3
    (law,) = by_gid(ax, "log_law")
    t, y = law.get_xdata(), law.get_ydata()
    ok = np.isfinite(y)
    slope = np.polyfit(np.log(t[ok]), y[ok], 1)[0]
    expected = 4 / 3 * 1.0 * float((1 / (ds.v_mean - ds.v_min)).mean())
    assert slope == pytest.approx(expected, rel=1e-9)
    assert "3 realizations" in ax.get_ylabel()
    assert LOG_LAW in [text.get_text().split(",")[0] for text in ax.get_legend().get_texts()]


def test_two_dimensional_scan_makes_panels():
    scan = montecarlo.scan(tapping_scene(), temperature=[0.5, 1.0], walkers=[50, 100], engine="exact",
                           workers=1, progress=False)
    axes = plot_compaction(scan, log_law=True)
    assert axes.shape == (2,)
    assert [a.get_title() for a in axes] == ["walkers = 50", "walkers = 100"]
    for a in axes:
        curves = [line for line in a.get_lines() if line.get_gid() is None]
        assert len(curves) == 2 and len(by_gid(a, "log_law")) == 2
    assert axes[0].get_shared_y_axes().joined(axes[0], axes[1])
    assert axes[0].get_legend() is not None and axes[1].get_legend() is None
    with pytest.raises(ValueError, match="at most 2 scan dimension"):
        plot_compaction(scan.expand_dims(steps_per_tap=[1]))


def test_law_fit_data_curves_and_residuals():
    ds = datasets.load_knight()
    result = fit.knight(ds.density, sigma=ds.noise_sd)
    top, bottom = plot_fit(ds.density, result, sigma=ds.noise_sd)
    assert len(by_gid(top, "fitted")) == ds.sizes["tap_amplitude"]
    assert len(top.containers) == ds.sizes["tap_amplitude"]  # error bars, one set per curve
    assert "knight" in [t.get_text() for t in top.get_legend().get_texts()]
    residual = bottom.get_lines()[0].get_ydata()
    first = ds.density.isel(tap_amplitude=0)
    expected = (first - result.fitted.isel(tap_amplitude=0)).sel(tap=first.tap > 0).values
    np.testing.assert_allclose(residual, expected)
    assert plot_fit(ds.density, result, ax=plt.figure().gca()).get_xscale() == "log"  # one Axes: no residuals
    with pytest.raises(ValueError, match="one curve dimension"):
        plot_fit(ds.density.expand_dims(run=[0, 1]), result)
    with pytest.raises(ValueError, match="'fitted'"):
        plot_fit(ds.density, result.drop_vars("fitted"))


def test_model_fit_and_compare_table():
    taps = np.array([0, 1, 3, 10, 30, 100, 300, 1000])
    scene = tapping_scene(protocol=montecarlo.Tapping(temperature=0.6, taps=1000), samples=taps.tolist())
    nu = montecarlo.run(scene, engine="exact", progress=False).density
    data = (0.58 + 0.06 * nu + np.random.default_rng(1).normal(0, 5e-4, nu.shape)).assign_attrs(units="1")
    data = data.drop_vars([c for c in data.coords if c not in data.dims])
    model = fit.model(data, scene, free={"temperature": (0.05, 5.0)}, sigma=5e-4)
    top, _ = plot_fit(data, model, sigma=5e-4)
    assert [t.get_text() for t in top.get_legend().get_texts()] == ["model", "data"]
    table = fit.compare(data, scene, free={"temperature": (0.05, 5.0)}, sigma=5e-4)
    top, bottom = plot_fit(data, table, sigma=5e-4)
    fitted = by_gid(top, "fitted")
    assert len(fitted) == table.sizes["fit"] == 4  # model, knight, kww, loglinear
    assert len({line.get_linestyle() for line in fitted}) == 4
    assert len(bottom.get_lines()) == 4 + 1  # one residual per fit, and the zero line


def test_dem_calibration_plot():
    scene = montecarlo.Scene(landscape=landscape.sinai(300, seed=5), walkers=1000, seed=5,
                             protocol=montecarlo.Tapping(temperature=1.0, taps=1, steps_per_tap=10))
    amplitudes, cycles = np.array([0.70, 0.75, 0.80]), np.arange(1, 16)
    rows = []
    for a in amplitudes:
        one = scene.replace(protocol=montecarlo.Tapping(temperature=0.6 * (a / 0.75) ** 3, taps=15, steps_per_tap=10),
                            samples=cycles.tolist())
        rows.append(montecarlo.run(one, engine="exact", progress=False).density.sel(tap=cycles).values)
    phi = 0.655 + 0.02 * np.array(rows) + np.random.default_rng(1).normal(0, 2e-4, (3, 15))
    dims = ("phi_max", "cycle")
    history = xr.Dataset({"phi_J_mean": (dims, phi), "phi_J_stderr": (dims, np.full(phi.shape, 2e-4))},
                         coords={"phi_max": amplitudes, "cycle": cycles})
    cal = dem_link.calibrate(history, scene=scene)
    ax = dem_link.plotting.plot_calibration(cal)
    for gid in ("model", "kww", "model_predicted", "kww_predicted"):
        assert len(by_gid(ax, gid)) == 3, gid
    assert len(ax.containers) == 3  # phi_J with error bars per phi_max
    np.testing.assert_allclose(by_gid(ax, "model")[1].get_ydata(), cal.model_fitted.isel(phi_max=1))
    assert "AIC margin" in ax.get_title()
    assert len(by_gid(dem_link.plotting.plot_calibration(cal, predictions=False), "model_predicted")) == 0
    with pytest.raises(ValueError, match="missing \\['model_fitted'"):
        dem_link.plotting.plot_calibration(cal.drop_vars("model_fitted"))


def test_long_names_are_short_axis_labels_with_formulas_apart():
    from montecarlo.results import VARIABLE_ATTRS

    for name, attrs in VARIABLE_ATTRS.items():
        assert "=" not in attrs["long_name"] and len(attrs["long_name"]) <= 60, name
        assert attrs["units"], name
    assert VARIABLE_ATTRS["density"]["long_name"] == "density nu"
    assert VARIABLE_ATTRS["density"]["formula"].startswith("nu = 1 - (E - v_min) / (v_mean - v_min)")
