"""The shipped DEM reference (``dem_link/data/dem_reference.nc``) made again, bit for bit.

``scripts/make_dem_reference.py`` made the file. Every amplitude starts from the same
prepared state and a cycle does not depend on the later ones, so the first cycle of
phi_max = 0.70 made alone gives exactly the file's first samples. The kernels are
deterministic and their sums do not depend on the thread count
(``test_results_independent_of_thread_count``), so the comparison is exact: the traces
after the file's float32 rounding, and phi_J, coordination_J and p_slope (float64).

The whole first cycle (the preparation and 260 000 steps of 1000 spheres, about 26 s
on one core) is marked slow; the preparation and the first loading (about 10 s) run
every time.
"""

import importlib.util
import json
from pathlib import Path

import numba
import numpy as np
import pytest

import dem_link
from dem_link.protocols import STAGE_LOAD, protocol_from_dict
from dem_link.reference import REFERENCE_TRACE_VARIABLES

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
    """The script's parameters, reduced to the first cycle of the first amplitude."""
    prm = script.PARAMS
    # the script still makes this file: the parameters it records are the script's own
    assert json.loads(reference.attrs["script_parameters"]) == json.loads(json.dumps(prm))
    return {**prm, "cycles": 1, "phi_max": prm["phi_max"][:1]}


@pytest.fixture(scope="module")
def start(script, first_cycle, one_thread):
    return script.start(first_cycle)


def assert_samples_equal(trace, ref_row):
    n = trace.sizes["step"]
    for name in REFERENCE_TRACE_VARIABLES + ("step",):
        stored = ref_row[f"trace_{name}"].values[:n]
        np.testing.assert_array_equal(trace[name].values.astype(stored.dtype), stored,
                                      err_msg=name)


def test_first_loading_remade_bit_for_bit(reference, first_cycle, start, one_thread):
    params = json.loads(reference.attrs["parameters"])
    # the run as the file records it, cut to cycle 1 of phi_max = 0.70
    proto = protocol_from_dict({**params["protocol"], "cycles": 1,
                                "phi_max": first_cycle["phi_max"][0]})
    loading = proto.stages(start.phi, params["dt"])[0]
    assert loading.kind == STAGE_LOAD
    res = dem_link.run(start, proto, dt=params["dt"], sample_every=params["sample_every"],
                       max_steps=loading.n_steps)
    tr = res.trace
    assert np.all(tr["stage"].values == STAGE_LOAD)
    # at phi_max within the strain of one step (the step count is rounded), 2e-6 [1]
    assert tr["phi"].values[-1] == pytest.approx(first_cycle["phi_max"][0], abs=2e-6)
    assert_samples_equal(tr, reference.sel(phi_max=first_cycle["phi_max"][0]))


@pytest.mark.slow
def test_first_cycle_remade_bit_for_bit(script, reference, first_cycle, start, one_thread):
    hist, traces = script.history(start, first_cycle)
    phi_max = first_cycle["phi_max"][0]
    ref_row = reference.sel(phi_max=phi_max)
    tr = traces[phi_max]
    assert_samples_equal(tr, ref_row)
    # the whole cycle was compared: the file's next sample belongs to cycle 2
    assert ref_row["trace_cycle"].values[tr.sizes["step"]] == 2
    for name in ("phi_J", "coordination_J", "p_slope"):
        assert hist[name].sel(phi_max=phi_max, cycle=1).item() == ref_row[name].sel(cycle=1).item(), name
