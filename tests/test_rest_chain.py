"""The exact engine's rest chain (quenched taps as a Markov matrix over the rest sites,
propagated by binary powers) against tap-by-tap propagation, the samplers, its own error
bound, and its estimates."""


import numpy as np
import pytest

import landscape
import montecarlo
from montecarlo import Annealing, Jump, Scene, Tapping, exact
from montecarlo.engines import ENGINES, choose_engine, estimate_seconds
from montecarlo.exact import Propagator
from traced import traced_peak


def _start(start, n, walkers):
    if start == "uniform":
        return np.full(n, 1.0 / n)
    if start == "array":
        return np.bincount(np.random.default_rng(1).integers(0, n, walkers), minlength=n) / walkers
    return np.eye(n)[start]


def _tap_by_tap(ls, stages, p, sample_taps):
    """Site distributions at ``sample_taps`` by ``Propagator.quenched_taps``, stage after
    stage (no further than the last sample)."""
    out, tap = {0: p}, 0
    for stage in stages:
        chain, end = Propagator(ls, stage.temperature), tap + stage.taps
        for t in [t for t in sample_taps if tap < t <= end] + ([end] if max(sample_taps) > end else []):
            p = chain.quenched_taps(p, t - tap, stage.steps_per_tap)
            tap = t
            out[t] = p
    return np.array([out[t] for t in sample_taps])


def _check_against_tap_by_tap(ds, ls, stages, p0):
    assert "exact_rest_chain_bound" in ds.attrs, "the rest chain was not used"
    p = _tap_by_tap(ls, stages, p0, list(ds.tap.values))
    occupation = ds.occupation.values / ds.occupation.values.sum(axis=1, keepdims=True)
    np.testing.assert_allclose(occupation, p, rtol=0, atol=1e-10)
    np.testing.assert_allclose(ds.energy.values, p @ ls.energy / p.sum(axis=1), rtol=0, atol=1e-10)
    assert ds.attrs["exact_rest_chain_bound"] < 1e-10


CASES = [(boundary, temperature, spt, start)
         for boundary in ("reflecting", "periodic")
         for temperature in (0.3, 1.0, 3.0)
         for spt in (1, 2, 33, exact.ROW_DIRECT_STEPS + 76)  # the last: rows by the contour
         for start in ("uniform", 7, "array")]


@pytest.mark.parametrize("boundary, temperature, spt, start", CASES,
                         ids=[f"{b}-T{t}-spt{s}-{st}" for b, t, s, st in CASES])
def test_matches_tap_by_tap(boundary, temperature, spt, start):
    # 48 sites (a ring shorter than a 33-step window is stepped whole: 2 x 33 + 1 > 48);
    # 4000 taps (600 of 1100 steps) put the rest chain ahead of tap by tap in the engine's
    # own estimate, and samples at 1, 2, 3 and odd taps use every bit of the binary powers.
    n, walkers = 48, 500
    taps = 4000 if spt < 100 else 600
    ls = landscape.sinai(n, boundary=boundary, seed=11)
    scene = Scene(landscape=ls, walkers=walkers, seed=1,
                  start=np.random.default_rng(1).integers(0, n, walkers) if start == "array" else start,
                  protocol=Tapping(temperature=temperature, taps=taps, steps_per_tap=spt, quench=True),
                  samples=[0, 1, 2, 3, 17, 100, 511, 512, taps - 1, taps], observables=("energy", "occupation"))
    ds = montecarlo.run(scene, engine="exact")
    _check_against_tap_by_tap(ds, ls, scene.protocol.stages(), _start(start, n, walkers))


@pytest.mark.parametrize("boundary", ["reflecting", "periodic"])
def test_flat_steps_and_tiny_landscapes_match_tap_by_tap(boundary):
    # integer energies: runs of equal sites, every one of them a rest site (equal is not lower)
    rng = np.random.default_rng(0)
    for n in (2, 3, 5, 12, 29):
        ls = landscape.Landscape(energy=rng.integers(0, 4, n).astype(float), boundary=boundary)
        for spt in (1, 3, 40):
            scene = Scene(landscape=ls, walkers=10, seed=1, samples=[0, 1, 2, 7, 3000],
                          protocol=Tapping(temperature=0.7, taps=3000, steps_per_tap=spt, quench=True),
                          observables=("energy", "occupation"))
            ds = montecarlo.run(scene, engine="exact")
            _check_against_tap_by_tap(ds, ls, scene.protocol.stages(), np.full(n, 1.0 / n))


@pytest.mark.parametrize("boundary", ["reflecting", "periodic"])
def test_stages_each_with_its_own_matrix(boundary):
    ls = landscape.sinai(60, boundary=boundary, seed=4)
    for protocol in (Annealing(temperatures=[0.4, 1.0, 2.5], taps_per_temperature=3000, cycles=2,
                               steps_per_tap=2, quench=True),
                     Jump(temperature_before=2.0, temperature_after=0.5, taps_before=5000, taps_after=3000,
                          steps_per_tap=40, quench=True)):
        scene = Scene(landscape=ls, walkers=10, seed=1, start=59, protocol=protocol,
                      samples=sorted({0, 1, 2, 2999, 3000, 3001, 5000, 5001, 7777, protocol.total_taps}),
                      observables=("energy", "occupation"))
        ds = montecarlo.run(scene, engine="exact")
        _check_against_tap_by_tap(ds, ls, scene.protocol.stages(), np.eye(60)[59])


@pytest.mark.parametrize("engine", ["metropolis", "rejection_free"])
def test_samplers_agree_within_their_standard_errors(engine):
    # The walkers are independent, so a sampled mean energy is normal about the exact one
    # with standard error sqrt(energy_var / walkers); 5 of them leave a chance of about
    # 6e-7 per sample of a false failure (the seeds are fixed, so the test is repeatable).
    ls = landscape.sinai(300, seed=2)
    scene = Scene(landscape=ls, walkers=4000, seed=8, samples=[0, 1, 10, 100, 1000, 3000],
                  protocol=Tapping(temperature=1.0, taps=3000, steps_per_tap=3, quench=True))
    expected = montecarlo.run(scene, engine="exact")
    assert "exact_rest_chain_bound" in expected.attrs
    sampled = montecarlo.run(scene, engine=engine)
    se = np.sqrt(sampled.energy_var.values / scene.walkers)
    assert np.all(np.abs(sampled.energy.values - expected.energy.values) <= 5 * se + 1e-12)
    # and the chain moves: the last sample is well away from the first
    assert expected.energy.values[-1] < expected.energy.values[1] - 20 * se[-1]


def test_dropped_mass_is_within_the_bound(monkeypatch):
    # 1e6 taps of 8 steps at T = 2 spread rows far enough that entries are dropped; the
    # same run with nothing dropped is the reference for the bound (an l1 bound on the
    # site distribution, so the energy error is at most bound x the energy range).
    ls = landscape.sinai(400, seed=5)
    scene = Scene(landscape=ls, walkers=1, seed=1, samples=12, observables=("energy", "occupation"),
                  protocol=Tapping(temperature=2.0, taps=10**6, steps_per_tap=8, quench=True))
    ds = montecarlo.run(scene, engine="exact")
    bound = ds.attrs["exact_rest_chain_bound"]
    assert 0 < bound < 1e-12
    monkeypatch.setattr(exact, "REST_CHAIN_DROP", 0.0)
    full = montecarlo.run(scene, engine="exact")
    assert full.attrs["exact_rest_chain_bound"] == 0.0
    assert np.abs(ds.occupation.values - full.occupation.values).sum(axis=1).max() <= bound + 1e-13
    spread = np.ptp(ls.energy)
    np.testing.assert_allclose(ds.energy.values, full.energy.values, rtol=0, atol=bound * spread + 1e-12)


def test_rest_chain_rows_are_the_tap_of_a_resting_walker():
    # row a of M is one quenched tap from rest site a: the tap-by-tap kernel from e_a
    for boundary, spt in (("reflecting", 1), ("periodic", 5), ("reflecting", 40), ("periodic", 40),
                          ("reflecting", exact.ROW_DIRECT_STEPS), ("periodic", exact.ROW_DIRECT_STEPS)):
        ls = landscape.sinai(70, boundary=boundary, seed=9)
        chain = Propagator(ls, 0.8)
        rest = exact.RestChain(chain, spt)
        expected = np.array([chain.quenched_taps(np.eye(70)[x], 1, spt)[rest.rest] for x in rest.rest])
        np.testing.assert_allclose(rest.matrix.toarray(), expected, rtol=0, atol=1e-13)
        np.testing.assert_allclose(expected.sum(axis=1), 1.0, rtol=1e-13)


def test_a_billion_taps_on_ten_thousand_sites_is_cheap_and_auto_runs_it():
    # the case: quenched tapping to 1e9 taps on 1e4 Sinai sites at T = 1 (50
    # log-spaced samples); tap by tap it is about 1e13 walker-steps for the samplers
    scene = Scene(landscape=landscape.sinai(10_000, seed=1), walkers=10_000, seed=1,
                  protocol=Tapping(temperature=1.0, taps=10**9, quench=True))
    assert estimate_seconds(scene, "exact") < 10
    assert choose_engine(scene)[0] == "exact"
    ds = montecarlo.run(scene, engine="exact", progress=False)
    assert ds.attrs["exact_rest_chain_bound"] < 1e-9
    early = ds.tap.values[ds.tap.values <= 3000]  # tap by tap is cheap that far
    p = _tap_by_tap(scene.landscape, scene.protocol.stages()[:1], np.full(10_000, 1e-4), list(early))
    np.testing.assert_allclose(ds.energy.values[:early.size], p @ scene.landscape.energy / p.sum(axis=1),
                               rtol=0, atol=1e-10)


def test_memory_estimate_bounds_the_traced_peak():
    scene = Scene(landscape=landscape.sinai(20_000, seed=3), walkers=1, seed=1, observables=("density",),
                  protocol=Tapping(temperature=1.0, taps=10**7, steps_per_tap=3, quench=True))
    peak, ds = traced_peak(scene, "exact", scene.replace(protocol=scene.protocol.replace(taps=10**4)))
    assert "exact_rest_chain_bound" in ds.attrs
    estimate = ENGINES["exact"].memory(scene)
    # an upper bound (the rows' band is a bound too): measured 1.4 x the peak
    assert peak <= estimate < 3 * peak, f"estimate {estimate / 1e6:.1f} MB, traced peak {peak / 1e6:.1f} MB"
