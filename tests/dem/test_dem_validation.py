"""Bad input: clear errors naming the field, before any work; blow-up guard."""

import json
import math

import numpy as np
import pytest

from dem_link import (BlowUpError, CyclicCompression, DeviatoricShear, DiagonalStrain,
                      Material, Packing, Simulation, random_packing, resume, run)
from dem_link.simulation import CHECKPOINT_VERSION


@pytest.mark.parametrize("field, value, exc", [
    ("polydispersity", 0.5, ValueError), ("k_n", -1.0, ValueError), ("k_n", 0.0, ValueError),
    ("mean_radius", -1e-3, ValueError), ("density", math.nan, ValueError),
    ("gamma_n", -0.1, ValueError), ("gamma_b", math.inf, ValueError),
    ("k_n", "stiff", TypeError), ("gamma_n", 1e3, ValueError),  # overdamped
])
def test_material_errors_name_field(field, value, exc):
    with pytest.raises(exc, match=field):
        Material(**{field: value})


@pytest.mark.parametrize("phi", [0.0, -0.1, 0.6, 0.9, math.nan])
def test_bad_phi(phi):
    with pytest.raises(ValueError, match="phi"):
        random_packing(n_spheres=50, phi=phi, seed=0)


def test_phi_too_high_for_placement_is_reported():
    # monodisperse random sequential addition saturates at phi = 0.384 (Widom/Feder):
    # 0.45 is allowed up front but cannot be reached
    with pytest.raises(ValueError, match="phi=0.45 is too high to place"):
        random_packing(n_spheres=300, phi=0.45, material=Material(polydispersity=1.0), seed=0)


def test_packing_errors():
    ok = dict(radii=[1e-3, 1e-3], positions=[[0, 0, 0], [0.01, 0.01, 0.01]], box=[0.02, 0.02, 0.02])
    with pytest.raises(ValueError, match="radii"):
        Packing(**{**ok, "radii": [1e-3, -1e-3]})
    with pytest.raises(ValueError, match="positions"):
        Packing(**{**ok, "positions": np.full((2, 3), np.nan)})
    with pytest.raises(ValueError, match="velocities"):
        Packing(**ok, velocities=[[np.inf, 0, 0], [0, 0, 0]])
    with pytest.raises(ValueError, match="box"):
        Packing(**{**ok, "box": [0.02, 0.0, 0.02]})
    with pytest.raises(ValueError, match="positions must have shape"):
        Packing(**{**ok, "positions": np.zeros((3, 3))})
    with pytest.raises(TypeError, match="seed"):
        random_packing(n_spheres=10, phi=0.3, seed=1.5)


def test_time_step_above_bound_refused():
    p = random_packing(n_spheres=100, phi=0.3, seed=1)
    bound = p.material.stability_bound()
    assert p.material.default_time_step() < bound
    with pytest.raises(ValueError, match="dt=.*stability bound"):
        Simulation(p, dt=1.01 * bound)
    with pytest.raises(ValueError, match="dt"):
        run(p, DiagonalStrain(rates=(0, 0, 0), duration=1e-6), dt=-1e-9)
    with pytest.raises(ValueError, match="dt"):
        Simulation(p, dt=math.nan)


def test_protocol_errors():
    with pytest.raises(ValueError, match="phi_max"):
        CyclicCompression(phi_min=0.6, phi_max=0.5, cycles=1, strain_rate=1.0)
    with pytest.raises(ValueError, match="cycles"):
        CyclicCompression(phi_min=0.6, phi_max=0.7, cycles=0, strain_rate=1.0)
    with pytest.raises(ValueError, match="strain_rate"):
        CyclicCompression(phi_min=0.6, phi_max=0.7, cycles=1, strain_rate=math.inf)
    with pytest.raises(ValueError, match="max_strain"):
        DeviatoricShear(strain_rate=1.0, max_strain=-0.1)
    with pytest.raises(ValueError, match=r"rates\[1\]"):
        DiagonalStrain(rates=(0, math.nan, 0), duration=1.0)
    with pytest.raises(ValueError, match="rates"):
        DiagonalStrain(rates=(0, 0), duration=1.0)
    with pytest.raises(ValueError, match="sample_every"):
        run(random_packing(n_spheres=50, phi=0.3, seed=0),
            DiagonalStrain(rates=(0, 0, 0), duration=1e-7), sample_every=0)


def test_small_box_refused():
    with pytest.raises(ValueError, match="box"):
        Simulation(random_packing(n_spheres=8, phi=0.3, seed=0))


def test_blow_up_stops_and_keeps_last_good_state(tmp_path):
    p = random_packing(n_spheres=200, phi=0.45, seed=3)
    rate = 2e-5 / p.material.default_time_step()
    # compress with a step 4x above the stability bound: velocity Verlet diverges
    dt = 4 * p.material.stability_bound()
    proto = DiagonalStrain(rates=(-rate,) * 3, duration=3000 * dt)
    ck = tmp_path / "ck.npz"
    with pytest.raises(BlowUpError, match="blow-up") as info:
        run(p, proto, dt=dt, sample_every=20, allow_unstable=True, checkpoint=ck)
    err = info.value
    good = err.packing
    assert good.step > 0 and good.step % 20 == 0  # a sample point
    assert np.all(np.isfinite(good.positions)) and np.all(np.isfinite(good.velocities))
    assert int(err.trace["step"][-1]) == good.step
    assert np.all(np.isfinite(err.trace["kinetic_energy"]))
    assert ck.exists()


def test_checkpoint_of_another_version_refused(tmp_path):
    ck = tmp_path / "ck.npz"
    run(random_packing(n_spheres=50, phi=0.3, seed=0),
        DiagonalStrain(rates=(0, 0, 0), duration=1e-7), checkpoint=ck, max_steps=5)
    with np.load(ck) as z:
        arrays = dict(z)
    meta = json.loads(str(arrays["meta"]))
    old = tmp_path / "old.npz"
    np.savez(old, **{**arrays, "meta": np.array(json.dumps({**meta, "version": 1}))})
    assert CHECKPOINT_VERSION == 2  # version 1 named stages "segments" and the seed "seed"
    with pytest.raises(ValueError, match="checkpoint version must be 2, got 1"):
        resume(old)
    assert resume(ck).complete
