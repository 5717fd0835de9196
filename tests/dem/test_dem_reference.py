"""The shipped DEM reference (``dem_link/data/dem_reference.nc``): its layout, and made again.

``scripts/make_dem_reference.py`` made the file. Every amplitude of a packing starts
from that packing's prepared state and a cycle does not depend on the later ones, so
the first cycle of phi_max = 0.70 of packing 0 made alone (``--cycles 1 --phi-max 0.7
--packings 1``) gives exactly the file's numbers. The kernels are deterministic and
their sums do not depend on the thread count (``test_results_independent_of_thread_count``),
so the comparison is exact: the traces after the file's float32 rounding, and phi_J,
coordination_J and p_slope (float64).

The first cycle (the preparation and about 53 000 steps of 500 spheres) takes about
15 s on one core, the first loading alone a few seconds.
"""

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np
import pytest
import xarray as xr

import dem_link
from dem_link.protocols import STAGE_LOAD, protocol_from_dict
from dem_link.reference import REFERENCE_FILE, REFERENCE_TRACE_VARIABLES

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "make_dem_reference.py"


@pytest.fixture(scope="module")
def script():
    spec = importlib.util.spec_from_file_location("make_dem_reference", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def reference():
    return dem_link.load_reference()


@pytest.fixture(scope="module")
def one_thread():
    # the file was made on one thread; the results do not depend on it, but two threads
    # on two shared cores are slower
    old = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(old)


@pytest.fixture(scope="module")
def first_cycle(script, reference):
    """The script's parameters, reduced to the first cycle of the first amplitude and packing."""
    prm = script.PARAMS
    # the script still makes this file: the parameters it records are the script's own
    assert json.loads(reference.attrs["script_parameters"]) == json.loads(json.dumps(prm))
    shear = json.loads(reference.attrs["shear_parameters"])
    assert {k: shear[k] for k in script.SHEAR if k != "phi"} == {
        k: v for k, v in script.SHEAR.items() if k != "phi"}
    assert reference["shear_phi"].values.tolist() == list(script.SHEAR["phi"])
    return {**prm, "cycles": 1, "phi_max": prm["phi_max"][:1], "seeds": prm["seeds"][:1]}


def assert_samples_equal(trace, ref_row):
    n = trace.sizes["step"]
    for name in REFERENCE_TRACE_VARIABLES + ("step",):
        stored = ref_row[f"trace_{name}"].values[:n]
        np.testing.assert_array_equal(trace[name].values.astype(stored.dtype), stored,
                                      err_msg=name)


def test_layout(reference, script):
    ref = reference
    path = Path(dem_link.__file__).parent / "data" / REFERENCE_FILE
    assert path.stat().st_size < 5e6
    assert ref["phi_J"].dims == ("phi_max", "packing", "cycle")
    assert ref.sizes["phi_max"] >= 4 and 0.73 in ref["phi_max"].values.round(6)
    assert ref.sizes["cycle"] >= 30 and ref.sizes["packing"] >= 3
    assert list(ref["cycle"].values) == list(range(1, ref.sizes["cycle"] + 1))
    assert ref["seed_entropy"].values.tolist() == [str(s) for s in script.PARAMS["seeds"]]
    assert int(ref.attrs["n_spheres"]) == script.PARAMS["n_spheres"]
    assert np.all(np.isfinite(ref["phi_J"])) and np.all(np.isfinite(ref["coordination_J"]))
    # every phi_J well above phi_min: the unloadings went deep enough below jamming
    assert np.all(ref["phi_J"] > script.PARAMS["phi_min"] + 0.005)
    assert np.all(ref["phi_J"] < 0.68)
    for name in list(ref.data_vars) + list(ref.coords):
        assert "units" in ref[name].attrs and "long_name" in ref[name].attrs, name
    # the traces are those of packing 0, whole: the last sample of every row ends cycle M
    for a in ref["phi_max"].values:
        cyc = ref["trace_cycle"].sel(phi_max=a).values
        assert np.nanmax(cyc) == ref.sizes["cycle"]


@pytest.mark.parametrize("name", ["phi_J", "coordination_J"])
def test_stderr_is_that_of_the_packings(reference, name):
    x = reference[name].values  # (phi_max, packing, cycle)
    n = x.shape[1]
    np.testing.assert_allclose(reference[f"{name}_mean"].values, x.mean(axis=1), rtol=1e-14)
    np.testing.assert_allclose(reference[f"{name}_stderr"].values,
                               x.std(axis=1, ddof=1) / np.sqrt(n), rtol=1e-12)
    assert "ddof = 1" in reference[f"{name}_stderr"].attrs["long_name"]


def test_shear_series(reference):
    eps = reference["shear_eps_sj"]
    assert eps.dims == ("shear_phi", "packing")
    assert np.all(np.diff(reference["shear_phi"].values) > 0)
    n = reference.sizes["packing"]
    np.testing.assert_allclose(reference["shear_eps_sj_stderr"].values,
                               eps.values.std(axis=1, ddof=1) / np.sqrt(n), rtol=1e-12)


def test_fits_on_the_reference(reference):
    # one fit per amplitude and packing, every phi_J weighing 1
    per = dem_link.fit_stretched_exponential(reference[["phi_J"]],
                                             fixed={"tau": 1.0, "beta": 0.3})
    assert per["value"].dims == ("phi_max", "packing", "parameter")
    assert np.all(np.isfinite(per["value"]))
    # the mean over the packings, weighted by its standard error
    mean = reference[["phi_J_mean"]].rename(phi_J_mean="phi_J")
    fit = dem_link.fit_stretched_exponential(mean, sigma=reference["phi_J_stderr"],
                                             fixed={"beta": 0.3})
    assert fit["value"].dims == ("phi_max", "parameter")
    rho_inf = fit["value"].sel(parameter="rho_inf")
    assert np.all((rho_inf > 0.64) & (rho_inf < 0.68))


def test_first_loading_remade_bit_for_bit(script, reference, first_cycle, one_thread):
    params = json.loads(reference.attrs["parameters"])
    start = script.start(first_cycle, first_cycle["seeds"][0])
    # the run as the file records it, cut to cycle 1 of phi_max = 0.70, packing 0
    dt = params["dt"][0]
    proto = protocol_from_dict({**params["protocol"], "cycles": 1,
                                "phi_max": first_cycle["phi_max"][0]})
    loading = proto.stages(start.phi, dt)[0]
    assert loading.kind == STAGE_LOAD
    res = dem_link.run(start, proto, dt=dt, sample_every=params["sample_every"],
                       max_steps=loading.n_steps)
    tr = res.trace
    assert np.all(tr["stage"].values == STAGE_LOAD)
    # at phi_max within the strain of one step (the step count is rounded), 1e-5 [1]
    assert tr["phi"].values[-1] == pytest.approx(first_cycle["phi_max"][0], abs=1e-5)
    assert_samples_equal(tr, reference.sel(phi_max=first_cycle["phi_max"][0]))


def test_first_cycle_remade_bit_for_bit(reference, first_cycle, tmp_path):
    phi_max = first_cycle["phi_max"][0]
    out = tmp_path / "first_cycle.nc"
    env = dict(os.environ, NUMBA_NUM_THREADS="1",
               NUMBA_CACHE_DIR=os.environ.get("NUMBA_CACHE_DIR", "/tmp/numba_dem"))
    cmd = [sys.executable, str(SCRIPT), "--cycles", "1", "--phi-max", str(phi_max),
           "--packings", "1", "--no-shear", "--threads", "1", "--out", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    with xr.open_dataset(out) as new:
        new = new.load()
    ref_row = reference.sel(phi_max=phi_max)
    n = int(np.isfinite(new["trace_step"].sel(phi_max=phi_max)).sum())
    for name in REFERENCE_TRACE_VARIABLES + ("step",):
        np.testing.assert_array_equal(new[f"trace_{name}"].sel(phi_max=phi_max).values,
                                      ref_row[f"trace_{name}"].values[:n], err_msg=name)
    # the whole cycle was compared: the file's next sample belongs to cycle 2
    assert ref_row["trace_cycle"].values[n] == 2
    for name in ("phi_J", "coordination_J", "p_slope"):
        assert (new[name].sel(phi_max=phi_max, packing=0, cycle=1).item()
                == ref_row[name].sel(packing=0, cycle=1).item()), name


# -- dem_link.cyclic_histories, which makes the file's history ------------------------

def tiny_starts():
    return [dem_link.random_packing(n_spheres=64, phi=0.4, seed=s) for s in (1, 2, 3)]


TINY = dict(phi_min=0.4, phi_max=(0.7, 0.75), cycles=2, strain_rate=5e4)


def test_cyclic_histories_mean_stderr_and_checkpoints(tmp_path, one_thread):
    starts = tiny_starts()
    prefix = str(tmp_path / "ck")
    hist, traces = dem_link.cyclic_histories(starts, checkpoint_prefix=prefix, **TINY)
    assert hist["phi_J"].dims == ("phi_max", "packing", "cycle")
    assert hist["packing"].values.tolist() == [0, 1, 2]
    assert hist["seed_entropy"].values.tolist() == ["1", "2", "3"]
    assert len(traces) == 3 and list(traces[0]) == [0.7, 0.75]
    # packing k is cyclic_history of packings[k]
    one, _ = dem_link.cyclic_history(starts[1], **TINY)
    xr.testing.assert_identical(hist["phi_J"].sel(packing=1, drop=True), one["phi_J"])
    x = hist["phi_J"].values
    np.testing.assert_allclose(hist["phi_J_mean"].values, x.mean(axis=1), rtol=1e-14)
    np.testing.assert_allclose(hist["phi_J_stderr"].values, x.std(axis=1, ddof=1) / np.sqrt(3),
                               rtol=1e-12)
    params = json.loads(hist.attrs["parameters"])
    assert len(params["dt"]) == 3 and len(params["skin"]) == 3
    # called again, the finished checkpoints are read, not run again: the same history
    again, _ = dem_link.cyclic_histories(starts, checkpoint_prefix=prefix, **TINY)
    xr.testing.assert_identical(again, hist.assign_attrs(again.attrs))
    # a checkpoint of another run is refused, not continued
    with pytest.raises(ValueError, match="holds another run"):
        dem_link.cyclic_histories(starts, checkpoint_prefix=prefix, **{**TINY, "cycles": 3})
    with pytest.raises(ValueError, match="holds another run"):
        dem_link.cyclic_histories(starts, checkpoint_prefix=prefix, sample_every=50, **TINY)


def test_cyclic_histories_refuses_bad_packings():
    with pytest.raises(ValueError, match="at least one Packing"):
        dem_link.cyclic_histories([], **TINY)
    with pytest.raises(ValueError, match="Packing objects"):
        dem_link.cyclic_histories([tiny_starts()[0], "p"], **TINY)
    other = dem_link.random_packing(n_spheres=32, phi=0.4, seed=4)
    with pytest.raises(ValueError, match="same number of spheres"):
        dem_link.cyclic_histories([tiny_starts()[0], other], **TINY)
