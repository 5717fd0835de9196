"""Trap and Gaussian-field landscapes: their statistics, seeding and input checks."""

import math

import numpy as np
import pytest

import landscape
from landscape import Landscape


def test_trap_depths_are_exponential():
    depth, n = 2.5, 200_000
    ls = landscape.traps(n, depth=depth, seed=11)
    assert isinstance(ls, Landscape) and ls.n_sites == n
    assert np.all(ls.energy <= 0.0)
    trap_depths = -ls.energy
    # Exponential(mean d): sd = d, so the sample mean has SE d / sqrt(n); the
    # fourth central moment is 9 d^4, so the sample variance has
    # SE sqrt((mu4 - sigma^4) / n) = sqrt(8) d^2 / sqrt(n). Tolerance: 5 SE.
    assert abs(trap_depths.mean() - depth) < 5 * depth / math.sqrt(n)
    assert abs(trap_depths.var() - depth**2) < 5 * math.sqrt(8) * depth**2 / math.sqrt(n)


def test_gaussian_field_mean_and_variance():
    amplitude, xi, n = 1.5, 5.0, 200_000
    energy = landscape.gaussian_field(n, correlation_length=xi, amplitude=amplitude, seed=12).energy
    # Correlated samples: Var(mean) = A^2 sum_r rho(r) / n = A^2 / n_eff with
    # n_eff = n / (sqrt(2 pi) xi), and Var(mean of f^2) = 2 A^4 sum_r rho(r)^2 / n
    # = 2 A^4 sqrt(pi) xi / n (Gaussian field, rho(r) = exp(-r^2 / 2 xi^2)).
    n_eff = n / (math.sqrt(2 * math.pi) * xi)
    se_mean = amplitude / math.sqrt(n_eff)
    se_variance = amplitude**2 * math.sqrt(2 * math.sqrt(math.pi) * xi / n)
    assert abs(energy.mean()) < 5 * se_mean
    assert abs(np.mean(energy**2) - amplitude**2) < 5 * se_variance


@pytest.mark.parametrize("boundary", ["reflecting", "periodic"])
def test_gaussian_field_covariance(boundary):
    amplitude, xi, n, realizations = 2.0, 4, 1_000, 300
    seeds = np.random.SeedSequence(13).spawn(realizations)
    fields = np.array(
        [landscape.gaussian_field(n, xi, amplitude=amplitude, boundary=boundary, seed=s).energy for s in seeds]
    )

    def check(estimates, expected):
        # Independent realizations: the SE of their average is their sd / sqrt(R). Tolerance: 5 SE.
        se = estimates.std(ddof=1) / math.sqrt(realizations)
        assert abs(estimates.mean() - expected) < 5 * se, (estimates.mean(), expected, se)

    for lag in (0, xi, 2 * xi):
        expected = amplitude**2 * math.exp(-(lag**2) / (2 * xi**2))
        # Known mean 0, so the lagged product average is an unbiased estimate of C(lag).
        check(np.mean(fields[:, : n - lag] * fields[:, lag:], axis=1), expected)
    # Across the ends: neighbours on the ring, independent when reflecting.
    across = amplitude**2 * math.exp(-1 / (2 * xi**2)) if boundary == "periodic" else 0.0
    check(fields[:, 0] * fields[:, -1], across)


@pytest.mark.parametrize(
    "make",
    [
        lambda seed: landscape.traps(100, seed=seed),
        lambda seed: landscape.gaussian_field(100, 3.0, seed=seed),
    ],
)
def test_seeds_reproducible_and_distinct(make):
    a, b, c = make(5), make(5), make(6)
    np.testing.assert_array_equal(a.energy, b.energy)
    assert not np.array_equal(a.energy, c.energy)
    assert a.recipe == b.recipe and a.recipe["seed_entropy"] == "5"
    assert a.describe()["generator"] == a.recipe["generator"]
    seq = np.random.SeedSequence(5)
    np.testing.assert_array_equal(make(seq).energy, a.energy)


def test_recipes():
    ls = landscape.traps(10, depth=0.5, boundary="periodic", seed=1)
    assert ls.recipe == {"generator": "traps", "n_sites": 10, "depth": 0.5, "seed_entropy": "1"}
    assert ls.boundary == "periodic"
    ls = landscape.gaussian_field(10, 2, amplitude=3, seed=2)
    assert ls.recipe == {
        "generator": "gaussian_field", "n_sites": 10, "correlation_length": 2.0, "amplitude": 3.0,
        "seed_entropy": "2",
    }


@pytest.mark.parametrize(
    "call, error, words",
    [
        (lambda: landscape.traps(1), ValueError, "n_sites must be >= 2"),
        (lambda: landscape.traps(10.5), TypeError, "n_sites must be an integer"),
        (lambda: landscape.traps(10, depth=0.0), ValueError, "depth must be > 0"),
        (lambda: landscape.traps(10, depth=float("nan")), ValueError, "depth must not be NaN"),
        (lambda: landscape.traps(10, boundary="open"), ValueError, "boundary must be one of"),
        (lambda: landscape.traps(10, seed=-1), ValueError, "seed must be >= 0"),
        (lambda: landscape.traps(10**15), ValueError, "landscape.traps needs about"),
        (lambda: landscape.gaussian_field(10, 0.0), ValueError, "correlation_length must be > 0"),
        (lambda: landscape.gaussian_field(10, 11.0), ValueError, "correlation_length must be <= n_sites"),
        (lambda: landscape.gaussian_field(10, "3"), TypeError, "correlation_length must be a real"),
        (lambda: landscape.gaussian_field(10, 3.0, amplitude=-1.0), ValueError, "amplitude must be > 0"),
        (lambda: landscape.gaussian_field(10, 3.0, boundary="x"), ValueError, "boundary must be one of"),
        (lambda: landscape.gaussian_field(10, 3.0, seed=1.5), TypeError, "seed must be an int"),
        (lambda: landscape.gaussian_field(10**15, 3.0), ValueError, "landscape.gaussian_field needs about"),
    ],
)
def test_bad_input(call, error, words):
    with pytest.raises(error, match=words):
        call()
