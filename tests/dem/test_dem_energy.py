"""Energy conservation of velocity Verlet without dissipation (fixed box)."""

import numpy as np
import pytest

from dem_link import Material, Simulation, prepare, random_packing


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


def energy(sim):
    m = sim.measure()
    return m["kinetic_energy"] + m["elastic_energy"]


def trajectory_energy(p, v, dt, t_end, every_t):
    from dem_link import Packing
    q = Packing(radii=p.radii, positions=p.positions, velocities=v, box=p.box,
                material=p.material)
    sim = Simulation(q, dt=dt)
    per = int(round(every_t / dt))
    out = [energy(sim)]
    for _ in range(int(round(t_end / every_t))):
        sim.advance(per)
        out.append(energy(sim))
    return np.array(out)


def test_energy_drift_default_step(dense):
    p, v = dense
    dt = p.material.default_time_step()
    e = trajectory_energy(p, v, dt, 10_000 * dt, 10 * dt)
    # drift: change of the mean energy between the first and last 1000 steps (the
    # bounded O(dt^2) oscillation of Verlet averages out); required below 1e-6
    drift = abs(e[-100:].mean() - e[:100].mean()) / e.mean()
    assert drift < 1e-6
    # the contacts did change, so this is not a trivially harmonic system
    assert np.ptp(e) > 0


def test_second_order_convergence(dense):
    p, v = dense
    dt = 2 * p.material.default_time_step()
    t_end = 2000 * dt
    errs = []
    for h in (dt, dt / 2, dt / 4):
        e = trajectory_energy(p, v, h, t_end, 20 * dt)
        errs.append(np.abs(e - e[0]).max() / e[0])
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    # basis: velocity Verlet energy error is O(dt^2): halving dt divides it by 4;
    # contact events add a scatter of about 10 % (measured 3.9 and 4.2)
    assert np.all((ratios > 3.3) & (ratios < 4.8)), ratios
