"""Scene and protocol validation: bad input is refused before any work."""

import numpy as np
import pytest

import landscape
import montecarlo
from landscape import Landscape
from montecarlo import Scene, Tapping, log_spaced_taps

LS = landscape.sinai(100, seed=1)


def scene(**kw):
    fields = dict(landscape=LS, walkers=10, protocol=Tapping(temperature=1.0, taps=100), seed=1)
    fields.update(kw)
    return Scene(**fields)


@pytest.mark.parametrize(
    "kwargs, error, words",
    [
        ({"temperature": 0.0}, ValueError, "temperature must be > 0, got 0.0"),
        ({"temperature": -1.0}, ValueError, "temperature must be > 0, got -1.0"),
        ({"temperature": np.nan}, ValueError, "temperature must not be NaN"),
        ({"temperature": np.inf}, ValueError, "temperature must be finite, got inf"),
        ({"temperature": "hot"}, TypeError, "temperature must be a real number"),
        ({"taps": 0}, ValueError, "taps must be >= 1, got 0"),
        ({"taps": 10.5}, TypeError, "taps must be an integer"),
        ({"steps_per_tap": 0}, ValueError, "steps_per_tap must be >= 1, got 0"),
    ],
)
def test_bad_tapping(kwargs, error, words):
    fields = dict(temperature=1.0, taps=10)
    fields.update(kwargs)
    with pytest.raises(error, match=words):
        Tapping(**fields)


@pytest.mark.parametrize(
    "kwargs, error, words",
    [
        ({"walkers": 0}, ValueError, "walkers must be >= 1, got 0"),
        ({"walkers": 2.5}, TypeError, r"walkers must be an integer \(a float only with an integral value, "
                                      r"such as 1e5\), got 2.5"),
        ({"walkers": np.nan}, TypeError, "walkers must be an integer .* got nan"),
        ({"walkers": 1e17}, TypeError, "walkers must be written as an int above 2\\*\\*53"),
        ({"walkers": True}, TypeError, "walkers must be an integer"),
        ({"start": 100}, ValueError, r"start must be a site in 0..99, got 100"),
        ({"start": -1}, ValueError, r"start must be a site in 0..99, got -1"),
        ({"start": "packed"}, ValueError, "start must be 'uniform'"),
        ({"start": np.arange(5)}, ValueError, r"one site per walker, shape \(10,\)"),
        ({"start": np.full(10, 200)}, ValueError, r"sites in 0..99, got \[200"),
        ({"start": np.full(10, 0.5)}, TypeError, "start must be"),
        ({"observables": ("density", "pressure")}, ValueError,
         "observables must be among 'energy', 'density', 'positions', 'msd', 'mad', 'two_time', 'occupation', "
         "'valley_overlap', 'valleys', got 'pressure'"),
        ({"observables": ()}, ValueError, "observables must name at least one"),
        ({"samples": [0, 101]}, ValueError, r"samples must lie in 0..taps = 0..100, got \[101\]"),
        ({"samples": [-1, 5]}, ValueError, r"samples must lie in 0..taps"),
        ({"samples": [3, 3]}, ValueError, "distinct"),
        ({"samples": 1}, ValueError, "samples must be between 2 and taps \\+ 1 = 101"),
        ({"samples": 500}, ValueError, "samples must be between 2 and taps"),
        ({"samples": [1.5]}, TypeError, "samples"),
        ({"seed": "abc"}, TypeError, "seed must be an int"),
        ({"landscape": np.zeros(10)}, TypeError, "landscape must be a landscape.Landscape or landscape.Recipe"),
        ({"protocol": 1.0}, TypeError, "protocol must be"),
        ({"landscape": Landscape(energy=[1.0, 1.0])}, ValueError, "flat landscape"),
    ],
)
def test_bad_scene(kwargs, error, words):
    with pytest.raises(error, match=words):
        scene(**kwargs)


@pytest.mark.parametrize("engine", ["metropolis", "rejection_free", "rg"])
def test_run_too_big_for_memory_says_how_much(engine):
    # each engine owns its estimate; the run is refused before anything is allocated
    with pytest.raises(ValueError, match=rf"engine '{engine}' on this scene needs about [\d.]+ [TP]iB"):
        montecarlo.run(scene(walkers=10**12), engine=engine)
    with pytest.raises(ValueError, match="needs about"):
        montecarlo.run(scene(walkers=10**8, observables=("positions",), protocol=Tapping(temperature=1.0, taps=10**6),
                             samples=10**5), engine=engine)


def test_total_steps_must_fit_in_64_bits():
    with pytest.raises(ValueError, match="total number of steps must fit in 64 bits"):
        scene(protocol=Tapping(temperature=1.0, taps=10**18, steps_per_tap=10))
    assert scene(protocol=Tapping(temperature=1.0, taps=10**18, steps_per_tap=9)).sample_taps[-1] == 10**18


def test_unknown_engine_lists_valid_ones():
    with pytest.raises(ValueError, match="engine must be one of 'auto', 'metropolis', 'rejection_free', 'exact', 'rg', got 'gpu'"):
        montecarlo.run(scene(), engine="gpu")
    with pytest.raises(TypeError, match="scene must be a montecarlo.Scene"):
        montecarlo.run({"walkers": 3})


def test_log_spaced_samples():
    for n, last in [(2, 1), (10, 10), (50, 100_000), (30, 40), (11, 10)]:
        taps = log_spaced_taps(n, last)
        assert len(taps) == n and taps[0] == 0 and taps[-1] == last
        assert all(b > a for a, b in zip(taps, taps[1:]))
    # Log spacing: the ratios of successive taps are nearly constant once they exceed 1.
    taps = np.array(log_spaced_taps(50, 100_000)[10:])
    ratios = taps[1:] / taps[:-1]
    assert ratios.max() / ratios.min() < 1.05


def test_samples_default_and_explicit():
    assert len(scene().sample_taps) == 50
    assert scene(protocol=Tapping(temperature=1.0, taps=5)).sample_taps == (0, 1, 2, 3, 4, 5)
    assert scene(samples=[100, 0, 7]).sample_taps == (0, 7, 100)


def test_seed_none_is_fixed_at_construction():
    s = scene(seed=None)
    assert isinstance(s.seed, np.random.SeedSequence)
    a, b = montecarlo.run(s), montecarlo.run(s)
    np.testing.assert_array_equal(a.energy.values, b.energy.values)


def test_replace_validates_again():
    assert scene().replace(walkers=20).walkers == 20
    with pytest.raises(ValueError, match="walkers must be >= 1"):
        scene().replace(walkers=0)


def test_observables_that_are_not_a_list_are_refused_by_name():
    with pytest.raises(TypeError, match=r"observables must be a name or a list of names, got 5 \(int\)"):
        scene(observables=5)


def test_integral_floats_are_counts(tmp_path):
    """Counts written as floats with an integral value (1e3, as in a notebook or a TOML
    file) are the same scene as the ints: same fields, same JSON, same result."""
    from montecarlo.scenefile import load_scene_file

    as_floats = scene(walkers=1e1, protocol=Tapping(temperature=1, taps=1e2, steps_per_tap=2.0), samples=5)
    as_ints = scene(walkers=10, protocol=Tapping(temperature=1, taps=100, steps_per_tap=2), samples=5)
    assert (as_floats.walkers, as_floats.protocol.taps, as_floats.protocol.steps_per_tap) == (10, 100, 2)
    assert type(as_floats.walkers) is int and type(as_floats.protocol.taps) is int
    assert as_floats.to_json() == as_ints.to_json()
    recipe = landscape.Recipe(generator="sinai", params={"n_sites": 100})
    assert scene(landscape=recipe, realizations=np.float64(2)).realizations == 2
    path = tmp_path / "scene.toml"
    path.write_text('walkers = 1e1\nseed = 1\n[landscape]\ngenerator = "sinai"\nn_sites = 1e2\nseed = 1\n'
                    '[protocol]\nkind = "tapping"\ntemperature = 1.0\ntaps = 1e2\n')
    from_file, _ = load_scene_file(path)
    assert (from_file.walkers, from_file.n_sites, from_file.protocol.taps) == (10, 100, 100)
    assert from_file.to_json() == scene(protocol=Tapping(temperature=1.0, taps=100)).to_json()


def test_a_count_of_samples_and_a_recipe_size_may_be_written_as_integral_floats():
    import landscape as ls_module
    recipe = ls_module.Recipe(generator="sinai", params={"n_sites": 1e3})
    assert recipe.describe() == {"generator": "sinai", "n_sites": 1000}  # the same recipe as 1000
    scene = Scene(landscape=ls_module.sinai(100, seed=1), walkers=10, samples=5.0,
                  protocol=Tapping(temperature=1.0, taps=100))
    assert scene.sample_taps == (0, 1, 5, 22, 100)
    with pytest.raises(TypeError, match="samples must be an integer"):
        scene.replace(samples=5.5)
