"""The Landscape type and the Sinai generator."""

import json

import numpy as np
import pytest
import xarray as xr

import landscape
from landscape import Landscape
from _mesocompaction.checks import as_float_array, check_integer, check_real


def test_statistics_and_density():
    ls = Landscape(energy=[3.0, 1.0, 2.0, -2.0], boundary="periodic")
    assert ls.n_sites == 4 and ls.v_min == -2.0 and ls.v_mean == 1.0
    # nu = 1 - (E - v_min)/(v_mean - v_min): 0 at the mean, 1 at the minimum
    np.testing.assert_allclose(ls.density(np.array([1.0, -2.0, 2.5])), [0.0, 1.0, -0.5])
    da = xr.DataArray([1.0, -2.0], dims="tap")
    nu = ls.density(da)
    assert isinstance(nu, xr.DataArray) and nu.dims == ("tap",)
    assert nu.attrs["units"] == "1"
    np.testing.assert_allclose(nu.values, [0.0, 1.0])


def test_energy_is_a_read_only_copy():
    source = np.array([0.0, 1.0, 2.0])
    ls = Landscape(energy=source)
    source[0] = 5.0
    assert ls.energy[0] == 0.0
    with pytest.raises(ValueError):
        ls.energy[0] = 1.0


def test_to_dataarray_and_describe():
    ls = landscape.sinai(50, seed=3)
    da = ls.to_dataarray()
    assert da.dims == ("site",) and da.attrs["units"] == "epsilon"
    np.testing.assert_array_equal(da.values, ls.energy)
    assert json.loads(da.attrs["landscape"])["generator"] == "sinai"
    hand = Landscape(energy=ls.energy)
    description = hand.describe()
    assert description["n_sites"] == 50 and len(description["sha256"]) == 64


@pytest.mark.parametrize(
    "energy, error, words",
    [
        ([1.0], ValueError, "at least 2"),
        ([[1.0, 2.0], [3.0, 4.0]], ValueError, "1-D"),
        ([0.0, np.nan, 1.0], ValueError, "finite"),
        ([0.0, np.inf], ValueError, "finite"),
        (["a", "b"], TypeError, "real numbers"),
    ],
)
def test_bad_landscapes(energy, error, words):
    with pytest.raises(error, match=words) as info:
        Landscape(energy=energy)
    assert "energy" in str(info.value)


def test_bad_boundary_lists_choices():
    with pytest.raises(ValueError, match="boundary must be one of 'reflecting', 'periodic', got 'open'"):
        Landscape(energy=[0.0, 1.0], boundary="open")


def test_flat_landscape_has_no_density():
    with pytest.raises(ValueError, match="flat"):
        Landscape(energy=[1.0, 1.0]).density(1.0)


def test_sinai_gaussian_increment_statistics():
    n, step, drift = 200_001, 1.7, 0.3
    ls = landscape.sinai(n, step=step, drift=drift, seed=11)
    assert ls.energy[0] == 0.0
    xi = np.diff(ls.energy)
    # Mean of n-1 iid N(-drift, step^2): standard error step/sqrt(n-1).
    assert abs(xi.mean() + drift) < 5 * step / np.sqrt(n - 1)
    # Sample variance of Gaussians: standard error step^2 sqrt(2/(n-1)).
    assert abs(xi.var() - step**2) < 5 * step**2 * np.sqrt(2 / (n - 1))


def test_sinai_binary_increments_are_exactly_step():
    ls = landscape.sinai(10_001, step=0.5, increments="binary", seed=5)
    xi = np.diff(ls.energy)
    np.testing.assert_array_equal(np.abs(xi), 0.5)  # exact: cumsum of ±0.5 is exact in binary
    # Unbiased coin: the mean is 0 with standard error step/sqrt(n-1).
    assert abs(xi.mean()) < 5 * 0.5 / np.sqrt(xi.size)


def test_sinai_drift_sign():
    """A positive drift tilts the potential down to the right (documented convention)."""
    n, step, drift = 100_001, 1.0, 0.2
    for increments in ("gaussian", "binary"):
        xi = np.diff(landscape.sinai(n, step=step, drift=drift, increments=increments, seed=9).energy)
        # Binary: P(-step) = (1 + drift/step)/2, mean -drift, sd sqrt(step^2 - drift^2) <= step.
        assert abs(xi.mean() + drift) < 5 * step / np.sqrt(n - 1)
        assert xi.mean() < 0


def test_sinai_seeds():
    a = landscape.sinai(100, seed=1).energy
    np.testing.assert_array_equal(a, landscape.sinai(100, seed=1).energy)
    assert not np.array_equal(a, landscape.sinai(100, seed=2).energy)
    seq = np.random.SeedSequence(1)
    np.testing.assert_array_equal(a, landscape.sinai(100, seed=seq).energy)


@pytest.mark.parametrize(
    "kwargs, error, words",
    [
        ({"n_sites": 1}, ValueError, "n_sites must be >= 2, got 1"),
        ({"n_sites": 10.5}, TypeError, "n_sites must be an integer"),
        ({"n_sites": np.inf}, TypeError, "n_sites must be an integer .* got inf"),
        ({"n_sites": 10, "step": 0.0}, ValueError, "step must be > 0"),
        ({"n_sites": 10, "step": np.nan}, ValueError, "step must not be NaN"),
        ({"n_sites": 10, "drift": np.inf}, ValueError, "drift must be finite"),
        ({"n_sites": 10, "increments": "cauchy"}, ValueError, "increments must be one of"),
        ({"n_sites": 10, "increments": "binary", "drift": 2.0}, ValueError, "drift must satisfy"),
        ({"n_sites": 10, "seed": -1}, ValueError, "seed must be >= 0"),
        ({"n_sites": 10, "seed": 1.5}, TypeError, "seed must be an int"),
        ({"n_sites": 10**13}, ValueError, "needs about"),
    ],
)
def test_sinai_bad_input(kwargs, error, words):
    with pytest.raises(error, match=words):
        landscape.sinai(**kwargs)


@pytest.mark.parametrize("call, error, message", [
    (lambda: check_real("phi", 1.5, maximum=1.0), ValueError, "phi must be <= 1.0, got 1.5"),
    (lambda: check_real("polydispersity", 0.5, minimum=1.0), ValueError, "polydispersity must be >= 1.0, got 0.5"),
    (lambda: check_real("gamma", -1.0, nonnegative=True), ValueError, "gamma must be >= 0, got -1.0"),
    (lambda: check_real("dt", float("nan"), positive=True), ValueError, "dt must not be NaN"),
    (lambda: check_real("dt", "1", positive=True), TypeError, "dt must be a real number"),
    (lambda: as_float_array("positions", np.zeros((4, 2)), shape=(4, 3)), ValueError,
     r"positions must have shape \(4, 3\) \(2-D; -1: any length\), got an array of shape \(4, 2\)"),
    (lambda: as_float_array("radii", [1.0, 0.0], positive=True), ValueError, "radii must be > 0 everywhere"),
    (lambda: as_float_array("radii", [[1.0]]), ValueError, "1-D"),
])
def test_checks_name_the_field_the_rule_and_the_value(call, error, message):
    with pytest.raises(error, match=message):
        call()


def test_checks_pass_what_they_accept():
    assert check_real("phi", 1.0, positive=True, maximum=1.0) == 1.0
    a = as_float_array("box", [1, 2, 3], shape=(3,), positive=True)
    assert a.dtype == np.float64 and not a.flags.writeable
    assert as_float_array("positions", np.ones((5, 3)), shape=(-1, 3)).shape == (5, 3)


@pytest.mark.parametrize("value", [1e3, 1000.0, np.float64(1e3), np.float32(1e3), np.int32(1000), 1000])
def test_integral_floats_are_counts(value):
    """A count may be written 1e3: it is the int 1000, and the landscape the same."""
    assert check_integer("n_sites", value) == 1000 and type(check_integer("n_sites", value)) is int
    np.testing.assert_array_equal(landscape.sinai(value, seed=1).energy, landscape.sinai(1000, seed=1).energy)
    assert landscape.sinai(value, seed=1).n_sites == 1000


@pytest.mark.parametrize("value, error, words", [
    (1.5, TypeError,
     r"taps must be an integer \(a float only with an integral value, such as 1e5\), got 1.5 \(float\)"),
    (np.nan, TypeError, r"taps must be an integer .*got nan \(float\)"),
    (-np.inf, TypeError, r"taps must be an integer .*got -inf \(float\)"),
    (2.0**53 + 2, TypeError,
     r"taps must be written as an int above 2\*\*53 = 9007199254740992 .*got 9007199254740994.0"),
    (True, TypeError, r"taps must be an integer, got True \(bool\)"),
    (np.bool_(False), TypeError, r"taps must be an integer, got .*False_? \(bool"),
    ("10", TypeError, r"taps must be an integer, got '10' \(str\)"),
    (0.0, ValueError, "taps must be >= 1, got 0"),
])
def test_counts_refuse_what_is_not_an_integer(value, error, words):
    with pytest.raises(error, match=words):
        check_integer("taps", value, minimum=1)
    assert check_integer("taps", 2.0**53) == 2**53  # the largest float allowed: exact
