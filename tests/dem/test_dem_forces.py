"""Verlet-list / cell-list forces against the all-pairs reference; momentum."""

import numpy as np
import pytest

import dem_naive
from dem_link import Material, Packing, Simulation


def overlapping_packing(n, phi, seed, material=None, speed=0.1):
    """Uniform random centres (overlaps allowed), random velocities."""
    mat = Material() if material is None else material
    rng = np.random.default_rng(seed)
    r = rng.uniform(mat.r_min, mat.r_max, n)
    length = (4 / 3 * np.pi * np.sum(r ** 3) / phi) ** (1 / 3)
    box = np.array([1.0, 1.1, 0.9]) * length
    return Packing(radii=r, positions=rng.random((n, 3)) * box,
                   velocities=rng.normal(0, speed, (n, 3)), box=box, material=mat)


def scale(f_ref, pos, vel, p):
    """Force scale: the largest sum of contact-force magnitudes on one particle."""
    i, j, l, nv, delta, f = dem_naive.contact_forces(
        pos, vel, p.radii, p.box, (0, 0, 0), p.material.k_n, p.material.gamma_n)
    s = np.zeros(p.n_spheres)
    np.add.at(s, i, np.abs(f))
    np.add.at(s, j, np.abs(f))
    return s.max()


@pytest.mark.parametrize("n, phi", [(60, 0.55), (700, 0.62)])  # all-pairs path, cell path
def test_forces_match_all_pairs(n, phi):
    p = overlapping_packing(n, phi, seed=n)
    sim = Simulation(p)
    ncell = np.floor(p.box / sim.rc_max)
    assert (ncell.min() < 3) == (n == 60)  # both neighbour-search paths are exercised
    rates = np.array([3.0, -1.0, 2.0])
    f = sim.compute_forces(rates=rates).copy()
    mat = p.material
    ref = dem_naive.forces(p.positions, p.velocities, p.radii, p.box, rates, mat.k_n,
                           mat.gamma_n, mat.gamma_b)
    # basis: both sum the same ~10 contact forces per particle in different orders;
    # round-off ~1e-16 of the force scale
    assert np.abs(f - ref).max() <= 1e-12 * scale(ref, p.positions, p.velocities, p)
    # periodic images are really used: some contacts cross the boundary
    i, j, l, *_ = dem_naive.pair_table(p.positions, p.radii, p.box)
    raw = p.positions[j] - p.positions[i]
    assert np.any(np.abs(raw - l) > 0.5 * p.box.min())


def test_forces_after_motion_and_compression():
    """After many steps with compression the Verlet list is still complete."""
    mat = Material(gamma_b=0.0)
    p = overlapping_packing(500, 0.5, seed=3, material=mat, speed=2.0)
    sim = Simulation(p)
    rates = np.array([-2e4, -1e4, 5e3])
    sim.advance(3000, rates)
    assert sim.n_rebuilds > 2
    f = sim.compute_forces(rates=rates, velocities=sim.vel).copy()
    ref = dem_naive.forces(sim.pos, sim.vel, sim.radius, sim.box, rates, mat.k_n,
                           mat.gamma_n, mat.gamma_b)
    q = Packing(radii=sim.radius, positions=sim.pos, box=sim.box, material=mat)
    assert np.abs(f - ref).max() <= 1e-12 * scale(ref, sim.pos, sim.vel, q)


def test_momentum_conserved():
    mat = Material(gamma_b=0.0)  # the drag alone changes the momentum
    p = overlapping_packing(400, 0.6, seed=5, material=mat, speed=1.0)
    sim = Simulation(p)
    assert np.abs(sim.force.sum(axis=0)).max() <= 1e-12 * np.abs(sim.force).sum()
    mom0 = (sim.mass[:, None] * sim.vel).sum(axis=0)
    norm = (sim.mass[:, None] * np.abs(sim.vel)).sum()
    sim.advance(2000, (1e3, -2e3, 0.0))
    mom = (sim.mass[:, None] * sim.vel).sum(axis=0)
    # basis: pairwise antisymmetric forces; round-off of 2000 steps * N terms ~ 1e-13
    assert np.abs(mom - mom0).max() <= 1e-12 * norm
