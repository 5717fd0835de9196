"""Engine "exact" against independent solutions of the same chain: dense matrix powers
(float64, and 50-digit mpmath where float64 powers lose digits), plain stepping, the
Boltzmann distribution, and the zero-temperature descent."""

import json

import mpmath
import numpy as np
import pytest

import landscape
import montecarlo
from montecarlo import Annealing, Scene, Schedule, Tapping

import naive


def _scene(ls, taps, temperature=1.0, steps_per_tap=1, quench=False, **kw):
    kw.setdefault("seed", 5)
    kw.setdefault("walkers", 100)
    return Scene(landscape=ls, protocol=Tapping(temperature=temperature, taps=taps, steps_per_tap=steps_per_tap,
                                                 quench=quench), **kw)


def _start_distribution(start, n, walkers):
    if isinstance(start, str):
        return np.full(n, 1.0 / n)
    if np.ndim(start):
        return np.bincount(start, minlength=n) / walkers
    return np.eye(n)[start]


def _descent_matrix(energy, boundary):
    """R[x, y]: chance that the zero-temperature descent from x ends at y (plain loop)."""
    n = len(energy)
    R = np.zeros((n, n))

    def lower(x):
        return [y % n for y in (x - 1, x + 1)
                if (boundary == "periodic" or 0 <= y < n) and energy[y % n] < energy[x]]

    def rest(x):
        while lower(x):
            x = lower(x)[0]  # below the first step there is only one lower neighbour
        return x

    for x in range(n):
        below = lower(x)
        for y in below or [x]:
            R[x, rest(y)] += 1.0 / max(len(below), 1)
    return R


CASES = [  # n_sites, boundary, temperature, steps_per_tap, start
    (2, "reflecting", 0.4, 1, "uniform"),
    (2, "periodic", 1.0, 2, 0),
    (3, "periodic", 0.7, 1, "uniform"),
    (16, "reflecting", 1.0, 1, "uniform"),
    (33, "reflecting", 2.0, 2, "array"),
    (40, "periodic", 0.3, 1, "uniform"),
    (64, "periodic", 0.5, 3, 10),
    (64, "reflecting", 0.3, 5, 63),
]


@pytest.mark.parametrize("case", CASES, ids=[f"L{c[0]}-{c[1]}-T{c[2]}-spt{c[3]}-{c[4]}" for c in CASES])
def test_matches_matrix_power(case):
    n, boundary, temperature, spt, start = case
    ls = landscape.sinai(n, boundary=boundary, seed=n)
    walkers = 1000
    if start == "array":
        start = np.random.default_rng(1).integers(0, n, walkers)
    scene = _scene(ls, taps=20_000, temperature=temperature, steps_per_tap=spt, start=start, walkers=walkers,
                   samples=[0, 1, 3, 10, 15, 16, 17, 100, 1001, 20_000], observables=["energy", "density", "occupation"])
    ds = montecarlo.run(scene, engine="exact")
    p = naive.exact_distributions(ls.energy, boundary, temperature, _start_distribution(start, n, walkers),
                                  ds.step.values)
    mean = p @ ls.energy
    var = np.einsum("ts,ts->t", p, (ls.energy[None, :] - mean[:, None]) ** 2)
    # float64 matrix powers of a stochastic matrix lose about (steps) x 1e-16 relative:
    # below 1e5 steps the reference is good to 1e-11, so 1e-10 tests the engine.
    scale = np.abs(ls.energy).max()
    np.testing.assert_allclose(ds.energy.values, mean, rtol=1e-10, atol=1e-10 * scale)
    np.testing.assert_allclose(ds.energy_var.values, var, rtol=1e-9, atol=1e-10 * scale**2)
    np.testing.assert_allclose(ds.occupation.values, walkers * p, rtol=1e-10, atol=1e-10 * walkers)
    np.testing.assert_allclose(ds.density.values, ls.density(mean), rtol=1e-10, atol=1e-10)


def _mp_distribution(energy, boundary, temperature, p0, steps):
    """p0 P^steps with 50 digits (repeated squaring)."""
    mpmath.mp.dps = 50
    n = len(energy)
    P = mpmath.zeros(n, n)
    for x in range(n):
        for y in (x - 1, x + 1):
            if boundary == "reflecting" and not 0 <= y < n:
                continue
            dv = mpmath.mpf(energy[y % n]) - mpmath.mpf(energy[x])
            move = mpmath.mpf(1) / 2 * (1 if dv <= 0 else mpmath.exp(-dv / temperature))
            P[x, y % n] += move
            P[x, x] -= move
        P[x, x] += 1
    p = mpmath.matrix([list(p0)]) * P**steps
    return np.array([float(p[0, i]) for i in range(n)])


@pytest.mark.parametrize("boundary", ["reflecting", "periodic"])
def test_slow_mode_to_1e12_steps(boundary):
    # Two wells behind a barrier of 20 at T = 1: the slow mode decays as exp(-~1e-9 t),
    # so it is alive from 1e6 to 1e10 steps, where float64 matrix powers have lost
    # 6 to 10 digits; the 50-digit power is the reference.
    energy = np.array([0.0, 5.0, 10.0, 15.0, 20.0, 15.0, 10.0, 5.0, 1.0, 3.0, 0.5])
    ls = landscape.Landscape(energy=energy, boundary=boundary)
    taps = [10**6, 10**8, 10**9, 10**10, 10**12]
    scene = _scene(ls, taps=10**12, samples=[0] + taps, start=2, observables=["energy", "occupation"], walkers=1)
    ds = montecarlo.run(scene, engine="exact")
    for j, t in enumerate(taps, start=1):
        p = _mp_distribution(energy, boundary, 1.0, np.eye(len(energy))[2], t)
        np.testing.assert_allclose(ds.energy.values[j], p @ energy, rtol=1e-12)
        np.testing.assert_allclose(ds.occupation.values[j], p, rtol=1e-10, atol=1e-14)


@pytest.mark.parametrize("temperature", [0.3, 1.0])
@pytest.mark.parametrize("boundary", ["reflecting", "periodic"])
def test_matches_plain_stepping_far_from_equilibrium(boundary, temperature):
    # 1000 Sinai sites span about 60 in energy: exp(dV / T) reaches 1e87 at T = 0.3, where
    # the symmetrised eigen-decomposition is useless; plain stepping has no cancellation.
    ls = landscape.sinai(1000, boundary=boundary, seed=7)
    steps = [31, 32, 33, 1000, 4097]
    scene = _scene(ls, taps=steps[-1], temperature=temperature, samples=[0] + steps,
                   observables=["energy", "occupation"], walkers=1)
    ds = montecarlo.run(scene, engine="exact")
    P = naive.transition_matrix(ls.energy, boundary, temperature)
    p = np.full(1000, 1e-3)
    done = 0
    for j, s in enumerate(steps, start=1):
        for _ in range(s - done):
            p = p @ P
        done = s
        np.testing.assert_allclose(ds.energy.values[j], p @ ls.energy, rtol=1e-11)
        big = p > 1e-6
        np.testing.assert_allclose(ds.occupation.values[j][big], p[big], rtol=1e-9)
        # the quadrature's sum is good to ~1e-14 of its largest term, e^4.1 ~ 60 x the result
        np.testing.assert_allclose(ds.occupation.values[j], p, rtol=0, atol=1e-12)


def test_ten_thousand_sites_against_vectorised_stepping():
    ls = landscape.sinai(10_000, seed=3)  # spans ~200 in energy: exp(dV / T) ~ 1e170 at T = 0.5
    temperature, steps = 0.5, [33, 2000, 2001]
    ds = montecarlo.run(_scene(ls, taps=steps[-1], temperature=temperature, samples=[0] + steps,
                               observables=["energy", "occupation"], walkers=1), engine="exact")
    v = ls.energy
    left, right = np.zeros(v.size), np.zeros(v.size)
    left[1:] = 0.5 * np.exp(-np.maximum(v[:-1] - v[1:], 0.0) / temperature)
    right[:-1] = 0.5 * np.exp(-np.maximum(v[1:] - v[:-1], 0.0) / temperature)
    p, done = np.full(v.size, 1e-4), 0
    for j, s in enumerate(steps, start=1):
        for _ in range(s - done):
            q = p * ((0.5 - left) + (0.5 - right))
            q[1:] += p[:-1] * right[:-1]
            q[:-1] += p[1:] * left[1:]
            p = q
        done = s
        np.testing.assert_allclose(ds.energy.values[j], p @ v, rtol=1e-11)
        np.testing.assert_allclose(ds.occupation.values[j], p, rtol=0, atol=1e-12)


@pytest.mark.parametrize("boundary", ["reflecting", "periodic"])
def test_quenched_taps_match_matrix_power(boundary):
    ls = landscape.sinai(30, boundary=boundary, seed=3)
    spt, temperature = 3, 0.8
    scene = _scene(ls, taps=500, temperature=temperature, steps_per_tap=spt, quench=True, samples=[0, 1, 2, 50, 500])
    ds = montecarlo.run(scene, engine="exact")
    tap = np.linalg.matrix_power(naive.transition_matrix(ls.energy, boundary, temperature), spt) @ \
        _descent_matrix(ls.energy, boundary)
    p0 = np.full(30, 1 / 30)
    expected = [p0 @ np.linalg.matrix_power(tap, t) @ ls.energy for t in ds.tap.values]
    np.testing.assert_allclose(ds.energy.values, expected, rtol=1e-12)


def test_stages_chain_their_distributions():
    ls = landscape.sinai(20, seed=4)
    protocol = Annealing(temperatures=[0.5, 0.7, 1.5], taps_per_temperature=40, cycles=2, steps_per_tap=2)
    scene = Scene(landscape=ls, walkers=10, protocol=protocol, seed=1, start=19)
    ds = montecarlo.run(scene, engine="exact")
    p = np.eye(20)[19]
    expected = [p @ ls.energy] if 0 in scene.sample_taps else []
    for stage in protocol.stages():
        P = naive.transition_matrix(ls.energy, "reflecting", stage.temperature)
        p = p @ np.linalg.matrix_power(P, stage.taps * stage.steps_per_tap)
        expected.append(p @ ls.energy)
    np.testing.assert_allclose(ds.energy.values, expected[-len(ds.tap):], rtol=1e-11)


def test_schedule_with_samples_inside_stages():
    ls = landscape.sinai(25, boundary="periodic", seed=8)
    protocol = Schedule(stages=[(1.0, 100), (0.4, 300)])
    scene = Scene(landscape=ls, walkers=10, protocol=protocol, seed=1, samples=[0, 50, 100, 101, 150, 400])
    ds = montecarlo.run(scene, engine="exact")
    P1, P2 = (naive.transition_matrix(ls.energy, "periodic", t) for t in (1.0, 0.4))
    p0 = np.full(25, 1 / 25)
    mp = np.linalg.matrix_power
    expected = [p0, p0 @ mp(P1, 50), p0 @ mp(P1, 100)] + [p0 @ mp(P1, 100) @ mp(P2, t - 100) for t in (101, 150, 400)]
    np.testing.assert_allclose(ds.energy.values, [p @ ls.energy for p in expected], rtol=1e-11)


@pytest.mark.parametrize("temperature", [1e-8, 1e8])
@pytest.mark.parametrize("boundary", ["reflecting", "periodic"])
def test_extreme_temperatures_and_1e12_steps(boundary, temperature):
    ls = landscape.sinai(101, boundary=boundary, seed=2)
    scene = _scene(ls, taps=10**12, temperature=temperature, samples=[0, 10, 10**4, 10**12],
                   observables=["energy", "occupation"], walkers=1)
    ds = montecarlo.run(scene, engine="exact")
    occ = ds.occupation.values
    assert np.all(np.isfinite(occ)) and np.all(occ >= 0)
    np.testing.assert_allclose(occ.sum(axis=1), 1.0, rtol=1e-12)
    p0 = np.full(101, 1 / 101)
    if temperature < 1:  # frozen but for downhill moves: after 1e12 steps, the descent's end sites
        expected = p0 @ _descent_matrix(ls.energy, boundary)
    else:  # every move accepted but for e^-(1e-8): the uniform distribution is (all but) stationary
        expected = p0
    np.testing.assert_allclose(occ[-1], expected, atol=1e-12)


def test_huge_energies_stay_finite():
    rng = np.random.default_rng(0)
    energy = rng.choice([-1e300, 1e300, 3e299, 0.0], size=50)
    ls = landscape.Landscape(energy=energy)
    for temperature in (1e-8, 1.0, 1e300):
        left, right = np.empty(50), np.empty(50)
        montecarlo._exact_kernels.move_probabilities(energy, temperature, False, left, right)
        assert np.all((left >= 0) & (left <= 0.5) & (right >= 0) & (right <= 0.5))  # acceptance in [0, 1]
        scene = _scene(ls, taps=10**9, temperature=temperature, samples=[0, 5, 100, 10**9],
                       observables=["energy", "density", "occupation"], walkers=1)
        with pytest.warns(RuntimeWarning, match="energy_var exceeds the float range"):  # the spread is ~1e300
            ds = montecarlo.run(scene, engine="exact")
        for name in ("energy", "density", "density_var", "occupation"):
            assert np.all(np.isfinite(ds[name].values)), (temperature, name)
        assert np.all((ds.density.values > -1e-9) & (ds.density.values < 1 + 1e-9))
        np.testing.assert_allclose(ds.occupation.sum("site").values, 1.0, rtol=1e-12)


@pytest.mark.parametrize("periodic", [False, True])
def test_a_non_finite_contour_sum_raises(periodic):
    # the solvers' divisions do not raise on a zero pivot (kernels._cdiv): a non-finite
    # input must still end in an error, not in a silent NaN
    n = 20
    left, right = np.full(n, 0.25), np.full(n, 0.25)
    p = np.full(n, 1.0 / n)
    steps = 10**6
    assert np.isfinite(montecarlo.exact._steps(p, left, right, periodic, steps)).all()
    p[3] = np.nan
    with pytest.raises(FloatingPointError, match="contour sum for 1000000 steps is not finite"):
        montecarlo.exact._steps(p, left, right, periodic, steps)


def test_refuses_what_it_cannot_compute():
    ls = landscape.sinai(100, seed=1)
    with pytest.raises(ValueError, match="ensemble means only.*'positions'"):
        montecarlo.run(_scene(ls, taps=10, observables=["energy", "positions"]), engine="exact")
    # 1e11 quenched taps on 100 sites are cheap by the rest chain; 1e9 taps of 64 steps on
    # 1e5 sites are not, either way (dense squarings of ~25000 rest sites)
    montecarlo.plan(_scene(ls, taps=10**11, quench=True), engine="exact")
    with pytest.raises(ValueError, match="tap by tap about .* s; by the rest chain about .* GB.*rejection_free"):
        montecarlo.run(_scene(landscape.sinai(10**5, seed=1), taps=10**9, steps_per_tap=64, quench=True),
                       engine="exact")


def test_auto_picks_and_explains():
    ls = landscape.sinai(1000, seed=1)
    ds = montecarlo.run(_scene(ls, taps=100), engine="auto")
    assert ds.attrs["engine"] == "exact" and "ensemble means" in ds.attrs["engine_reason"]
    cold = montecarlo.run(_scene(ls, taps=100, temperature=0.05, observables=["msd"]), engine="auto")
    assert cold.attrs["engine"] == "rejection_free" and "'msd'" in cold.attrs["engine_reason"]
    hot = montecarlo.run(_scene(ls, taps=100, temperature=50.0, observables=["positions"]), engine="auto")
    assert hot.attrs["engine"] == "metropolis" and "acceptance at rest" in hot.attrs["engine_reason"]
    # the choice is the engine's own result, not an approximation of it
    direct = montecarlo.run(_scene(ls, taps=100, temperature=0.05, observables=["msd"]), engine="rejection_free")
    np.testing.assert_array_equal(cold.msd.values, direct.msd.values)


def test_auto_in_a_scan_records_each_points_choice():
    ls = landscape.sinai(1000, seed=1)
    ds = montecarlo.scan(_scene(ls, taps=100, observables=["msd"]), engine="auto", temperature=[0.05, 50.0],
                         workers=1, progress=False)
    assert ds.attrs["engine"] == "mixed"
    assert json.loads(ds.attrs["engine_by_point"]) == ["rejection_free", "metropolis"]
    assert len(json.loads(ds.attrs["engine_reason_by_point"])) == 2


def test_resting_acceptance_matches_plain_average():
    ls = landscape.sinai(200, boundary="periodic", seed=3)
    protocol = Schedule(stages=[(0.5, 10), (2.0, 30)], steps_per_tap=2)
    scene = Scene(landscape=ls, walkers=10, protocol=protocol, seed=1)
    at_rest = np.full(200, 1 / 200) @ _descent_matrix(ls.energy, "periodic")
    per_stage = [at_rest @ (1 - np.diag(naive.transition_matrix(ls.energy, "periodic", t))) for t in (0.5, 2.0)]
    expected = (10 * per_stage[0] + 30 * per_stage[1]) / 40
    assert montecarlo.engines.resting_acceptance(scene, ls) == pytest.approx(expected, rel=1e-12)


def test_acceptance_at_rest_computed_once_per_landscape_and_temperature():
    import gc

    from montecarlo import descent
    ls = landscape.sinai(300, seed=5)
    scene = Scene(landscape=ls, walkers=10, protocol=Tapping(temperature=0.5, taps=10), seed=1)
    first = descent.resting_acceptance(scene, ls)
    assert list(descent._AT_REST[ls]) == [0.5]
    descent._AT_REST[ls][0.5] = 7.0  # a second run reads the stored value, not a new one
    assert descent.resting_acceptance(scene, ls) == 7.0
    hotter = Scene(landscape=ls, walkers=10, protocol=Tapping(temperature=2.0, taps=10), seed=1)
    assert first < descent.resting_acceptance(hotter, ls) < 1  # another temperature: its own value
    before = len(descent._AT_REST)
    del ls, scene, hotter
    gc.collect()
    assert len(descent._AT_REST) == before - 1


def test_basin_weights_computed_once_per_landscape_and_released_with_it():
    import gc

    from montecarlo import descent
    ls = landscape.sinai(300, seed=5)
    first = descent.basin_weights(ls)
    assert descent.basin_weights(ls) is first and not first.flags.writeable
    at_rest = np.full(300, 1 / 300) @ _descent_matrix(ls.energy, "reflecting")  # the plain descent
    np.testing.assert_allclose(first, at_rest, rtol=0, atol=1e-15)
    # a new landscape with the same energies is computed afresh; a dropped one leaves the cache
    twin = landscape.Landscape(energy=ls.energy, boundary="reflecting")
    assert descent.basin_weights(twin) is not first
    before = len(descent._BASINS)
    del ls, twin, first
    gc.collect()
    assert len(descent._BASINS) == before - 2


def test_dense_samples_stepped_from_the_previous_one_agree_with_the_contour():
    # Samples 10 steps apart are stepped directly from the previous sample; each one alone
    # (samples [0, k]) comes from the contour at the stage's start. Both are exact: they
    # agree to rounding (1e-12 relative, far above 1e-16 per step over 400 steps).
    ls = landscape.sinai(500, seed=4)
    base = Scene(landscape=ls, walkers=100, seed=1, protocol=Tapping(temperature=0.7, taps=40, steps_per_tap=10),
                 samples=list(range(41)))
    dense = montecarlo.run(base, engine="exact")
    for k in (5, 17, 40):
        alone = montecarlo.run(base.replace(samples=[0, k]), engine="exact")
        np.testing.assert_allclose(dense.energy.sel(tap=k), alone.energy.sel(tap=k), rtol=1e-12)
        np.testing.assert_allclose(dense.density_var.sel(tap=k), alone.density_var.sel(tap=k), rtol=1e-10)
