"""Protocols: schedules, quench, annealing, jumps (memory effects)."""

import numpy as np
import pytest

import landscape
import montecarlo
from montecarlo import Annealing, Jump, Scene, Schedule, Stage, Tapping

import naive


def test_schedules_match_hand_written_expectations():
    assert Tapping(temperature=0.7, taps=10, steps_per_tap=3, quench=True).stages() == (
        Stage(0.7, 10, 3, True),)
    assert Schedule(stages=[(1.0, 5), (2.0, 7)], steps_per_tap=2).stages() == (
        Stage(1.0, 5, 2, False, (("stage", 0),)), Stage(2.0, 7, 2, False, (("stage", 1),)))
    assert Jump(temperature_before=0.5, temperature_after=2.0, taps_before=4, taps_after=6).stages() == (
        Stage(0.5, 4, 1, False, (("stage", 0),)), Stage(2.0, 6, 1, False, (("stage", 1),)))
    ramp = Annealing(temperatures=[1.0, 2.0, 3.0], taps_per_temperature=5, cycles=2).stages()
    expected = [(1.0, 1, "up"), (2.0, 1, "up"), (3.0, 1, "up"), (2.0, 1, "down"), (1.0, 1, "down"),
                (1.0, 2, "up"), (2.0, 2, "up"), (3.0, 2, "up"), (2.0, 2, "down"), (1.0, 2, "down")]
    assert [(s.temperature, dict(s.labels)["cycle"], dict(s.labels)["branch"]) for s in ramp] == expected
    assert all(s.taps == 5 for s in ramp)


def test_default_samples():
    assert Annealing(temperatures=[1.0, 2.0], taps_per_temperature=5).default_samples() == (0, 5, 10, 15)
    assert Schedule(stages=[(1.0, 3), (2.0, 4)]).default_samples() == (0, 3, 7)
    jump = Jump(temperature_before=1.0, temperature_after=2.0, taps_before=1000, taps_after=1000).default_samples()
    assert {0, 1000, 1001, 1002, 2000} <= set(jump)  # fine resolution just after the jump


def test_results_carry_stage_labels():
    ls = landscape.sinai(100, seed=1)
    ds = montecarlo.run(Scene(landscape=ls, walkers=50, seed=1,
                              protocol=Annealing(temperatures=[0.5, 1.0], taps_per_temperature=10, cycles=2)))
    np.testing.assert_array_equal(ds.tap, [0, 10, 20, 30, 40, 50, 60])
    np.testing.assert_array_equal(ds.temperature, [0.5, 0.5, 1.0, 0.5, 0.5, 1.0, 0.5])
    np.testing.assert_array_equal(ds.cycle, [1, 1, 1, 1, 2, 2, 2])  # counted from 1 (docs/glossary.md)
    np.testing.assert_array_equal(ds.branch, ["up", "up", "up", "down", "up", "up", "down"])
    assert ds.branch.attrs["long_name"] and ds.cycle.attrs["units"] == "1"


@pytest.mark.parametrize("engine", ["metropolis", "rejection_free"])
@pytest.mark.parametrize("boundary", ["reflecting", "periodic"])
def test_quench_leaves_every_walker_at_a_local_minimum(engine, boundary):
    ls = landscape.sinai(500, boundary=boundary, seed=2)
    ds = montecarlo.run(Scene(landscape=ls, walkers=2000, seed=3, samples=[1, 7, 50], observables=("positions",),
                              protocol=Tapping(temperature=2.0, taps=50, steps_per_tap=5, quench=True)), engine=engine)
    x = ds.positions.values
    v = ls.energy
    if boundary == "periodic":
        left, right = v[(x - 1) % 500], v[(x + 1) % 500]
    else:
        left = np.where(x > 0, v[np.maximum(x - 1, 0)], np.inf)
        right = np.where(x < 499, v[np.minimum(x + 1, 499)], np.inf)
    assert np.all(v[x] <= left) and np.all(v[x] <= right)
    # The descent itself is checked step by step against the plain twin in test_metropolis.


def test_annealing_retraces_the_reversible_branch():
    n, temperatures, taps = 16, [1.0, 2.0, 4.0], 3000
    ls = landscape.sinai(n, seed=2)
    # Precondition checked, not assumed: at every temperature the chain forgets any
    # start within one stage (second eigenvalue^taps < 1e-8), so the stage ends of
    # both cycles sample the same equilibrium.
    for t in temperatures:
        lam = np.sort(np.abs(np.linalg.eigvals(naive.transition_matrix(ls.energy, "reflecting", t))))[-2]
        assert lam**taps < 1e-8
    walkers = 20_000
    ds = montecarlo.run(Scene(landscape=ls, walkers=walkers, seed=4,
                              protocol=Annealing(temperatures=temperatures, taps_per_temperature=taps, cycles=2)))
    for t in temperatures[:-1]:
        first = ds.sel(tap=(ds.cycle == 1) & (ds.branch == "down") & (ds.temperature == t))
        second = ds.sel(tap=(ds.cycle == 2) & (ds.branch == "down") & (ds.temperature == t))
        # Two independent equilibrium ensembles: SE of the difference sqrt(2 var / walkers).
        se = np.sqrt(2 * first.density_var.item() / walkers)
        assert abs(first.density.item() - second.density.item()) < 5 * se
    # The reversible branch: the steady density falls as the amplitude rises.
    down = ds.sel(tap=(ds.cycle == 2) & (ds.branch == "down"))
    assert np.all(np.diff(down.density.values) > 0)  # down the ramp: T falls, density rises


@pytest.mark.parametrize("t_before, t_after", [(0.5, 1.0), (1.0, 0.5)])
def test_memory_effect_signs(t_before, t_after):
    """After a jump up the density first falls, then compaction runs faster than at
    constant temperature; a jump down gives the opposite transient and slower
    compaction (Josserand et al. 2000). Both against a control run that stays at
    ``t_before`` for the same taps: same landscape, seed and walkers."""
    ls = landscape.sinai(10_000, seed=3)
    walkers, taps = 10_000, [0, 5000, 10_000, 10_010, 15_000, 20_000]
    scene = Scene(landscape=ls, walkers=walkers, seed=1, samples=taps, observables=("positions",),
                  protocol=Jump(temperature_before=t_before, temperature_after=t_after,
                                taps_before=10_000, taps_after=10_000))
    jump = montecarlo.run(scene)
    control = montecarlo.run(scene.replace(protocol=Tapping(temperature=t_before, taps=20_000)))
    # Same seed, same first stage: every walker's path is the control's up to the jump,
    # so the two runs can be compared walker by walker.
    before = taps.index(10_000) + 1
    np.testing.assert_array_equal(jump.positions.values[:before], control.positions.values[:before])

    def change(ds, a, b):
        """Each walker's density change between taps a and b."""
        nu = ls.density(ls.energy[ds.positions.values])
        return nu[taps.index(b)] - nu[taps.index(a)]

    def effect(a, b):
        """Mean over walkers of (jump - control) change between taps a and b, and its
        standard error from the walkers' variance (independent walkers, paired runs)."""
        d = change(jump, a, b) - change(control, a, b)
        return d.mean(), d.std(ddof=1) / np.sqrt(walkers)

    sign = 1 if t_after > t_before else -1
    transient, se_t = effect(10_000, 10_010)
    rate, se_r = effect(15_000, 20_000)
    # Measured (seed 1): transient -0.0073 +- 0.00016 (up), +0.0064 +- 0.00015 (down);
    # rate +0.0121 +- 0.0008 (up), -0.0075 +- 0.0006 (down): 13 to 45 standard errors.
    # Asserted: 5 standard errors of each paired difference, in the predicted direction.
    assert -sign * transient > 5 * se_t
    assert sign * rate > 5 * se_r


@pytest.mark.parametrize(
    "make, error, words",
    [
        (lambda: Annealing(temperatures=[2.0, 1.0], taps_per_temperature=5), ValueError, "increase strictly"),
        (lambda: Annealing(temperatures=[1.0], taps_per_temperature=5), ValueError, "at least 2"),
        (lambda: Annealing(temperatures=[1.0, -2.0], taps_per_temperature=5), ValueError,
         r"temperatures\[1\] must be > 0"),
        (lambda: Annealing(temperatures=[1.0, 2.0], taps_per_temperature=0), ValueError,
         "taps_per_temperature must be >= 1"),
        (lambda: Annealing(temperatures=[1.0, 2.0], taps_per_temperature=5, cycles=0), ValueError,
         "cycles must be >= 1"),
        (lambda: Annealing(temperatures="hot", taps_per_temperature=5), TypeError, "sequence of temperatures"),
        (lambda: Jump(temperature_before=1.0, temperature_after=np.nan, taps_before=1, taps_after=1), ValueError,
         "temperature_after must not be NaN"),
        (lambda: Jump(temperature_before=1.0, temperature_after=2.0, taps_before=0, taps_after=1), ValueError,
         "taps_before must be >= 1"),
        (lambda: Schedule(stages=[]), ValueError, "at least one"),
        (lambda: Schedule(stages=[(1.0, 5, 3)]), ValueError, r"stages\[0\] must be a \(temperature, taps\) pair"),
        (lambda: Schedule(stages=[(1.0, 0)]), ValueError, r"stages\[0\].taps must be >= 1"),
        (lambda: Schedule(stages=[(0.0, 3)]), ValueError, r"stages\[0\].temperature must be > 0"),
        (lambda: Tapping(temperature=1.0, taps=3, quench="yes"), TypeError, "quench must be True or False"),
        (lambda: Tapping(temperature=1.0, taps=3).replace(temperatur=2.0), ValueError, "has no fields"),
    ],
)
def test_bad_protocols(make, error, words):
    with pytest.raises(error, match=words):
        make()
