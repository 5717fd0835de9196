"""Stress, fabric, coordination against the plain reference and the energy derivative."""

import numpy as np
import pytest

import dem_naive
from dem_link import Material, Packing, Simulation


@pytest.fixture(scope="module")
def packing():
    mat = Material()
    rng = np.random.default_rng(7)
    n = 400
    r = rng.uniform(mat.r_min, mat.r_max, n)
    box = np.array([1.0, 0.95, 1.05]) * (4 / 3 * np.pi * np.sum(r ** 3) / 0.7) ** (1 / 3)
    return Packing(radii=r, positions=rng.random((n, 3)) * box,
                   velocities=rng.normal(0, 0.05, (n, 3)), box=box, material=mat)


def elastic_energy_scaled(p, factors):
    f = np.asarray(factors)
    return dem_naive.elastic_energy(p.positions * f, p.radii, p.box * f, p.material.k_n)


def test_virial_pressure_equals_energy_derivative(packing):
    p = packing.at_rest()
    m = Simulation(p).measure()
    vol = p.volume
    h = 1e-6
    # isotropic scaling by lambda: V = lambda^3 V0, p = -dE/dV = -(dE/dlambda) / (3 V0)
    dE = (elastic_energy_scaled(p, [1 + h] * 3) - elastic_energy_scaled(p, [1 - h] * 3)) / (2 * h)
    p_fd = -dE / (3 * vol)
    # basis: central difference error O(h^2) ~ 1e-12, round-off ~ 1e-16 / h ~ 1e-10
    assert m["pressure_static"] == pytest.approx(p_fd, rel=1e-6)
    assert m["pressure_kinetic"] == 0.0
    # each diagonal component from stretching one axis: sigma_aa = -(1/V) dE/d eps_aa
    for a in range(3):
        up, dn = np.ones(3), np.ones(3)
        up[a] += h
        dn[a] -= h
        s_fd = -(elastic_energy_scaled(p, up) - elastic_energy_scaled(p, dn)) / (2 * h) / vol
        assert m["stress_static"][a, a] == pytest.approx(s_fd, rel=1e-6)


def test_measurements_match_reference(packing):
    p = packing
    sim = Simulation(p)
    rates = (10.0, -5.0, 0.0)
    m = sim.measure(rates=rates)
    mass = p.material.density * 4 / 3 * np.pi * p.radii ** 3
    ref = dem_naive.measure(p.positions, p.velocities, p.radii, mass, p.box, rates,
                            p.material.k_n, p.material.gamma_n)
    for key in ("stress_static", "stress_kinetic", "fabric"):
        scale = np.abs(ref[key]).max()
        assert np.abs(m[key] - ref[key]).max() <= 1e-12 * scale, key  # summation order only
    for key in ("coordination", "rattler_fraction", "n_contacts"):
        assert m[key] == ref[key], key
    for key in ("elastic_energy", "kinetic_energy"):
        assert m[key] == pytest.approx(ref[key], rel=1e-12), key
    assert m["pressure"] == pytest.approx(np.trace(ref["stress_static"] + ref["stress_kinetic"]) / 3,
                                          rel=1e-12)
    assert np.trace(m["fabric"]) == pytest.approx(1.0, rel=1e-12)
    assert m["p_star"] == pytest.approx(m["pressure_static"] * 2 * p.radii.mean() / p.material.k_n)
