"""Plain, obviously correct twins of the DEM kernels (all pairs, numpy).

Imported by the tests as ``import dem_naive`` (pytest puts ``tests/dem`` on
``sys.path`` since the directory has no ``__init__.py``).
"""

import numpy as np


def pair_table(pos, radius, box):
    """All overlapping pairs i < j with minimum-image branch vectors l = x_j - x_i."""
    n = len(radius)
    i, j = np.triu_indices(n, 1)
    l = pos[j] - pos[i]
    l -= box * np.round(l / box)
    d = np.linalg.norm(l, axis=1)
    delta = radius[i] + radius[j] - d
    c = delta > 0
    return i[c], j[c], l[c], d[c], delta[c]


def contact_forces(pos, vel, radius, box, rates, k, gam):
    """Per-contact normal force magnitude f (on j along n) and the pair data."""
    i, j, l, d, delta = pair_table(pos, radius, box)
    nv = l / d[:, None]
    dv = vel[j] - vel[i] + np.asarray(rates) * l
    ddot = -np.sum(dv * nv, axis=1)
    f = k * delta + gam * ddot
    return i, j, l, nv, delta, f


def forces(pos, vel, radius, box, rates, k, gam, gamb):
    """Total force on every particle: contacts (all pairs) and background drag."""
    i, j, l, nv, delta, f = contact_forces(pos, vel, radius, box, rates, k, gam)
    out = np.zeros_like(pos)
    np.add.at(out, j, f[:, None] * nv)
    np.add.at(out, i, -f[:, None] * nv)
    return out - gamb * vel


def elastic_energy(pos, radius, box, k):
    _, _, _, _, delta = pair_table(pos, radius, box)
    return 0.5 * k * np.sum(delta ** 2)


def measure(pos, vel, radius, mass, box, rates, k, gam):
    """Stress (static, kinetic) [Pa], C*, rattler fraction, fabric, energies."""
    i, j, l, nv, delta, f = contact_forces(pos, vel, radius, box, rates, k, gam)
    vol = np.prod(box)
    sig_c = np.einsum("ca,cb->ab", l, f[:, None] * nv) / vol
    sig_k = np.einsum("i,ia,ib->ab", mass, vel, vel) / vol
    counts = np.bincount(i, minlength=len(radius)) + np.bincount(j, minlength=len(radius))
    nonr = counts >= 4
    return {
        "stress_static": sig_c,
        "stress_kinetic": sig_k,
        "coordination": counts[nonr].sum() / nonr.sum(),
        "rattler_fraction": 1 - nonr.mean(),
        "fabric": np.einsum("ca,cb->ab", nv, nv) / len(f),
        "n_contacts": len(f),
        "elastic_energy": 0.5 * k * np.sum(delta ** 2),
        "kinetic_energy": 0.5 * np.sum(mass[:, None] * vel ** 2),
    }
