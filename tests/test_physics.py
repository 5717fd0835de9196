"""Long physics validations against docs/model.md (marked slow: run with -m slow).

Measured with these exact settings on the 2-core machine (README, "Validations"):
slope ratio 0.962; Kesten ratios for t >= 1e5 within 0.98..1.02 with t0 fitted on the
same data (no longer done), within 0.98..1.01 with t0 fitted on the other run (see the test).
"""

import numpy as np
import pytest
from scipy.optimize import curve_fit

import landscape
import montecarlo
from montecarlo import Scene, Tapping, fit

pytestmark = pytest.mark.slow


def _sinai_run(landscape_seed, walker_seed):
    """1e4 walkers from a uniform start on one Sinai landscape of 2**21 sites (so the
    walkers sample many independent valleys and stay far from the walls and the
    global minimum: Gamma_eq ~ 0.81 sqrt(L) ~ 1200 >> T ln t), T = step = 1, 1e6 taps."""
    ls = landscape.sinai(2**21, seed=landscape_seed)
    scene = Scene(landscape=ls, walkers=10_000, protocol=Tapping(temperature=1.0, taps=10**6), samples=41,
                  seed=walker_seed, observables=("energy", "density", "msd", "positions"))
    return ls, montecarlo.run(scene, engine="metropolis")


@pytest.fixture(scope="module")
def long_run():
    return _sinai_run(11, 5)


@pytest.fixture(scope="module")
def independent_run():
    """The same scene on another landscape with other walkers (seeds 12 and 6)."""
    return _sinai_run(12, 6)


def test_log_linear_compaction_slope(long_run):
    """d nu / d ln t -> (4/3) T / (v_mean - v_min) in the log-linear regime (Fisher, Le
    Doussal, Monthus: the depth reached grows as (4/3) Gamma)."""
    ls, ds = long_run
    late = ds.density.sel(tap=slice(10**4, None))
    result = fit.loglinear(late)  # nu = a + b ln t; t0 only shifts a
    slope = float(result.value.sel(parameter="b"))
    predicted = (4 / 3) * 1.0 / (ls.v_mean - ls.v_min)
    # docs/model.md: Metropolis at T = s = 1 approaches 4/3 from below (about 7 % low up to 1e7);
    # the tolerance is 10 %.
    assert abs(slope / predicted - 1) < 0.10


def _kesten_law(lt, log_t0):
    """Kesten-Golosov at T = step = 1: mean x^2 = (61/45) (T ln(t/t0))^4 / step^4."""
    return 61 / 45 * (lt - log_t0) ** 4


def _late_msd(ds):
    """ln t, the mean squared displacement and its relative standard error (from the
    walkers' variance: independent walkers) at the samples t >= 1e5."""
    late = ds.sel(tap=slice(10**5, None))
    x2 = (late.positions.values - ds.positions.values[0]).astype(float) ** 2  # reflecting: no winding
    np.testing.assert_allclose(late.msd.values, x2.mean(axis=1), rtol=1e-12)
    rel_se = x2.std(axis=1, ddof=1) / np.sqrt(x2.shape[1]) / x2.mean(axis=1)
    return np.log(late.tap.values.astype(float)), late.msd.values, rel_se


def test_mean_squared_displacement_follows_kesten(long_run, independent_run):
    """mean x^2 -> (61/45) (T ln(t/t0))^4 / step^4 (Kesten-Golosov), with t0 fitted on the
    other, independent run: never on the data it checks. Both ways round."""
    runs = [_late_msd(long_run[1]), _late_msd(independent_run[1])]
    for (lt, msd, rel_se), (lt_fit, msd_fit, rel_se_fit) in (runs, runs[::-1]):
        (log_t0,), _ = curve_fit(_kesten_law, lt_fit, msd_fit, p0=[4.0])
        ratio = msd / _kesten_law(lt, log_t0)
        # Tolerance: the msd's statistical error. Each run's msd has a relative standard error
        # of 1.9 % per sample (walkers' variance), nearly the same at every t (a walker far out
        # stays far out), so it sets the fitted t0 of the fitting run and the level of the
        # checked run alike: the ratio's standard error is the two in quadrature, 2.7 %.
        # Measured: these two runs 0.981..1.009 (at most 0.7 standard errors); over runs of seeds
        # 11/5, 12/6, 13/7, 14/8, each checked with the t0 of each other, fitted log_t0 2.97..3.13
        # and ratios 0.932..1.078, at most 2.8 of these standard errors. (The 2 % of a t0 fitted
        # on the same data is that fit absorbing the run's level; it cannot be had out of sample
        # without more walkers.) Asserted: 4 standard errors at every sample, about 11 %.
        # (The run of seeds 11/5 at T = 1.15 instead, checked so: ratios 1.35..1.42.)
        se = np.hypot(rel_se, rel_se_fit.mean())
        assert np.all(np.abs(ratio - 1) < 4 * se), (log_t0, ratio, se)
