"""Jamming physics on a small packing (slow: run with ``pytest -m slow tests/dem``).

N = 400, loading at a volumetric strain rate of 1000 1/s, unloading at 250 1/s
(near jamming the relaxation slows down: at 1000 1/s the pressure keeps a foot
of about 0.002 in phi below its linear extrapolation, at 200-250 1/s it is
within about 5e-4), 3 cycles to phi_max = 0.68 and 0.85. About 3-5 minutes on
one core.
"""

import numpy as np
import pytest

from dem_link import cyclic_history, prepare, random_packing


@pytest.fixture(scope="module")
def histories():
    p = prepare(random_packing(n_spheres=400, phi=0.3, seed=5), phi=0.60)
    return cyclic_history(p, phi_min=0.60, phi_max=[0.68, 0.85], cycles=3,
                          strain_rate=1000.0, unload_strain_rate=250.0, sample_every=200)


@pytest.mark.slow
def test_phi_j_range_and_coordination(histories):
    hist, _ = histories
    # docs/model.md: phi_J ~ 0.66 for w = 3; the shipped reference (N = 500,
    # unloading at 1000 1/s) has 0.6575-0.6664. Allowed 0.655-0.672 for the scatter of
    # N = 400 (~0.002), the other amplitudes and rate (measured here 0.658-0.669).
    # Equal spheres jam near 0.64 (O'Hern 2003: 0.639), outside the range.
    assert np.all((hist["phi_J"] > 0.655) & (hist["phi_J"] < 0.672)), hist["phi_J"].values
    # isostaticity of frictionless spheres: C* -> 6 at jamming (O'Hern 2003); 0.5 allowed
    assert np.all(np.abs(hist["coordination_J"] - 6.0) < 0.5)


@pytest.mark.slow
def test_pressure_linear_just_above_jamming(histories):
    hist, traces = histories
    for a, tr in traces.items():
        for m in (1, 2, 3):
            pj = float(hist["phi_J"].sel(phi_max=a, cycle=m))
            sel = ((tr["cycle"] == m) & (tr["stage"] == 1) & (tr["p_star"] > 1e-4)
                   & (tr["p_star"] < 5e-3)).values
            x, y = tr["phi"].values[sel], tr["p_star"].values[sel]
            c = np.polyfit(x, y, 1)
            r2 = 1 - np.sum((y - np.polyval(c, x)) ** 2) / np.sum((y - y.mean()) ** 2)
            # linear springs: p ~ (phi - phi_J) (O'Hern 2003): a straight line whose zero
            # is phi_J (1e-3 allowed for the rounding within p* < 1e-4 at a finite rate)
            assert r2 > 0.99, (a, m, r2)
            assert -c[1] / c[0] == pytest.approx(pj, abs=1e-3), (a, m)
            # and the exponent of p* against phi - phi_J is near 1 (not 1.5 or 2)
            e = np.polyfit(np.log(x - pj), np.log(y), 1)[0]
            assert 0.8 < e < 1.3, (a, m, e)


@pytest.mark.slow
def test_pressure_slope_from_the_contact_law(histories):
    """d p*/d phi just above jamming against the affine estimate of linear springs.

    Affine overlaps delta = d (phi - phi_J) / (3 phi_J) of C contacts per sphere of
    diameter d, each pushing with k_n delta along its branch vector d, give the virial
    pressure p = C k_n (phi - phi_J) / (3 pi d), i.e. d p*/d phi = C / (3 pi), about 0.65
    at C = 6. The affine response bounds the bulk stiffness from above (non-affine
    relaxation can only lower it); w = 3 raises the estimate by under 10 %.
    """
    hist, _ = histories
    ratio = hist["p_slope"] / (hist["coordination_J"] / (3 * np.pi))
    # measured 0.63-0.69; a pressure off by a factor 2 gives 0.32 or 1.3
    assert np.all((ratio > 0.5) & (ratio < 1.1)), ratio.values


@pytest.mark.slow
def test_higher_amplitude_gives_higher_phi_j(histories):
    hist, _ = histories
    # docs/model.md: higher over-compression amplitude gives a higher phi_J;
    # compared cycle by cycle (measured difference ~0.005, N=400 scatter ~0.002)
    hi = hist["phi_J"].sel(phi_max=0.85)
    lo = hist["phi_J"].sel(phi_max=0.68)
    assert np.all(hi.values > lo.values)


@pytest.fixture(scope="module")
def sheared():
    from dem_link import CyclicCompression, jamming_points, run, shear_jamming_series
    p = prepare(random_packing(n_spheres=400, phi=0.3, seed=5), phi=0.60)
    res = run(p, CyclicCompression(phi_min=0.64, phi_max=0.85, cycles=2, strain_rate=1000.0,
                                   unload_strain_rate=250.0), sample_every=200)
    phi_j0 = float(jamming_points(res.trace)["phi_J"][-1])
    phis = phi_j0 - np.array([0.022, 0.015, 0.009, 0.004])
    return phi_j0, shear_jamming_series(res.packing, phi=phis, strain_rate=500.0,
                                        max_strain=0.4)


@pytest.mark.slow
def test_shear_jamming(sheared):
    from dem_link import fit_shear_law
    phi_j0, ser = sheared
    eps = ser["eps_sj"].values
    # docs/model.md: shear jams an unjammed packing (phi < phi_J) at a finite
    # strain, the sooner the closer phi is to phi_J (measured 0.145 ... 0.021)
    assert np.all(np.isfinite(eps)) and np.all(eps > 0) and np.all(eps < 0.4)
    assert np.all(np.diff(eps) < 0)
    fit = fit_shear_law(ser["phi"].values, eps, phi_j0=phi_j0, fixed={"alpha": 1.37})
    free = fit.sel(parameter=["phi_sj", "eps_0"])
    assert bool(fit.converged), str(fit.reason.values)
    assert np.all(np.isfinite(fit.value)) and np.all(free.stderr > 0)
    assert float(fit.value.sel(parameter="phi_sj")) < ser["phi"].values.min()  # phi_SJ below every sheared phi
