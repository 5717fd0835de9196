"""Two-sphere collision against the analytic linear spring-dashpot (docs/model.md)."""

import math

import numpy as np
import pytest

from dem_link import Material, Packing, Simulation


def collide(mat, r1, r2, v0, dt=None):
    """Head-on collision; returns (contact duration [s], restitution)."""
    box = np.full(3, 20 * max(r1, r2) + 0.01)
    mat_dt = mat.default_time_step() if dt is None else dt
    gap = 10.3 * mat_dt * v0  # contact after about 10 steps of free flight
    x0 = 0.5 * box[0]
    pos = np.array([[x0 - r1 - gap / 2, box[1] / 2, box[2] / 2],
                    [x0 + r2 + gap / 2, box[1] / 2, box[2] / 2]])
    vel = np.array([[v0 / 2, 0, 0], [-v0 / 2, 0, 0]])
    sim = Simulation(Packing(radii=[r1, r2], positions=pos, velocities=vel, box=box,
                             material=mat), dt=dt)

    def overlap():
        return r1 + r2 - abs(sim.pos[1, 0] - sim.pos[0, 0])

    times, deltas = [sim.time], [overlap()]
    while True:
        sim.advance(1)
        times.append(sim.time)
        deltas.append(overlap())
        if deltas[-2] > 0 >= deltas[-1]:
            break
        assert len(times) < 10 ** 5
    t, d = np.array(times), np.array(deltas)
    k_in = np.nonzero(d > 0)[0][0]
    # linear interpolation of the zero crossings of the overlap
    t_in = t[k_in - 1] - d[k_in - 1] * (t[k_in] - t[k_in - 1]) / (d[k_in] - d[k_in - 1])
    t_out = t[-2] - d[-2] * (t[-1] - t[-2]) / (d[-1] - d[-2])
    sim.advance(2)  # free flight: velocities no longer change (gamma_b = 0)
    v_after = sim.vel[1, 0] - sim.vel[0, 0]
    return t_out - t_in, v_after / v0


@pytest.mark.parametrize("which", ["smallest", "mean"])
def test_contact_time_and_restitution(which):
    mat = Material(gamma_b=0.0)
    r = mat.r_min if which == "smallest" else mat.mean_radius
    tc, e = collide(mat, r, r, v0=0.5)
    # analytic values, computed here from docs/model.md (not by the code under test)
    m = mat.density * 4 / 3 * math.pi * r ** 3
    m_red = m / 2
    eta = mat.gamma_n / (2 * m_red)
    omega = math.sqrt(mat.k_n / m_red - eta ** 2)
    tc_exact = math.pi / omega
    e_exact = math.exp(-eta * tc_exact)
    # basis: Verlet phase error (omega dt)^2/24 ~ 2e-4 at 50 steps per smallest contact,
    # crossing interpolation error O((eta dt)^2); 1e-3 relative as required
    assert tc == pytest.approx(tc_exact, rel=1e-3)
    assert e == pytest.approx(e_exact, rel=1e-3)


def test_unequal_spheres_and_reference_numbers():
    mat = Material(gamma_b=0.0)
    tc, e = collide(mat, mat.r_min, mat.r_max, v0=0.3)
    assert tc == pytest.approx(mat.contact_time(mat.r_min, mat.r_max), rel=1e-3)
    assert e == pytest.approx(mat.restitution(mat.r_min, mat.r_max), rel=1e-3)
    # docs/model.md quotes two significant digits for the seed's material
    assert mat.contact_time(mat.r_min, mat.r_min) == pytest.approx(1.0e-7, rel=0.05)
    assert mat.restitution(mat.r_min, mat.r_min) == pytest.approx(0.91, abs=0.005)
    assert mat.contact_time(1e-3, 1e-3) == pytest.approx(2.9e-7, rel=0.02)
    assert mat.restitution(1e-3, 1e-3) == pytest.approx(0.97, abs=0.005)
