"""What ``montecarlo.run`` checks before any work: each engine's refusals, its memory
estimate against the traced peak, and its time estimate."""

import warnings

import pytest

import landscape
import montecarlo
from montecarlo import Scene, Tapping
from montecarlo.engines import ENGINES, WARN_SECONDS, estimate_seconds
from traced import traced_peak

CASES = [  # (n_sites, walkers, observables): one case where each part of the estimates dominates
    (1_000_000, 10_000, ("density",)),
    (20_000, 400_000, ("density", "positions", "msd")),
    (5_000, 100_000, ("energy", "two_time", "occupation")),
]


@pytest.mark.parametrize("boundary", ["reflecting", "periodic"])
@pytest.mark.parametrize("n_sites, walkers, observables", CASES)
@pytest.mark.parametrize("engine", list(ENGINES))
def test_memory_estimate_within_35_percent_of_the_traced_peak(engine, n_sites, walkers, observables, boundary):
    # tracemalloc sees numpy's arrays and numba's (its runtime allocates through Python's
    # raw allocator); the estimates count allocations one by one, so they should sit
    # within a few per cent of the peak, and the issue asks for 35 %.
    observables = tuple(o for o in observables if o in ENGINES[engine].observables)
    ls = landscape.sinai(n_sites, seed=2, boundary=boundary)
    taps = 10**6 if engine == "rg" else 20
    scene = Scene(landscape=ls, walkers=walkers, protocol=Tapping(temperature=1.0, taps=taps),
                  observables=observables, samples=12, seed=1)
    small = scene.replace(landscape=landscape.sinai(50, seed=2, boundary=boundary), walkers=10)
    peak, _ = traced_peak(scene, engine, small)
    estimate = ENGINES[engine].memory(scene)
    assert abs(estimate / peak - 1) < 0.35, f"estimate {estimate / 1e6:.1f} MB, traced peak {peak / 1e6:.1f} MB"


def test_rejection_free_estimate_counts_its_basins():
    # the review's case: 4e6 sites, where the estimate was 64 MB against a 192 MB peak
    scene = Scene(landscape=landscape.sinai(4 * 10**6, seed=2), walkers=10_000,
                  protocol=Tapping(temperature=1.0, taps=20), samples=5, seed=1)
    assert ENGINES["rejection_free"].memory(scene) > 150e6


def test_rg_refuses_a_quench_and_names_the_engines_that_can():
    scene = Scene(landscape=landscape.sinai(1000, seed=1), walkers=100, seed=1,
                  protocol=Tapping(temperature=1.0, taps=1000, quench=True))
    with pytest.raises(ValueError, match="engine 'rg' cannot quench.*'exact'.*'rejection_free'"):
        montecarlo.run(scene, engine="rg")


def test_exact_refuses_per_walker_observables():
    scene = Scene(landscape=landscape.sinai(100, seed=1), walkers=100, seed=1, observables=("msd",),
                  protocol=Tapping(temperature=1.0, taps=100))
    with pytest.raises(ValueError, match="engine 'exact' returns ensemble means only"):
        montecarlo.run(scene, engine="exact")


def _hours_long_quench():
    # the review's case: quenched taps to 1e9 with 1e4 walkers, about 1e13 walker-steps for a
    # sampler; positions keep it on the samplers (the exact rest chain does it in a second)
    return Scene(landscape=landscape.sinai(10_000, seed=1), walkers=10_000, seed=1,
                 protocol=Tapping(temperature=1.0, taps=10**9, quench=True), observables=("density", "positions"))


def test_a_run_of_hours_warns_before_it_starts_with_the_estimate(monkeypatch):
    scene = _hours_long_quench()
    seconds = estimate_seconds(scene, "metropolis")
    assert seconds > 3600  # 1e13 walker-steps at 9e8/s are hours, not minutes
    started = []
    monkeypatch.setattr(ENGINES["metropolis"], "run", lambda *a, **k: started.append(1) or (_ for _ in ()).throw(
        KeyboardInterrupt))
    with pytest.warns(RuntimeWarning, match=r"engine 'metropolis' will take about [\d.]+ h on this scene"):
        with pytest.raises(KeyboardInterrupt):
            montecarlo.run(scene, engine="auto")
    assert started  # it warns, then starts: the user may interrupt


def test_max_seconds_refuses_before_any_work_and_names_the_fastest_engine(monkeypatch):
    scene = _hours_long_quench()
    monkeypatch.setattr(ENGINES["metropolis"], "run", lambda *a, **k: pytest.fail("the run started"))
    with pytest.raises(ValueError, match=r"would take about [\d.]+ h .* beyond max_seconds=60; "
                                         r"(no engine is faster: 'metropolis' about|the fastest engine)"):
        montecarlo.run(scene, engine="metropolis", max_seconds=60)
    with pytest.raises(ValueError, match="max_seconds must be > 0"):
        montecarlo.run(scene, engine="metropolis", max_seconds=0)


def test_a_short_run_neither_warns_nor_is_refused():
    scene = Scene(landscape=landscape.sinai(1000, seed=1), walkers=1000, seed=1,
                  protocol=Tapping(temperature=1.0, taps=100))
    assert estimate_seconds(scene, "metropolis") < WARN_SECONDS
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        montecarlo.run(scene, engine="metropolis", max_seconds=60)


@pytest.mark.parametrize("engine", list(ENGINES))
def test_time_estimates_are_within_a_factor_of_five(engine):
    # Basis: the rates are medians measured on a quiet 2-core machine; a shared machine
    # and a small run's fixed costs move a run's wall time by a factor of about 2 either
    # way. Every kernel the run uses is compiled beforehand (the same scene, shorter), and
    # the faster of two runs is timed.
    import time

    ls = landscape.sinai(2**16, seed=3)
    taps = {"metropolis": 2000, "rejection_free": 400, "exact": 10**6, "rg": 10**6}[engine]
    scene = Scene(landscape=ls, walkers=100_000 if engine != "exact" else 1, seed=1, samples=20,
                  protocol=Tapping(temperature=0.5 if engine == "rejection_free" else 1.0, taps=taps))
    montecarlo.run(scene.replace(walkers=100, protocol=scene.protocol.replace(taps=100), samples=3), engine=engine)
    walls = []
    for _ in range(2):
        start = time.perf_counter()
        montecarlo.run(scene, engine=engine, progress=False)
        walls.append(time.perf_counter() - start)
    estimate = estimate_seconds(scene, engine)
    assert 0.2 < estimate / min(walls) < 5.0, f"estimated {estimate:.3g} s, took {min(walls):.3g} s"


def test_steps_in_which_nobody_moves_cost_rejection_free_nothing():
    # two wells exchanging walkers once per ~1e12 steps: 1e12 steps take about a second
    # (test_stress runs it), and the estimate must not call it hours
    scene = Scene(landscape=landscape.Landscape(energy=[0.0, 27.0, 0.0]), walkers=20_000, start=0, seed=3,
                  samples=[0, 1, 10**12], protocol=Tapping(temperature=1.0, taps=10**12))
    assert estimate_seconds(scene, "rejection_free") < 10
