"""Energy of velocity Verlet at fixed box: conserved without dissipation, and with the
seed's dashpots and drag lost exactly as fast as they dissipate."""

import numpy as np
import pytest

import dem_naive
from dem_link import Material, Packing, Simulation, prepare, random_packing


@pytest.fixture(scope="module")
def dense():
    """A jammed packing (phi = 0.70) near mechanical equilibrium, agitated, no dissipation.

    Relaxed with a strong background drag first, then given random velocities
    with a kinetic energy of 1 % of the elastic energy (the quasi-static regime).
    Note: with strong agitation (kinetic energy ~ 10-20 % of the elastic energy)
    the many contacts opening and closing (the force has a kink at zero overlap)
    make the drift over 1e4 steps about 5e-6 to 1.5e-5 at the default step.
    """
    p = prepare(random_packing(n_spheres=250, phi=0.3, seed=11), phi=0.70, relax_steps=0)
    p = prepare(p.with_material(Material(gamma_b=20.0)), phi=0.70, relax_steps=40000)
    p = p.with_material(Material(gamma_n=0.0, gamma_b=0.0))
    sim = Simulation(p)
    e_el = sim.measure()["elastic_energy"]
    rng = np.random.default_rng(0)
    v = rng.normal(size=(p.n_spheres, 3)) / np.sqrt(sim.mass)[:, None]
    v -= (sim.mass[:, None] * v).sum(0) / sim.mass.sum()
    v *= np.sqrt(0.01 * e_el / (0.5 * np.sum(sim.mass[:, None] * v ** 2)))
    return p, v


def agitated(p, v, *, dt=None, material=None):
    """The dense packing with velocities ``v`` (and optionally another material)."""
    mat = p.material if material is None else material
    return Simulation(Packing(radii=p.radii, positions=p.positions, velocities=v, box=p.box,
                              material=mat), dt=dt)


def energy(sim):
    m = sim.measure()
    return m["kinetic_energy"] + m["elastic_energy"]


def energies(sim, t_end, every_t):
    per = int(round(every_t / sim.dt))
    out = [energy(sim)]
    for _ in range(int(round(t_end / every_t))):
        sim.advance(per)
        out.append(energy(sim))
    return np.array(out)


def contacts(sim):
    """The overlapping pairs (i, j), i < j, found over all pairs."""
    i, j, *_ = dem_naive.pair_table(sim.pos, sim.radius, sim.box)
    return set(zip(i.tolist(), j.tolist()))


def test_energy_drift_default_step(dense):
    p, v = dense
    sim = agitated(p, v)
    before = contacts(sim)
    e = energies(sim, 10_000 * sim.dt, 10 * sim.dt)
    after = contacts(sim)
    # not a trivially harmonic system: contacts opened and closed on the way (the force
    # has a kink at zero overlap); measured 222 of 898 opened, 122 new; 5 % each required
    assert len(before - after) > 0.05 * len(before)
    assert len(after - before) > 0.05 * len(before)
    # drift: change of the mean energy between the first and last 1000 steps (the
    # bounded O(dt^2) oscillation of Verlet averages out). The trajectory is chaotic:
    # start velocities changed by 1e-15 relative gave drifts from 6e-8 to 1.8e-6 (this
    # start: 1.8e-6), so 3e-6 is required; a wrong kick or force drifts by orders more
    drift = abs(e[-100:].mean() - e[:100].mean()) / e.mean()
    assert drift < 3e-6


def test_energy_balance_with_dissipation(dense):
    """Seed's material: E(t) - E(0) = -(work of the dashpots and the drag up to t)."""
    p, v = dense
    mat = Material()
    sim = agitated(p, v, material=mat)

    def energy_and_power():
        # dissipated power [W] from the all-pairs twin: gamma_n (d delta/dt)^2 per contact,
        # gamma_b v^2 per sphere (fixed box: no affine part)
        i, j, l, nv, delta, f = dem_naive.contact_forces(sim.pos, sim.vel, sim.radius, sim.box,
                                                         (0.0, 0.0, 0.0), mat.k_n, mat.gamma_n)
        ddot = -np.sum((sim.vel[j] - sim.vel[i]) * nv, axis=1)
        return energy(sim), mat.gamma_n * np.sum(ddot ** 2) + mat.gamma_b * np.sum(sim.vel ** 2)

    kinetic0 = sim.measure()["kinetic_energy"]
    samples = [energy_and_power()]
    for _ in range(1000):
        sim.advance(1)
        samples.append(energy_and_power())
    e, power = np.array(samples).T
    work = np.concatenate([[0.0], np.cumsum(0.5 * (power[1:] + power[:-1]) * sim.dt)])
    # the dissipation is not negligible: measured 55 % of the initial kinetic energy
    assert work[-1] > 0.3 * kinetic0
    # basis: the balance error is O(dt^2) (trapezoid rule, the dashpot and drag of the
    # integrator use the predicted velocity): measured 8e-4, 2e-4 and 4.5e-5 of the
    # work at dt, dt/2 and dt/4; 2e-3 allowed at the default step
    assert np.abs(e - e[0] + work).max() < 2e-3 * work[-1]


def test_second_order_convergence(dense):
    p, v = dense
    dt = 2 * p.material.default_time_step()
    t_end = 2000 * dt
    errs = []
    for h in (dt, dt / 2, dt / 4):
        e = energies(agitated(p, v, dt=h), t_end, 20 * dt)
        errs.append(np.abs(e - e[0]).max() / e[0])
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    # basis: velocity Verlet energy error is O(dt^2): halving dt divides it by 4;
    # contact events add a scatter of about 10 % (measured 3.9 and 4.2)
    assert np.all((ratios > 3.3) & (ratios < 4.8)), ratios
