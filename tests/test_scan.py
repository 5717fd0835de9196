"""Scans: a grid of runs as one Dataset, seeds by identity, processes, Dask, resume."""

import textwrap

import numpy as np
import pytest
import xarray as xr

import landscape
import montecarlo
from montecarlo import Scene, Tapping, scans
from montecarlo.scans import _point_scene, scan

SCENE = Scene(landscape=landscape.sinai(300, seed=1), walkers=300,
              protocol=Tapping(temperature=1.0, taps=200), samples=10, seed=17)
GRID = {"temperature": [0.5, 1.0, 1.5, 2.0]}


def test_grid_dimensions_and_points_equal_single_runs():
    ds = scan(SCENE, temperature=[0.5, 1.5], steps_per_tap=[1, 3], workers=1, progress=False)
    assert ds.density.dims == ("temperature", "steps_per_tap", "tap")
    assert ds.temperature.attrs["units"] == "epsilon"
    point = {"temperature": 1.5, "steps_per_tap": 3}
    single = montecarlo.run(_point_scene(SCENE, point))
    np.testing.assert_array_equal(ds.energy.sel(**point).values, single.energy.values)


def test_adding_points_leaves_the_others_unchanged():
    small = scan(SCENE, temperature=[1.0, 2.0], workers=1, progress=False)
    large = scan(SCENE, temperature=[0.3, 2.0, 1.0, 4.0], workers=1, progress=False)
    xr.testing.assert_equal(small.energy, large.energy.sel(temperature=[1.0, 2.0]))
    assert not np.array_equal(large.energy.sel(temperature=1.0), large.energy.sel(temperature=2.0))


def test_serial_processes_and_dask_give_identical_results():
    distributed = pytest.importorskip("distributed")
    serial = scan(SCENE, workers=1, progress=False, **GRID)
    xr.testing.assert_identical(serial, scan(SCENE, workers=2, progress=False, **GRID))
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            xr.testing.assert_identical(serial, scan(SCENE, client=client, progress=False, **GRID))


def test_interrupted_scan_resumes_without_recomputing(tmp_path, monkeypatch):
    store = tmp_path / "scan.nc"
    reference = scan(SCENE, workers=1, progress=False, **GRID)
    computed = []
    real = scans._compute_point

    def interrupted_after_two(scene, point, engine):
        if len(computed) == 2:
            raise KeyboardInterrupt  # the user stops the scan during the third point
        computed.append(point["temperature"])
        return real(scene, point, engine)

    monkeypatch.setattr(scans, "_compute_point", interrupted_after_two)
    with pytest.raises(KeyboardInterrupt):
        scan(SCENE, workers=1, store=store, progress=False, **GRID)
    assert len(list((tmp_path / "scan.nc.parts").glob("*.nc"))) == 2 and not store.exists()

    resumed = []

    def counting(scene, point, engine):
        resumed.append(point["temperature"])
        return real(scene, point, engine)

    monkeypatch.setattr(scans, "_compute_point", counting)
    ds = scan(SCENE, workers=1, store=store, progress=False, **GRID)
    assert sorted(resumed) == [1.5, 2.0]  # only the points not stored
    xr.testing.assert_identical(ds, reference)
    with xr.open_dataset(store) as back:
        xr.testing.assert_identical(back.load(), reference)
    # A third run computes nothing at all.
    resumed.clear()
    scan(SCENE, workers=1, store=store, progress=False, **GRID)
    assert resumed == []


def test_a_value_is_the_same_point_whatever_its_python_type():
    """1, 1.0 and np.float64(1.0) are one temperature: one seed, one coordinate dtype."""
    as_floats = scan(SCENE, temperature=[1.0, 2.0], workers=1, progress=False)
    assert as_floats.temperature.dtype == np.float64
    for same in ([1, 2], [np.float64(1.0), np.int64(2)], np.array([1, 2])):
        xr.testing.assert_identical(scan(SCENE, temperature=same, workers=1, progress=False), as_floats)
    steps = scan(SCENE, steps_per_tap=[1, 2], workers=1, progress=False)
    assert steps.steps_per_tap.dtype == np.int64
    xr.testing.assert_identical(scan(SCENE, steps_per_tap=np.array([1, 2]), workers=1, progress=False), steps)


def test_store_written_with_floats_is_found_again_with_ints(tmp_path, monkeypatch):
    store = tmp_path / "scan.nc"
    written = scan(SCENE, workers=1, store=store, progress=False, temperature=[1.0, 2.0])
    computed = []
    real = scans._compute_point

    def counting(scene, point, engine):
        computed.append(point)
        return real(scene, point, engine)

    monkeypatch.setattr(scans, "_compute_point", counting)
    xr.testing.assert_identical(scan(SCENE, workers=1, store=store, progress=False, temperature=[1, 2]), written)
    assert computed == []


@pytest.mark.parametrize(
    "grid, words",
    [
        ({"steps_per_tap": [1, 2.5]}, r"scan field steps_per_tap\[1\] must be an integer .*, got 2.5 \(float\)"),
        ({"walkers": [np.float64(10.5)]}, r"scan field walkers\[0\] must be an integer .*, got "),
        ({"walkers": ["10"]}, r"scan field walkers\[0\] must be an integer, got '10' \(str\)"),
        ({"temperature": ["1.0"]}, r"scan field temperature\[0\] must be a real number, got '1.0' \(str\)"),
        ({"quench": [1]}, r"scan field quench\[0\] must be True or False, got 1 \(int\)"),
    ],
)
def test_values_of_another_type_are_refused(grid, words):
    with pytest.raises(TypeError, match=words):
        scan(SCENE, progress=False, workers=1, **grid)


def test_store_of_another_scan_is_refused(tmp_path):
    store = tmp_path / "scan.nc"
    scan(SCENE, workers=1, store=store, progress=False, temperature=[1.0])
    with pytest.raises(ValueError, match="holds points of a different scan"):
        scan(SCENE.replace(walkers=301), workers=1, store=store, progress=False, temperature=[1.0])


@pytest.mark.parametrize(
    "grid, words",
    [
        ({}, "at least one field"),
        ({"cycles": [1, 2]}, "scan field must be one of"),  # not a field of Tapping
        ({"realizations": [1, 2]}, "scan field must be one of"),
        ({"temperature_after": [1.0]}, "scan field must be one of"),  # not a field of Tapping
        ({"temperature": []}, "non-empty sequence"),
        ({"temperature": [1.0, 1.0]}, "must not repeat"),
        ({"temperature": [1, 1.0]}, "must not repeat"),  # the same temperature
        ({"temperature": [1.0, -1.0]}, "temperature must be > 0"),
    ],
)
def test_bad_scans(grid, words):
    with pytest.raises(ValueError, match=words):
        scan(SCENE, progress=False, workers=1, **grid)


def test_bad_workers_and_engine():
    with pytest.raises(ValueError, match="workers must be >= 1"):
        scan(SCENE, workers=0, temperature=[1.0])
    with pytest.raises(ValueError, match="engine must be one of"):
        scan(SCENE, engine="fast", temperature=[1.0])


@pytest.mark.parametrize("how", ["stdin", "unguarded script"])
def test_scans_from_scripts_that_workers_cannot_import_finish_in_process(tmp_path, how):
    """Spawned workers import the main module: code read from stdin has none (the scan
    runs in-process at once), and a script without a __main__ guard re-runs itself in
    the workers, which then fail (the scan warns and finishes in-process). Either way
    the result is the same."""
    import subprocess
    import sys

    script = (
        "import landscape, montecarlo, xarray as xr\n"
        "s = montecarlo.Scene(landscape=landscape.sinai(300, seed=1), walkers=300,\n"
        "    protocol=montecarlo.Tapping(temperature=1.0, taps=200), samples=10, seed=17)\n"
        f"montecarlo.scan(s, workers=2, progress=False, temperature=[0.5, 1.0]).to_netcdf(r'{tmp_path / 'a.nc'}')\n"
    )
    if how == "stdin":
        done = subprocess.run([sys.executable, "-"], input=script, text=True, capture_output=True, timeout=300)
        expected = "cannot be imported by worker processes"
    else:
        (tmp_path / "job.py").write_text(script)
        done = subprocess.run([sys.executable, str(tmp_path / "job.py")], text=True, capture_output=True, timeout=300)
        expected = "worker processes could not start"
    assert done.returncode == 0, done.stderr[-2000:]
    assert expected in done.stderr and done.stderr.count("RuntimeWarning") == 1  # one warning, not two
    with xr.open_dataset(tmp_path / "a.nc") as back:
        xr.testing.assert_identical(back.load(), scan(SCENE, workers=1, progress=False, temperature=[0.5, 1.0]))


def test_a_worker_that_dies_is_reported_not_blamed_on_the_main_guard(tmp_path, monkeypatch, recwarn):
    """A worker killed while computing (as the out-of-memory killer does) stops the scan
    with the point it was running; the points already finished stay in the store. The
    dying function lives in a module the spawned workers can import."""
    (tmp_path / "dying_point.py").write_text(textwrap.dedent("""
        import multiprocessing, os, signal
        from montecarlo import scans

        real = scans._compute_point

        def compute_point(scene, point, engine):
            if point["temperature"] == 2.0 and multiprocessing.parent_process() is not None:
                os.kill(os.getpid(), signal.SIGKILL)
            return real(scene, point, engine)
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    import dying_point

    monkeypatch.setattr(scans, "_compute_point", dying_point.compute_point)
    store = tmp_path / "scan.nc"
    with pytest.raises(RuntimeError, match="a worker process died") as err:
        scan(SCENE, workers=2, store=store, progress=False, temperature=[0.5, 1.0, 2.0])
    message = str(err.value)
    assert "{'temperature': 2.0}" in message and "workers=1" in message and "__main__" not in message
    kept = len(list((tmp_path / "scan.nc.parts").glob("*.nc")))
    assert kept >= 1 and f"{kept} of the 3 points had finished" in message  # 2.0 starts after one finished
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]


def test_points_whose_coordinates_differ_are_not_combined():
    ds = montecarlo.run(SCENE)
    shifted = ds.assign_coords(tap=ds.tap.values + 1)
    with pytest.raises(ValueError, match="tap"):
        scans._combine(SCENE, ["temperature"], [[1.0, 2.0]], [ds, shifted])


@pytest.mark.parametrize("engine, grid, words", [
    ("metropolis", {"walkers": [100, 10**12]}, "engine 'metropolis' on this scene needs about"),
    ("rg", {"quench": [False, True]}, "engine 'rg' cannot quench"),
])
def test_a_point_that_cannot_run_is_refused_before_any_point_starts(monkeypatch, engine, grid, words):
    monkeypatch.setattr(scans, "_compute_point", lambda *a: pytest.fail("a point started"))
    with pytest.raises(ValueError, match=words):
        scan(SCENE, engine=engine, workers=1, **grid)


RECIPE_SCENE = SCENE.replace(landscape=landscape.Recipe(generator="sinai", params={"n_sites": 300}))


def test_a_protocol_field_by_a_recipe_parameter():
    """A 2-D grid over a protocol field and a parameter of the landscape recipe: each point
    is the single run of its scene, whose recipe has the point's parameter."""
    ds = scan(RECIPE_SCENE, steps_per_tap=[1, 2], step=[0.5, 2], workers=1, progress=False)
    assert ds.density.dims == ("steps_per_tap", "step", "realization", "tap")
    assert ds.step.dtype == np.float64 and ds.step.attrs["units"] == "epsilon"
    point = {"steps_per_tap": 2, "step": 2.0}
    point_scene = _point_scene(RECIPE_SCENE, point)
    assert point_scene.landscape.params == {"n_sites": 300, "step": 2.0} and point_scene.protocol.steps_per_tap == 2
    single = montecarlo.run(point_scene)
    np.testing.assert_array_equal(ds.energy.sel(**point).values, single.energy.values)
    assert not np.array_equal(ds.energy.sel(steps_per_tap=2, step=0.5), ds.energy.sel(**point))


def test_taps_and_n_sites_as_counts_of_any_type(tmp_path, monkeypatch):
    """taps and n_sites are counts (1e3 is 1000, in the store too); a scan over taps keeps
    the sampled taps of every point, so it needs them as a list."""
    scene = RECIPE_SCENE.replace(samples=[0, 1, 10, 100])
    store = tmp_path / "scan.nc"
    ds = scan(scene, taps=[100, 200], n_sites=[300, 1000], workers=1, store=store, progress=False)
    assert ds.taps.dtype == np.int64 and ds.n_sites.values.tolist() == [300, 1000]
    assert ds.tap.values.tolist() == [0, 1, 10, 100]
    monkeypatch.setattr(scans, "_compute_point", lambda *a: pytest.fail("a stored point was computed again"))
    again = scan(scene, taps=[1e2, 2e2], n_sites=[3e2, np.float64(1e3)], workers=1, store=store, progress=False)
    xr.testing.assert_identical(again, ds)
    with pytest.raises(ValueError, match="holds points of a different scan"):  # another base recipe
        scan(scene.replace(landscape=landscape.Recipe(generator="sinai", params={"n_sites": 300, "drift": 0.1})),
             taps=[100, 200], n_sites=[300, 1000], workers=1, store=store, progress=False)


@pytest.mark.parametrize("scene, grid, words", [
    (SCENE, {"taps": [100, 200]},
     r"point \{'taps': 200\} samples other taps than point \{'taps': 100\}.*samples=\[\.\.\.\]"),
    (SCENE.replace(observables=("density", "valleys")), {"walkers": [10, 20]},
     "scan over walkers cannot record valleys"),
    (RECIPE_SCENE.replace(observables=("occupation",)), {"n_sites": [300, 400]},
     "scan over n_sites cannot record occupation"),
    (SCENE, {"bogus": [1]}, "scan field must be one of 'walkers', 'temperature', 'taps', 'steps_per_tap', "
                            "'quench' for this scene, got 'bogus'"),
    (SCENE, {"step": [1.0]}, r"one of .* for this scene \(a landscape parameter needs a landscape.Recipe.*got 'step'"),
    (RECIPE_SCENE, {"depth": [1.0]}, "'quench', 'n_sites', 'step', 'drift' for this scene, got 'depth'"),  # of traps
    (RECIPE_SCENE, {"step": [1.0, -1.0]}, "step must be > 0"),
])
def test_grids_whose_points_cannot_be_combined_or_run_are_refused_before_any_point(monkeypatch, scene, grid, words):
    monkeypatch.setattr(scans, "_compute_point", lambda *a: pytest.fail("a point started"))
    with pytest.raises(ValueError, match=words):
        scan(scene, workers=1, progress=False, **grid)


def test_command_line_grid_over_a_recipe_parameter_and_a_count(tmp_path):
    from montecarlo.__main__ import main

    path = tmp_path / "scene.toml"
    path.write_text('walkers = 100\nseed = 3\nrealizations = 1\nsamples = [0, 10, 50]\n'
                    '[landscape]\ngenerator = "sinai"\nn_sites = 300\n'
                    '[protocol]\nkind = "tapping"\ntemperature = 1.0\ntaps = 50\n')
    assert main(["scan", str(path), "--grid", "drift=0,0.1", "--grid", "taps=5e1,100", "--workers", "1",
                 "--out", str(tmp_path)]) == 0
    with xr.open_dataset(next(tmp_path.glob("*.nc"))) as ds:
        assert ds.density.dims == ("drift", "taps", "realization", "tap")
        assert ds.drift.values.tolist() == [0.0, 0.1] and ds.taps.values.tolist() == [50, 100]


def test_progress_bars_are_text_without_ipywidgets_and_silent_when_off(monkeypatch, capsys):
    """Without ipywidgets a bar is tqdm's text bar even in a Jupyter kernel (no "IProgress
    not found" warning), refreshed rarely when stderr is not a terminal; a bar that is
    off writes nothing."""
    import importlib.util
    import sys
    import types
    import warnings

    from tqdm.std import tqdm as text_bar

    from _mesocompaction import progress

    real_find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "ipywidgets" else real_find_spec(name, *a))
    monkeypatch.setitem(sys.modules, "ipykernel.zmqshell", types.ModuleType("ipykernel.zmqshell"))  # "a kernel"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert progress.bar_class() == (text_bar, {"mininterval": progress.REDIRECTED_INTERVAL})  # capsys: no tty
        with progress.progress_bar(10_000, "walk", True) as bar:
            for _ in range(10_000):
                bar.update()
    err = capsys.readouterr().err
    assert "walk:" in err and err.count("\r") <= 3  # the first refresh and the last, not thousands
    with progress.progress_bar(10, "walk", False) as bar:
        bar.update(10)
    scan(SCENE, workers=1, progress=False, temperature=[0.5, 1.0])
    assert capsys.readouterr() == ("", "")


def test_a_scan_over_realizations_keeps_the_quenched_averages():
    recipe = landscape.Recipe(generator="sinai", params={"n_sites": 200})
    scene = Scene(landscape=recipe, walkers=100, seed=4, samples=[0, 10, 100],
                  protocol=Tapping(temperature=1.0, taps=100))
    ds = montecarlo.scan(scene, engine="exact", workers=1, realizations=[1, 3])
    assert ds.density_quenched.dims == ("realizations", "tap") and "realization" not in ds.dims
    assert np.isnan(ds.density_quenched_sem.sel(realizations=1)).all()
    # each point is the run of its own scene: its quenched mean is that run's
    for r in (1, 3):
        alone = montecarlo.run(montecarlo.scans._point_scene(scene, {"realizations": r}), engine="exact")
        np.testing.assert_array_equal(ds.density_quenched.sel(realizations=r), alone.density_quenched)
    with pytest.raises(ValueError, match="scan field must be one of"):  # a fixed landscape has one
        montecarlo.scan(scene.replace(landscape=landscape.sinai(200, seed=1)), workers=1, realizations=[1, 2])
