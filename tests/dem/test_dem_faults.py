"""DEM faults: bit-identical continuation, refused impossible requests, NaN guard,
checkpoint paths and files, inputs at the edges of float range."""

import math
import zipfile

import numpy as np
import pytest

import dem_link
from dem_link import CyclicCompression, DiagonalStrain, Material, random_packing
from dem_link.packing import Packing
from dem_link.simulation import BlowUpError, Simulation, prepare, resume, run


@pytest.fixture(scope="module")
def packing():
    return random_packing(n_spheres=64, phi=0.45, seed=1)


@pytest.fixture(scope="module")
def dense(packing):
    # in contact, so that the forces (and any reordered arithmetic on them) matter
    return prepare(packing, phi=0.66, relax_steps=0)


def _state(sim):
    return [sim.pos, sim.vel, sim.force, sim.box]


def _assert_same_bits(a, b):
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


# -- 1. continuation bit for bit ------------------------------------------------

RATES = (-2e4, -2e4, -2e4)
N_ADVANCE = 400


@pytest.fixture(scope="module")
def whole(dense):
    sim = Simulation(dense)
    sim.advance(N_ADVANCE, RATES)
    return sim


@pytest.mark.parametrize("first", [1, 37, 100, 173, 250, N_ADVANCE - 1])
def test_advance_split_anywhere_is_bit_identical(dense, whole, first):
    sim = Simulation(dense)
    sim.advance(first, RATES)
    sim.advance(N_ADVANCE - first, RATES)
    _assert_same_bits(_state(sim), _state(whole))
    assert sim.n_rebuilds == whole.n_rebuilds


def test_split_crosses_a_neighbour_list_rebuild(dense, whole):
    sim = Simulation(dense)
    sim.advance(37, RATES)
    # the list is rebuilt later, so the splits above cross a rebuild
    assert sim.n_rebuilds < whole.n_rebuilds


PROTO = CyclicCompression(phi_min=0.62, phi_max=0.68, cycles=1, strain_rate=3e4)


@pytest.fixture(scope="module")
def full(dense):
    return run(dense, PROTO, sample_every=50)


@pytest.mark.parametrize("k", [1, 73, 160, 372, 425, 955, 1326])
def test_resume_after_max_steps_is_bit_identical(dense, full, tmp_path, k):
    ckpt = tmp_path / "c.npz"
    part = run(dense, PROTO, sample_every=50, checkpoint=ckpt, max_steps=k)
    assert not part.complete
    res = resume(ckpt)
    assert res.complete
    for name in full.trace.data_vars:
        np.testing.assert_array_equal(res.trace[name].values, full.trace[name].values,
                                      err_msg=name)
    np.testing.assert_array_equal(res.trace["step"].values, full.trace["step"].values)
    for a in ("positions", "velocities", "forces", "box"):
        np.testing.assert_array_equal(getattr(res.packing, a), getattr(full.packing, a),
                                      err_msg=a)


# -- 2. prepare reaches the target or refuses -------------------------------------

def test_prepare_refuses_a_strain_rate_too_high_to_reach_phi():
    p = random_packing(n_spheres=64, phi=0.3, seed=0)
    with pytest.raises(ValueError, match=r"strain_rate=1e\+09.*phi=0\.3.*0\.7"):
        prepare(p, phi=0.7, strain_rate=1e9, relax_steps=0)
    with pytest.raises(ValueError, match="strain_rate=1e-300.*int64"):
        prepare(p, phi=0.7, strain_rate=1e-300, relax_steps=0)


# -- 3. the blow-up guard -----------------------------------------------------------

def test_coincident_centres_refused(packing):
    pos = np.array(packing.positions)
    pos[9] = pos[3]
    with pytest.raises(ValueError, match="spheres 3 and 9.*coincide"):
        Packing(radii=packing.radii, positions=pos, box=packing.box)


def test_nan_velocity_before_finite_ones_of_its_chunk_stops_the_run(packing):
    sim = Simulation(packing)
    sim.vel[0, 1] = math.nan  # sphere 0 opens chunk 0; the later spheres are finite
    with pytest.raises(BlowUpError, match="step 1"):
        sim.advance(5)


def test_nan_position_stops_the_run(packing):
    sim = Simulation(packing)
    sim.pos[5, 2] = math.nan
    with pytest.raises(BlowUpError):
        sim.advance(5)


def test_nan_force_of_the_last_step_stops_the_run(packing):
    sim = Simulation(packing)
    sim.pos[9] = sim.pos[3]  # coincident inside the run: 0/0 normal in the last step
    sim.rebuild()
    with pytest.raises(BlowUpError, match="step 1") as info:
        sim.advance(1)
    assert np.isfinite(sim.vel).all() and sim.step == 0
    assert info.value.packing is None  # the state before the step is no valid Packing


def test_blowup_error_built_from_a_non_finite_state(packing):
    sim = Simulation(packing)
    sim.force[2, 0] = math.nan
    with pytest.raises(BlowUpError) as info:
        sim.advance(5)
    assert info.value.packing is None


# -- 4. checkpoint paths and damaged files -------------------------------------------

@pytest.mark.parametrize("where", ["missing_dir/c.npz", "a_file/c.npz", "a_dir"])
def test_unwritable_checkpoint_refused_before_work(packing, tmp_path, monkeypatch, where):
    (tmp_path / "a_file").write_text("x")
    (tmp_path / "a_dir").mkdir()
    path = tmp_path / where

    def no_work(*args, **kwargs):
        raise AssertionError("the run started")

    monkeypatch.setattr(Simulation, "advance", no_work)
    with pytest.raises(ValueError, match="checkpoint") as info:
        run(packing, DiagonalStrain(rates=(0, 0, 0), duration=1e-7), checkpoint=path)
    assert str(path) in str(info.value)


def _checkpoint(packing, tmp_path):
    path = tmp_path / "c.npz"
    run(packing, DiagonalStrain(rates=(0, 0, 0), duration=1e-7), sample_every=10,
        checkpoint=path, max_steps=20)
    return path


@pytest.mark.parametrize("damage", ["garbage", "truncated", "member_missing"])
def test_damaged_checkpoint_named(packing, tmp_path, damage):
    path = _checkpoint(packing, tmp_path)
    data = path.read_bytes()
    if damage == "garbage":
        path.write_bytes(b"\x80\x04not a checkpoint")
    elif damage == "truncated":
        path.write_bytes(data[:len(data) // 2])
    else:
        with zipfile.ZipFile(path) as z:
            members = {n: z.read(n) for n in z.namelist() if n != "state_vel.npy"}
        with zipfile.ZipFile(path, "w") as z:
            for n, b in members.items():
                z.writestr(n, b)
    with pytest.raises(ValueError, match="checkpoint .*c.npz is damaged.*delete it"):
        resume(path)


# -- 5. edges of float range ------------------------------------------------------------

@pytest.mark.parametrize("kwargs, field", [
    ({"density": 1e-320}, "density"),
    ({"mean_radius": 1e200}, "mean_radius"),
    ({"mean_radius": 1e-120}, "mean_radius"),
    ({"k_n": 1e300, "density": 1e-30}, "k_n"),
])
def test_material_at_float_edges(kwargs, field):
    with pytest.raises(ValueError, match=field):
        Material(**kwargs)


@pytest.mark.parametrize("proto, field", [
    (DiagonalStrain(rates=(0, 0, 0), duration=1e300), "duration"),
    (DiagonalStrain(rates=(1e300, 0, 0), duration=1e-7), r"rates\[0\]"),
    (CyclicCompression(phi_min=0.5, phi_max=0.6, cycles=1, strain_rate=1e300), "strain_rate"),
    (CyclicCompression(phi_min=0.5, phi_max=0.6, cycles=1, strain_rate=1e-300), "strain_rate"),
    (CyclicCompression(phi_min=0.5, phi_max=0.6, cycles=1, strain_rate=1.0,
                       unload_strain_rate=1e300), "unload_strain_rate"),
    (dem_link.DeviatoricShear(strain_rate=1e300, max_strain=0.1), "strain_rate"),
])
def test_protocol_at_float_edges(proto, field):
    dt = Material().default_time_step()
    with pytest.raises(ValueError, match=field):
        proto.stages(0.45, dt)


def test_advance_refuses_rates_that_overflow(packing):
    sim = Simulation(packing)
    with pytest.raises(ValueError, match=r"rates\[1\]"):
        sim.advance(1, (0.0, 1e300, 0.0))
