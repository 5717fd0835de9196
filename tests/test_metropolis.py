"""The sampling engines (metropolis, rejection_free) against plain twins, the exact
chain and equilibrium."""

import numba
import numpy as np
import pytest
import scipy.stats
import xarray as xr

import landscape
import montecarlo
from landscape import Landscape
from _mesocompaction.seeding import child_key
from montecarlo import Scene, Tapping

import naive


def _scene(ls, walkers=200, taps=50, temperature=1.0, steps_per_tap=1, **kw):
    kw.setdefault("seed", 1234)
    return Scene(landscape=ls, walkers=walkers,
                 protocol=Tapping(temperature=temperature, taps=taps, steps_per_tap=steps_per_tap), **kw)


def test_xoshiro_reference_vector():
    # Published xoshiro256** output for the state (1, 2, 3, 4): rotl(2 * 5, 7) * 9 = 11520, then 0.
    s = [1, 2, 3, 4]
    assert [naive.xoshiro_next(s) for _ in range(2)] == [11520, 0]


ENGINES = ["metropolis", "rejection_free"]
TWINS = {"metropolis": naive.metropolis_trajectories, "rejection_free": naive.rejection_free_trajectories}


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("boundary", ["reflecting", "periodic"])
@pytest.mark.parametrize("start, quench", [("uniform", False), (3, False), ("array", False), ("uniform", True)])
def test_kernel_matches_plain_twin(engine, boundary, start, quench):
    ls = landscape.sinai(40, step=1.0, boundary=boundary, seed=7)
    walkers = 300  # more than one accumulation block
    if start == "array":
        start = np.random.default_rng(0).integers(0, 40, walkers)
    scene = Scene(landscape=ls, walkers=walkers, start=start, samples=range(61), seed=1234,
                  protocol=Tapping(temperature=0.8, taps=60, steps_per_tap=3, quench=quench),
                  observables=("energy", "positions", "msd", "mad"))
    ds = montecarlo.run(scene, engine=engine)
    twin = TWINS[engine](ls.energy, boundary, 0.8, 3, 60, child_key(scene.seed), walkers, start, quench)
    np.testing.assert_array_equal(ds.positions.values, twin % 40)
    # The accumulated statistics are those of the recorded (unwrapped) positions.
    e = ls.energy[twin % 40]
    np.testing.assert_allclose(ds.energy.values, e.mean(axis=1), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ds.energy_var.values, e.var(axis=1), rtol=1e-10, atol=1e-12)
    displacement = twin - twin[0]
    np.testing.assert_allclose(ds.msd.values, (displacement**2).mean(axis=1), rtol=1e-12)
    np.testing.assert_allclose(ds.mad.values, np.abs(displacement).mean(axis=1), rtol=1e-12)


EXACT_CASES = [
    # (n_sites, boundary, increments, temperature, steps_per_tap, start)
    (16, "reflecting", "gaussian", 1.0, 1, "uniform"),
    (64, "periodic", "gaussian", 0.5, 3, 10),
    (33, "reflecting", "gaussian", 2.0, 2, "array"),
    (40, "periodic", "binary", 0.7, 1, "uniform"),
    (64, "reflecting", "binary", 0.3, 5, 63),
    (2, "periodic", "gaussian", 1.0, 1, 0),
    (2, "reflecting", "gaussian", 0.4, 2, "uniform"),
]


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("case", EXACT_CASES, ids=[f"L{c[0]}-{c[1]}-{c[2]}-T{c[3]}-spt{c[4]}" for c in EXACT_CASES])
def test_mean_energy_matches_exact_chain(case, engine):
    n, boundary, increments, temperature, spt, start = case
    ls = landscape.sinai(n, step=1.0, boundary=boundary, increments=increments, seed=n)
    walkers = 20_000  # enough power to see a 10 % error in T at 300 taps
    if start == "array":
        start = np.random.default_rng(1).integers(0, n, walkers)
        p0 = np.bincount(start, minlength=n) / walkers  # the realised start distribution
    elif start == "uniform":
        p0 = np.full(n, 1.0 / n)
    else:
        p0 = np.eye(n)[start]
    scene = _scene(ls, walkers=walkers, taps=300, temperature=temperature, steps_per_tap=spt,
                   start=start, samples=15)
    ds = montecarlo.run(scene, engine=engine)
    p = naive.exact_distributions(ls.energy, boundary, temperature, p0, ds.step.values)
    mean = p @ ls.energy
    sd = np.sqrt(np.maximum(p @ ls.energy**2 - mean**2, 0.0))
    # CLT for the mean of independent walkers: standard error sd / sqrt(walkers). A
    # realised array start has no sampling noise in its own distribution; a uniform
    # start is a multinomial draw, covered by the same error. 5 SE: two-sided
    # p = 5.7e-7 per sample, about 1e-4 over the whole suite.
    tolerance = 5 * sd / np.sqrt(walkers) + 1e-9 * np.abs(ls.energy).max()
    assert np.all(np.abs(ds.energy.values - mean) <= tolerance), (ds.energy.values - mean) / (sd / np.sqrt(walkers) + 1e-300)
    np.testing.assert_allclose(ds.density.values, ls.density(ds.energy.values))


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("boundary", ["reflecting", "periodic"])
def test_equilibrium_is_boltzmann(boundary, engine):
    n, temperature, taps = 20, 1.0, 20_000
    ls = landscape.sinai(n, step=0.3, boundary=boundary, seed=21)
    pi = naive.boltzmann(ls.energy, temperature)
    walkers = 20_000
    # Precondition checked, not assumed: after `taps` steps the exact chain from the
    # uniform start is within 1e-6 (total variation) of Boltzmann, and every
    # expected count is large enough for the chi-square approximation.
    p_t = naive.exact_distributions(ls.energy, boundary, temperature, np.full(n, 1.0 / n), [taps])[0]
    assert 0.5 * np.abs(p_t - pi).sum() < 1e-6
    assert (walkers * pi).min() > 5
    scene = _scene(ls, walkers=walkers, taps=taps, temperature=temperature, samples=[taps],
                   observables=("positions",), seed=99)
    sites = montecarlo.run(scene, engine=engine).positions.values[-1]
    counts = np.bincount(sites, minlength=n)
    _, pvalue = scipy.stats.chisquare(counts, walkers * pi)
    assert pvalue > 1e-3


def _small_run(seed=5, engine="metropolis", **kw):
    ls = landscape.sinai(500, seed=1)
    scene = _scene(ls, walkers=1000, taps=2000, seed=seed, observables=("density", "energy", "positions"), **kw)
    return montecarlo.run(scene, engine=engine)


@pytest.mark.parametrize("engine", ENGINES)
def test_same_result_with_one_and_two_threads(engine):
    assert numba.config.NUMBA_NUM_THREADS >= 2
    try:
        numba.set_num_threads(1)
        one = _small_run(engine=engine)
        numba.set_num_threads(2)
        two = _small_run(engine=engine)
    finally:
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    xr.testing.assert_identical(one, two)


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("steps_per_tap, quench", [(1, False), (7, False), (7, True)])
def test_same_result_however_chunked(monkeypatch, engine, steps_per_tap, quench):
    def small(**kw):
        scene = _scene(landscape.sinai(500, seed=1), walkers=1000, taps=300, seed=5, steps_per_tap=steps_per_tap,
                       observables=("density", "energy", "positions"), **kw)
        if quench:
            scene = scene.replace(protocol=scene.protocol.replace(quench=True))
        return montecarlo.run(scene, engine=engine)

    whole = small()
    # three steps of the 1000 walkers per kernel call: a tap of 7 steps runs in pieces
    monkeypatch.setattr(montecarlo._sampling, "CHUNK_WALKER_STEPS", 3000)
    xr.testing.assert_identical(whole, small())


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("quench", [False, True])
def test_same_result_however_the_walkers_are_grouped(monkeypatch, engine, quench):
    # 1000 walkers in 4 blocks (the last of 232): one group of every block, then groups
    # of one block each, on one thread and on two, with calls of a few steps
    scene = _scene(landscape.sinai(500, seed=1), walkers=1000, taps=300, seed=5, steps_per_tap=3,
                   observables=("density", "energy", "positions"))
    scene = scene.replace(protocol=scene.protocol.replace(quench=quench))
    whole = montecarlo.run(scene, engine=engine)
    monkeypatch.setattr(montecarlo._sampling, "CHUNK_WALKER_STEPS", 5000)
    monkeypatch.setattr(montecarlo._sampling, "CALL_BLOCKS_PER_THREAD", 1)
    try:
        for threads in (1, 2):
            numba.set_num_threads(threads)
            xr.testing.assert_identical(whole, montecarlo.run(scene, engine=engine))
    finally:
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)


@pytest.mark.filterwarnings("ignore:engine .* will take about")  # it would: ages
@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("quench", [False, True])
def test_a_tap_of_1e15_steps_answers_an_interrupt_within_a_second(monkeypatch, engine, quench):
    # kernel calls are bounded in time whatever the stage (2e7 draws each): the
    # interrupt raised at the third call arrives after about 0.2 s of work
    import time

    scene = _scene(landscape.sinai(500, seed=1), walkers=1000, taps=3, steps_per_tap=10**15)
    scene = scene.replace(protocol=scene.protocol.replace(quench=quench))
    sampler = montecarlo.engines.ENGINES[engine]
    calls, advance = [], sampler.advance

    def interrupt_at_the_third_call(*args):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        advance(*args)

    monkeypatch.setattr(sampler, "advance", interrupt_at_the_third_call)
    montecarlo.run(scene.replace(protocol=scene.protocol.replace(taps=1, steps_per_tap=10)), engine=engine)
    calls.clear()
    start = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        montecarlo.run(scene, engine=engine, progress=False)
    assert time.perf_counter() - start < 1.0


@pytest.mark.parametrize("engine", ENGINES)
def test_different_seeds_differ(engine):
    a, b = _small_run(seed=5, engine=engine), _small_run(seed=6, engine=engine)
    assert not np.array_equal(a.positions.values, b.positions.values)
    assert not np.array_equal(a.energy.values, b.energy.values)


def test_adding_walkers_leaves_the_others_unchanged():
    ls = landscape.sinai(300, seed=4)
    few = montecarlo.run(_scene(ls, walkers=100, taps=300, observables=("positions",)))
    many = montecarlo.run(_scene(ls, walkers=700, taps=300, observables=("positions",)))
    np.testing.assert_array_equal(few.positions.values, many.positions.values[:, :100])


@pytest.mark.parametrize("engine", ENGINES + ["rg"])
def test_reflecting_walls_are_never_crossed(engine):
    # Downhill towards both walls: every proposal past an end must be rejected. Positions
    # between walls are never wrapped, so a walker that leaked past a wall would show as
    # a position outside 0..4 (run refuses those) or a displacement beyond the 4 sites.
    # (Checked: letting the neighbour rule wrap at walls makes this test fail.)
    ls = Landscape(energy=[0.0, 5.0, 10.0, 5.0, 0.5], boundary="reflecting")
    ds = montecarlo.run(_scene(ls, walkers=500, taps=200, temperature=3.0, samples=range(201),
                               observables=("positions", "mad")), engine=engine)
    assert ds.positions.min() >= 0 and ds.positions.max() <= 4
    assert float(ds.mad.max()) <= 4.0


@pytest.mark.parametrize("boundary", ["reflecting", "periodic"])
@pytest.mark.parametrize("temperature, steps", [(1.0, 7), (0.4, 50), (3.0, 400)])
def test_rejection_free_and_metropolis_positions_agree(boundary, temperature, steps):
    """Two-sample KS on final positions after a fixed step count (independent seeds)."""
    ls = landscape.sinai(200, step=1.0, boundary=boundary, seed=13)
    runs = [montecarlo.run(_scene(ls, walkers=20_000, taps=steps, temperature=temperature, start=100,
                                  samples=[steps], observables=("positions",), seed=seed), engine=engine)
            for seed, engine in ((1, "metropolis"), (2, "rejection_free"))]
    a, b = (r.positions.values[-1] for r in runs)
    # Discrete positions make KS conservative; a true difference of the laws of
    # 1 % in any CDF value would give p ~ 1e-3 at this sample size.
    assert scipy.stats.ks_2samp(a, b).pvalue > 1e-3


@pytest.mark.parametrize("engine", ENGINES)
def test_two_time_and_occupation_against_twin(engine):
    ls = landscape.sinai(30, step=0.7, boundary="periodic", seed=3)
    walkers, taps = 260, 40
    scene = Scene(landscape=ls, walkers=walkers, samples=[0, 3, 10, 25, 40], seed=8,
                  protocol=Tapping(temperature=1.5, taps=taps, steps_per_tap=2),
                  observables=("two_time", "occupation"))
    ds = montecarlo.run(scene, engine=engine)
    u = TWINS[engine](ls.energy, "periodic", 1.5, 2, taps, child_key(scene.seed), walkers, "uniform")
    u = u[[0, 3, 10, 25, 40]]
    for j in range(5):
        np.testing.assert_allclose(ds.two_time_msd.values[j], ((u - u[j]) ** 2).mean(axis=1), rtol=1e-12)
        np.testing.assert_allclose(ds.two_time_overlap.values[j], (u % 30 == u[j] % 30).mean(axis=1))
    np.testing.assert_array_equal(ds.occupation.values, [np.bincount(row % 30, minlength=30) for row in u])
    assert ds.two_time_msd.dims == ("tap_w", "tap") and ds.occupation.dims == ("tap", "site")
    np.testing.assert_array_equal(np.diag(ds.two_time_overlap.values), 1.0)
