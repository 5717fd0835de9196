"""Numerical stability of the sampling engines and the RG: extreme temperatures,
energies near the float range, very long runs."""

import math
import warnings

import numpy as np
import pytest

import landscape
import naive
import montecarlo
from landscape import Landscape
from montecarlo import Scene, Tapping, _exact_kernels, _metropolis_kernels, _rejection_free_kernels, rg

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
            _metropolis_kernels.thresholds(0, ls.n_sites, ls.energy, temperature, boundary == "periodic", thresh)
            log_stay, table = _rejection_free_tables(ls, temperature)
        assert thresh.max() <= 2**53  # acceptance = thresh / 2**53 lies in [0, 1]
        assert np.all(log_stay <= 0) and not np.isnan(log_stay).any()  # log(1 - a), a in [0, 1]
        assert table[:, 0].max() <= 2**53 and table[:, 2:].max() <= 2**53
        assert np.all((table[:, 1] <= 2**53) | ((table[:, 1] == _rejection_free_kernels.STUCK) & (log_stay == 0)))
        _assert_short_waits_match_the_log(log_stay, table)


@pytest.mark.parametrize("temperature", [1e-3, 1.0, 1e3])
@pytest.mark.parametrize("boundary", ["reflecting", "periodic"])
def test_tables_hold_the_plain_acceptances(temperature, boundary):
    # Metropolis's table and the exact engine's move probabilities against the plain
    # min(1, exp(-dV / T)) per move, bit for bit: equal steps (binary increments), huge
    # ones (overflow to exp(-inf) = 0), walls and the ring; the table also built in two
    # pieces, whose second starts from its own left move.
    periodic = boundary == "periodic"
    for ls in (_huge_landscape(boundary), landscape.sinai(200, increments="binary", boundary=boundary, seed=3)):
        n = ls.n_sites
        plain = np.zeros((n, 2))
        for x in range(n):
            for d, y in enumerate((x - 1, x + 1)):
                if 0 <= y < n or periodic:
                    plain[x, d] = naive.acceptance(ls.energy, x, y % n, temperature)
        thresh = np.empty(2 * n, dtype=np.uint64)
        for first, stop in ((0, n), (0, 37), (37, n)):
            _metropolis_kernels.thresholds(first, stop, ls.energy, temperature, periodic, thresh)
        np.testing.assert_array_equal(thresh, np.ceil(plain.ravel() * 2.0**53).astype(np.uint64))
        left, right = np.empty(n), np.empty(n)
        _exact_kernels.move_probabilities(ls.energy, temperature, periodic, left, right)
        np.testing.assert_array_equal(np.stack([left, right], axis=1), 0.5 * plain)


def _rejection_free_tables(ls, temperature):
    log_stay = np.empty(ls.n_sites)
    table = np.empty((ls.n_sites, 1 + _rejection_free_kernels.SHORT_WAITS), dtype=np.uint64)
    _rejection_free_kernels.tables(0, ls.n_sites, ls.energy, temperature, ls.boundary == "periodic", log_stay, table)
    return log_stay, table


def _assert_short_waits_match_the_log(log_stay, table, window=64):
    """Every wait the row decides equals ``1 + floor(log(u) / log_stay)`` (in plain Python
    floats), and the row decides every draw outside the bands below c_3, for each draw
    within ``window`` of each band edge c_j and c_j + 2 MARGIN, where a wrong boundary would
    show, and for k = 2**53 - 1 (u = 2**-53). A draw the row leaves to the ``log`` takes
    the kernel's ``_extra_steps``, compared too."""
    kernels = _rejection_free_kernels
    top = 2**53
    for x in range(log_stay.size):
        ls = log_stay[x]
        if ls == 0.0:
            assert table[x, 1] == kernels.STUCK  # never moves: the kernel draws no wait
            continue
        assert table[x, 1] != kernels.STUCK
        edges = [int(c) + e for c in table[x, 1:] for e in (0, 2 * kernels.MARGIN)]
        ks = {top - 1} | {k + d for k in edges for d in range(-window, window) if 0 <= k + d < top}
        c1, c2, c3 = (int(c) for c in table[x, 1:])
        for k in sorted(ks):
            short = kernels._short_wait(np.uint64(k), table[x, 1], table[x, 2], table[x, 3])
            in_band = c1 <= k < c1 + 2 * kernels.MARGIN or c2 <= k < c2 + 2 * kernels.MARGIN
            assert (short > 0) == (k < c3 and not in_band), (x, k)
            wait = short if short > 0 else 1.0 + kernels._extra_steps(np.uint64(k), ls)
            with np.errstate(over="ignore"):  # the wait is inf past the float range, as the kernel's
                expected = 1.0 + np.floor(math.log(1.0 - k * 2.0**-53) / ls)
            assert wait == expected, (x, ls, k)


@pytest.mark.parametrize("temperature", [0.05, 0.3, 1.0, 3.0])
def test_short_waits_from_the_table_equal_the_log(temperature):
    # Sites from "never moves" to "always moves": a Sinai landscape and a binary one (many
    # equal moves) at four temperatures.
    for ls in (landscape.sinai(300, seed=2), landscape.sinai(300, increments="binary", seed=3)):
        _assert_short_waits_match_the_log(*_rejection_free_tables(ls, temperature))


def _first_longer_wait(ls, j):
    """The least draw bits k whose wait ``1 + floor(log(u) / ls)`` exceeds j steps (2**53
    if none), by bisection: the wait does not decrease with k."""
    def longer(k):
        return math.log(1.0 - k * 2.0**-53) / ls >= j

    lo, hi = 0, 2**53 - 1  # longer(0) is False (log 1 = 0)
    if not longer(hi):
        return 2**53
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if longer(mid) else (mid, hi)
    return hi


@pytest.mark.parametrize("temperature", [0.05, 0.3, 1.0, 3.0])
def test_wait_boundaries_lie_within_five_of_their_estimates(temperature):
    # tables' docstring: K_j = c_j + MARGIN is within 5 draws of the true boundary (1 from
    # the truncation, 3 from the recurrence, 0.74 from log_stay's rounding); the bands
    # (MARGIN = 16) rely on it, with room to spare.
    kernels = _rejection_free_kernels
    for ls in (landscape.sinai(300, seed=2), landscape.sinai(300, increments="binary", seed=3)):
        log_stay, table = _rejection_free_tables(ls, temperature)
        for x in np.flatnonzero((log_stay < 0) & (log_stay > -np.inf)):
            for j in range(1, kernels.SHORT_WAITS + 1):
                boundary = _first_longer_wait(log_stay[x], j)
                estimate = int(table[x, j]) + kernels.MARGIN
                if table[x, j] == 0:  # clamped: the estimate was at most MARGIN
                    assert boundary <= kernels.MARGIN + 5, (x, j)
                else:
                    assert abs(estimate - boundary) <= 5, (x, j, estimate, boundary)


def _walls_and_minima(ls):
    """Each site's compartment in ``_huge_landscape``: the runs of sites below +1e300
    (barriers of ~1e300 fence them in), and the deepest site of each; -1 on a wall."""
    wall = ls.energy == 1e300
    run = np.cumsum(wall)  # a new compartment starts after every wall site
    run[wall] = -1
    bottoms = {r: np.flatnonzero(run == r)[np.argmin(ls.energy[run == r])] for r in np.unique(run[~wall])}
    return run, bottoms


@pytest.mark.parametrize("engine", SAMPLERS)
@pytest.mark.parametrize("temperature", [1e-8, 1.0, 1e8])
def test_huge_energies_give_the_walkers_own_values(engine, temperature):
    ls = _huge_landscape()
    with pytest.warns(RuntimeWarning, match="energy_var exceeds the float range"):  # never silently inf
        ds = montecarlo.run(Scene(landscape=ls, walkers=500, seed=1, protocol=Tapping(temperature=temperature,
                                                                                      taps=300),
                                  observables=("energy", "density", "positions")), engine=engine)
    assert ds.positions.min() >= 0 and ds.positions.max() < ls.n_sites
    # The observables are those of the sampled sites, computed as the engines do in units of
    # the energy scale s = 1e300 (so no sum overflows): the same up to the rounding of a sum
    # of 500 terms of size <= 1 (1e-12 relative to s).
    s = ls.energy_scale
    scaled = ls.energy[ds.positions.values] / s
    np.testing.assert_allclose(ds.energy / s, scaled.mean(axis=1), rtol=0, atol=1e-12)
    span = (ls.v_mean - ls.v_min) / s
    np.testing.assert_allclose(ds.density, 1 - (scaled.mean(axis=1) - ls.v_min / s) / span, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ds.density_var, scaled.var(axis=1) / span**2, rtol=1e-9, atol=1e-12)
    assert np.all(ds.density <= 1) and np.all(ds.energy >= ls.v_min)  # nothing below the deepest site
    # The energy variance of walkers spread over ±1e300 is ~1e600: beyond float64, reported as inf,
    # never NaN; where it fits in float64 it is the walkers' variance.
    with np.errstate(over="ignore"):
        var = scaled.var(axis=1) * s * s
    np.testing.assert_array_equal(np.isinf(ds.energy_var), np.isinf(var))
    np.testing.assert_allclose(ds.energy_var.values[np.isfinite(var)], var[np.isfinite(var)], rtol=1e-9)
    assert np.isinf(var).any()  # the check above meets the overflow (walkers both on ±1e300 sites and off them)
    # No walker ever climbs onto a 1e300 site from below at these temperatures, nor crosses
    # one (a barrier of ~1e300 >> T): it stays in the compartment it started in.
    run, _ = _walls_and_minima(ls)
    start, end = ds.positions.values[0], ds.positions.values[-1]
    inside = run[start] >= 0
    assert np.all(ls.energy[end[inside]] < 1e300)
    np.testing.assert_array_equal(run[end[inside]], run[start[inside]])


def test_rg_on_huge_energies():
    """At Gamma = ln(1e15) - 4 = 30.5 every barrier inside a compartment (N(0, 1) energies)
    is crossed and none of its ~1e300 walls: each walker sits at its compartment's deepest
    site; one started on a wall descends into one of the two neighbours first."""
    ls = _huge_landscape()
    ds = montecarlo.run(Scene(landscape=ls, walkers=300, seed=2, samples=[0, 10**15],
                              observables=("positions", "density"), protocol=Tapping(temperature=1.0, taps=10**15)),
                        engine="rg")
    run, bottoms = _walls_and_minima(ls)
    start, end = ds.positions.values
    for x, y in zip(start, end):
        sides = [run[z] for z in (x - 1, x + 1) if 0 <= z < ls.n_sites]  # reflecting: no neighbour past a wall
        expected = {bottoms[run[x]]} if run[x] >= 0 else {bottoms[r] for r in sides if r >= 0}
        assert y in expected, (x, y)
    s = ls.energy_scale
    nu = 1 - (np.mean(ls.energy[end] / s) - ls.v_min / s) / ((ls.v_mean - ls.v_min) / s)
    assert abs(float(ds.density[-1]) - nu) < 1e-12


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
    scene = Scene(landscape=ls, walkers=10_000, seed=1, protocol=Tapping(temperature=1.0, taps=1000), samples=[0, 1000],
                  observables=("density", "positions"))
    gained = {}
    for engine in SAMPLERS:
        ds = montecarlo.run(scene, engine=engine)
        nu = ls.density(ls.energy[ds.positions.values])  # (tap 0, tap 1000) x walker
        np.testing.assert_allclose(ds.density, nu.mean(axis=1), rtol=0, atol=1e-12)
        # A uniform start is the site average: density 0 within 5 standard errors (walkers' variance;
        # measured -0.56 SE).
        assert abs(nu[0].mean()) < 5 * nu[0].std(ddof=1) / np.sqrt(scene.walkers)
        # The walkers compact: each one's density change, averaged, beyond 5 standard errors
        # (measured 3.98e-4 +- 4.2e-6 metropolis, 3.93e-4 +- 4.1e-6 rejection_free: 95 SE).
        d = nu[1] - nu[0]
        gained[engine] = d.mean(), d.std(ddof=1) / np.sqrt(scene.walkers)
        assert gained[engine][0] > 5 * gained[engine][1]
    # Both engines sample the same chain: their mean gains agree within 5 standard errors
    # (measured 0.9; the shared starts only make the difference smaller).
    (a, se_a), (b, se_b) = gained.values()
    assert abs(a - b) < 5 * np.hypot(se_a, se_b)
    # peak resident memory, set by rejection_free: the landscape (8 B/site), its tables
    # (log_stay and the row of move-right and short-wait thresholds, 40 B/site) and the basin
    # weights kept with the landscape (8 B/site): 5.6 GB at 1e8 sites (metropolis needs
    # 8 + 16 B/site); 8 GiB leaves room for the interpreter, numba and the copies made while
    # generating the landscape (measured 6.4 GiB)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # Linux: kB
    assert peak < 8 * 2**30, f"peak resident memory {peak / 2**30:.1f} GiB"
    with pytest.raises(ValueError, match="engine 'exact' on this scene needs about"):
        montecarlo.run(scene.replace(observables=("density",)), engine="exact")


@pytest.mark.parametrize("engine", SAMPLERS + ["exact"])
@pytest.mark.parametrize("boundary", ["reflecting", "periodic"])
def test_subnormal_energies_give_finite_values(engine, boundary):
    # max |V| ~ 1e-310: the energy scale is a subnormal power of two, whose inverse is inf
    # (it made every density NaN); the statistics must still be those of the walkers.
    energy = landscape.sinai(50, seed=4, boundary=boundary).energy
    ls = Landscape(energy=energy / np.abs(energy).max() * 1e-310, boundary=boundary)
    assert 1.0 / ls.energy_scale == np.inf
    observables = ("energy", "density") + (("positions",) if engine != "exact" else ())
    ds = montecarlo.run(Scene(landscape=ls, walkers=400, seed=2, observables=observables,
                              protocol=Tapping(temperature=3e-311, taps=200)), engine=engine)
    assert np.all(np.isfinite(ds.density)) and np.all(np.isfinite(ds.energy))
    assert float(ds.density[0]) == pytest.approx(0.0, abs=0.15)  # a uniform start (400 walkers: SE ~0.03)
    if engine != "exact":
        # the walkers' own energies, in units of the scale (exact: a power of two)
        scaled = ls.energy[ds.positions.values] / ls.energy_scale
        np.testing.assert_allclose(ds.energy / ls.energy_scale, scaled.mean(axis=1), rtol=0, atol=1e-12)
