"""Jamming physics on a small packing (slow: run with ``pytest -m slow tests/dem``)."""

import numpy as np
import pytest

from dem_link import cyclic_history, prepare, random_packing


@pytest.fixture(scope="module")
def histories():
    p = prepare(random_packing(n=300, phi=0.3, seed=2), phi=0.60)
    # volumetric strain rate 1000 1/s = strain 2e-6 per step, as in the shipped reference
    return cyclic_history(p, phi_min=0.60, phi_max=[0.70, 0.80], cycles=3,
                          strain_rate=1000.0, sample_every=100)


@pytest.mark.slow
def test_phi_j_range_and_coordination(histories):
    hist, _ = histories
    # REFERENCE.md 3 [measured]: phi_J ~ 0.66 for w = 3; the issue asks 0.64..0.68
    assert np.all((hist["phi_J"] > 0.64) & (hist["phi_J"] < 0.68))
    # isostaticity of frictionless spheres: C* -> 6 at jamming (O'Hern 2003); 0.5 allowed
    assert np.all(np.abs(hist["coordination_J"] - 6.0) < 0.5)


@pytest.mark.slow
def test_pressure_linear_just_above_jamming(histories):
    hist, traces = histories
    for a, tr in traces.items():
        m = int(tr["cycle"].max())
        sel = ((tr["cycle"] == m) & (tr["stage"] == 1) & (tr["p_star"] > 1e-4)
               & (tr["p_star"] < 5e-3)).values
        x, y = tr["phi"].values[sel], tr["p_star"].values[sel]
        c = np.polyfit(x, y, 1)
        r2 = 1 - np.sum((y - np.polyval(c, x)) ** 2) / np.sum((y - y.mean()) ** 2)
        # linear springs: p ~ (phi - phi_J) (O'Hern 2003); the fit's zero is phi_J
        assert r2 > 0.98, (a, r2)
        assert -c[1] / c[0] == pytest.approx(float(hist["phi_J"].sel(phi_max=a, cycle=m)),
                                             abs=2e-3)


@pytest.mark.slow
def test_higher_amplitude_gives_higher_phi_j(histories):
    hist, _ = histories
    last = hist["phi_J"].sel(cycle=3)
    # REFERENCE.md 3 [seed]: higher over-compression amplitude gives a higher phi_J
    assert float(last.sel(phi_max=0.80)) > float(last.sel(phi_max=0.70))
