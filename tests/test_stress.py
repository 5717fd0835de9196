"""Numerical stability of the sampling engines and the RG: extreme temperatures,
energies near the float range, very long runs."""

import warnings

import numpy as np
import pytest

import landscape
import montecarlo
from landscape import Landscape
from montecarlo import Scene, Tapping, _kernels, rg

SAMPLERS = ["metropolis", "rejection_free"]


def _huge_landscape(boundary="reflecting"):
    """Energies up to ±1e300 beside ordinary ones: differences up to ~2e300."""
    rng = np.random.default_rng(4)
    v = rng.normal(0, 1, 200)
    v[::7] = 1e300
    v[3::11] = -1e300
    return Landscape(energy=v, boundary=boundary)


@pytest.mark.parametrize("temperature", [1e-8, 1e-3, 1.0, 1e3, 1e8])
@pytest.mark.parametrize("boundary", ["reflecting", "periodic"])
def test_acceptance_tables_stay_in_range(temperature, boundary):
    for ls in (_huge_landscape(boundary), landscape.sinai(200, boundary=boundary, seed=1)):
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # no overflow or invalid-value warning either
            thresh = np.empty(2 * ls.n_sites, dtype=np.uint64)
            _kernels.metropolis_thresholds(ls.energy, temperature, boundary == "periodic", thresh)
            log_stay, right = np.empty(ls.n_sites), np.empty(ls.n_sites, dtype=np.uint64)
            _kernels.rejection_free_tables(ls.energy, temperature, boundary == "periodic", log_stay, right)
        assert thresh.max() <= 2**53  # acceptance = thresh / 2**53 lies in [0, 1]
        assert np.all(log_stay <= 0) and not np.isnan(log_stay).any()  # log(1 - a), a in [0, 1]
        assert right.max() <= 2**53


@pytest.mark.parametrize("engine", SAMPLERS)
@pytest.mark.parametrize("temperature", [1e-8, 1.0, 1e8])
def test_huge_energies_give_finite_results(engine, temperature):
    ls = _huge_landscape()
    ds = montecarlo.run(Scene(landscape=ls, walkers=500, seed=1, protocol=Tapping(temperature=temperature, taps=300),
                              observables=("energy", "density", "positions")), engine=engine)
    assert np.isfinite(ds.energy).all() and np.isfinite(ds.density).all() and np.isfinite(ds.density_var).all()
    # The energy variance of walkers spread over ±1e300 is ~1e600: beyond float64, reported as inf, never NaN.
    assert not np.isnan(ds.energy_var).any()
    assert ds.positions.min() >= 0 and ds.positions.max() < ls.n_sites
    # No walker ever climbs onto a 1e300 site from below at these temperatures.
    start_high = ls.energy[ds.positions.values[0]] == 1e300
    assert np.all(ls.energy[ds.positions.values[-1, ~start_high]] < 1e300)


def test_rg_on_huge_energies():
    ds = montecarlo.run(Scene(landscape=_huge_landscape(), walkers=300, seed=2,
                              protocol=Tapping(temperature=1.0, taps=10**15)), engine="rg")
    assert np.isfinite(ds.density).all()


def test_a_trillion_steps_per_walker_rejection_free():
    """1e12 steps without integer overflow, and still the exact law: a three-site
    chain whose two wells exchange walkers about once per 1e12 steps."""
    depth, temperature = 27.0, 1.0  # escape rate 0.5 e^-27 per step: about one exchange per 1e12
    ls = Landscape(energy=[0.0, depth, 0.0])  # reflecting: wells at 0 and 2, barrier at 1
    steps = 10**12
    walkers = 20_000
    ds = montecarlo.run(Scene(landscape=ls, walkers=walkers, start=0, samples=[0, 1, steps], seed=3,
                              protocol=Tapping(temperature=temperature, taps=steps), observables=("positions",)),
                        engine="rejection_free")
    assert int(ds.step[-1]) == steps
    # Exact: P^t by repeated squaring of the 3x3 matrix (nonnegative products, stable).
    a = 0.5 * np.exp(-depth / temperature)
    P = np.array([[1 - a, a, 0.0], [0.5, 0.0, 0.5], [0.0, a, 1 - a]])
    p = np.linalg.matrix_power(P, steps)[0]
    frac = np.mean(ds.positions.values[-1] == 2)
    assert 0.05 < p[2] < 0.45  # the check is informative: the wells are far from equal or empty
    assert abs(frac - p[2]) < 5 * np.sqrt(p[2] * (1 - p[2]) / walkers)


@pytest.mark.parametrize("engine", SAMPLERS)
def test_infinite_temperature_is_free_diffusion(engine):
    """T -> inf on a ring: every proposal accepted, mean squared displacement = t."""
    ls = landscape.sinai(1000, boundary="periodic", seed=5)
    t, walkers = 2000, 20_000
    ds = montecarlo.run(Scene(landscape=ls, walkers=walkers, seed=6, samples=[0, t],
                              protocol=Tapping(temperature=1e8, taps=t), observables=("msd",)), engine=engine)
    # x_t is a sum of t independent ±1 steps: var(x^2) = 2 t^2 - 2 t, so SE(msd) ~ sqrt(2) t / sqrt(W).
    assert abs(float(ds.msd[-1]) - t) < 5 * np.sqrt(2.0) * t / np.sqrt(walkers)


@pytest.mark.parametrize("engine", SAMPLERS)
def test_zero_temperature_stops_at_the_descent_minimum(engine):
    ls = landscape.sinai(2000, seed=7)
    ds = montecarlo.run(Scene(landscape=ls, walkers=3000, seed=8, samples=[0, 3000],
                              protocol=Tapping(temperature=1e-8, taps=3000), observables=("positions",)),
                        engine=engine)
    start, end = ds.positions.values
    v = ls.energy
    left = np.where(start > 0, v[np.maximum(start - 1, 0)], np.inf)
    right = np.where(start < 1999, v[np.minimum(start + 1, 1999)], np.inf)
    on_slope = ~((v[start] > left) & (v[start] > right))  # a local maximum may roll either way
    descent = rg.descend_sites(ls, start[on_slope])  # deterministic away from maxima
    np.testing.assert_array_equal(end[on_slope], descent)


@pytest.mark.slow
def test_a_hundred_million_sites_within_memory():
    """A 1e8-site landscape (800 MB of energies) is generated and sampled within a
    bounded memory, and the exact engine, whose solves would need ~30 GB there,
    refuses before it starts instead of exhausting the machine."""
    import resource

    ls = landscape.sinai(10**8, seed=11)
    scene = Scene(landscape=ls, walkers=10_000, seed=1, protocol=Tapping(temperature=1.0, taps=1000))
    for engine in SAMPLERS:
        ds = montecarlo.run(scene, engine=engine)
        assert np.isfinite(ds.density).all() and ds.density[-1] > ds.density[0]
    # peak resident memory: the landscape, its acceptance tables (16 B/site) and copies
    # made while generating it; 6 GB leaves room for the interpreter and numba
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # Linux: kB
    assert peak < 6 * 2**30, f"peak resident memory {peak / 2**30:.1f} GiB"
    with pytest.raises(ValueError, match="engine 'exact' on this scene needs about"):
        montecarlo.run(scene, engine="exact")
