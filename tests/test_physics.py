"""Long physics validations against REFERENCE.md section 1 (marked slow: run with -m slow).

Measured with these exact settings on the 2-core machine (README, "Validations"):
slope ratio 0.962 and Kesten ratios within 0.98..1.02 for t >= 1e5.
"""

import numpy as np
import pytest
from scipy.optimize import curve_fit

import landscape
import montecarlo
from montecarlo import Scene, Tapping, fit

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def long_run():
    """1e4 walkers from a uniform start on one Sinai landscape of 2**21 sites (so the
    walkers sample many independent valleys and stay far from the walls and the
    global minimum: Gamma_eq ~ 0.81 sqrt(L) ~ 1200 >> T ln t), T = step = 1, 1e6 taps."""
    ls = landscape.sinai(2**21, seed=11)
    scene = Scene(landscape=ls, walkers=10_000, protocol=Tapping(temperature=1.0, taps=10**6), samples=41,
                  seed=5, observables=("energy", "density", "msd"))
    return ls, montecarlo.run(scene, engine="metropolis")


def test_log_linear_compaction_slope(long_run):
    """d nu / d ln t -> (4/3) T / (v_mean - v_min) in the log-linear regime (Fisher, Le
    Doussal, Monthus: the depth reached grows as (4/3) Gamma)."""
    ls, ds = long_run
    late = ds.density.sel(tap=slice(10**4, None))
    result = fit.loglinear(late)  # nu = a + b ln t; t0 only shifts a
    slope = float(result.value.sel(parameter="b"))
    predicted = (4 / 3) * 1.0 / (ls.v_mean - ls.v_min)
    # REFERENCE: Metropolis at T = s = 1 approaches 4/3 from below (about 7 % low up to 1e7);
    # the tolerance is 10 %.
    assert abs(slope / predicted - 1) < 0.10


def test_mean_squared_displacement_follows_kesten(long_run):
    """mean x^2 -> (61/45) (T ln(t/t0))^4 / step^4 with t0 fitted (Kesten-Golosov)."""
    _, ds = long_run
    late = ds.sel(tap=slice(10**5, None))
    lt, msd = np.log(late.tap.values.astype(float)), late.msd.values

    def law(lt, log_t0):
        return 61 / 45 * (lt - log_t0) ** 4

    (log_t0,), _ = curve_fit(law, lt, msd, p0=[4.0])
    assert np.all(np.abs(msd / law(lt, log_t0) - 1) < 0.10)
