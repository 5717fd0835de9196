"""The RG engine: the decimation against a brute-force twin, the fixed-point laws of
docs/model.md, and the Metropolis walkers it predicts."""

import numpy as np
import pytest

import landscape
import montecarlo
from landscape import Landscape
from montecarlo import Scene, Tapping, rg

import naive

# Gaussian lattice: the continuum laws hold at Gamma_eff = Gamma + 2 * 0.5826 * step
# (docs/model.md; 0.5826 = -zeta(1/2) / sqrt(2 pi)).
LATTICE_SHIFT = 2 * 0.5826


@pytest.mark.parametrize("increments", ["gaussian", "binary"])  # binary: many equal barriers (tie order)
@pytest.mark.parametrize("boundary", ["reflecting", "periodic"])
@pytest.mark.parametrize("n_sites", [2, 3, 5, 300])
def test_extrema_match_brute_force(boundary, n_sites, increments):
    for seed in range(4):
        ls = landscape.sinai(n_sites, boundary=boundary, seed=seed, increments=increments)
        assert rg._extrema(ls.energy, boundary == "periodic").tolist() == naive.rg_extrema(ls.energy, boundary)


@pytest.mark.parametrize("increments", ["gaussian", "binary"])
@pytest.mark.parametrize("boundary", ["reflecting", "periodic"])
@pytest.mark.parametrize("seed", range(4))
def test_decimation_matches_brute_force(boundary, seed, increments):
    ls = landscape.sinai(300, boundary=boundary, seed=seed, increments=increments)
    d = rg.decimate(ls)
    fast = list(zip(d.gamma, d.removed_min, d.removed_max, d.into, d.shift))
    assert fast == naive.rg_decimation(ls.energy, boundary)


@pytest.mark.parametrize("boundary", ["reflecting", "periodic"])
def test_valley_bottoms_follow_the_merges(boundary):
    ls = landscape.sinai(400, boundary=boundary, seed=9)
    d = rg.decimate(ls)
    basins = rg.descend_sites(ls, np.arange(400))
    gammas = [0.5, 2.0, 5.0, 50.0]
    bottoms = rg.valley_bottoms(d, basins, gammas)
    records = naive.rg_decimation(ls.energy, boundary)
    for j, g in enumerate(gammas):
        expected = []
        for b in basins:  # follow the decimations below g by hand, adding the displacements
            u = int(b)
            for gamma, removed, _, into, shift in records:
                if gamma < g and removed == u % 400:
                    u += shift
            expected.append(u)
        np.testing.assert_array_equal(bottoms[j], expected)
        assert set(np.unique(bottoms[j] % 400)) <= set(rg.extrema_at(d, g))


@pytest.fixture(scope="module")
def big():
    """One Sinai landscape of 4e6 sites (step 1, sigma = 1/2) and 1e5 random starts:
    at Gamma = 25 about 6000 independent valleys."""
    ls = landscape.sinai(4 * 10**6, seed=2)
    starts = np.random.default_rng(0).integers(0, ls.n_sites, 100_000)
    return ls, rg.decimate(ls), starts, rg.descend_sites(ls, starts)


def _valleys(bottoms):
    return np.unique(bottoms).size


@pytest.mark.parametrize("gamma", [20.0, 25.0])
def test_mean_depth_reached(big, gamma):
    ls, d, starts, basins = big
    bottoms = rg.valley_bottoms(d, basins, [gamma])[0]
    depth = ls.energy[starts] - ls.energy[bottoms]
    predicted = 4 / 3 * gamma + 0.98  # lattice mean (measured) W = (4/3) Gamma + 0.98 step
    assert abs(depth.mean() / predicted - 1) < 0.03


def test_depth_distribution(big):
    """P(w), w = W / Gamma: CDF 2w^2 ... in closed form from the density
    4 - 2w - 4 e^-w (w <= 1), 2 (e - 2) e^-w (w >= 1); with the lattice offset removed."""
    ls, d, starts, basins = big
    gamma = 25.0
    bottoms = rg.valley_bottoms(d, basins, [gamma])[0]
    w = (ls.energy[starts] - ls.energy[bottoms] - 0.98) / gamma

    def cdf(x):
        if x <= 1:
            return 4 * x - x**2 + 4 * np.exp(-x) - 4
        return cdf(1.0) + 2 * (np.e - 2) * (np.exp(-1) - np.exp(-x))

    n_eff = _valleys(bottoms)  # starts in one valley are correlated: count valleys, not starts
    for x in (0.5, 1.0, 1.5, 2.5):
        p = cdf(x)
        assert abs(np.mean(w <= x) - p) < 5 * np.sqrt(p * (1 - p) / n_eff)
    assert abs(np.mean(w > 1) - (2 - 4 / np.e)) < 5 * np.sqrt(0.25 / n_eff)


@pytest.mark.parametrize("gamma", [15.0, 25.0])
def test_mean_bond_length(big, gamma):
    _, d, _, _ = big
    lengths = np.diff(rg.extrema_at(d, gamma))
    predicted = (gamma + LATTICE_SHIFT) ** 2 / (2 * 0.5)  # Gamma^2 / (2 sigma), sigma = step^2 / 2
    # Fixed point: bond lengths independent with sd = mean * 2 / sqrt(6) (mean square 5/12 Gamma^4/sigma^2).
    se = predicted * 2 / np.sqrt(6) / np.sqrt(lengths.size)
    assert abs(lengths.mean() - predicted) < 5 * se


@pytest.mark.parametrize("h", [1.5, 2.0, 3.0])
def test_aging_function(big, h):
    """Pi(h): a walker's valley bottom at Gamma is its bottom at Gamma' = Gamma / h."""
    _, d, _, basins = big
    g1 = 15.0
    early, late = rg.valley_bottoms(d, basins, [g1, h * g1])
    h_eff = (h * g1 + LATTICE_SHIFT) / (g1 + LATTICE_SHIFT)
    predicted = h_eff**-2 * (5 / 3 - 2 / 3 * np.exp(-(h_eff - 1)))
    n_eff = _valleys(early)
    assert abs(np.mean(early == late) - predicted) < 5 * np.sqrt(predicted * (1 - predicted) / n_eff)


@pytest.mark.parametrize("c, p_same", [(0.05, 0.95), (0.1, 0.9), (0.25, 0.7508), (0.5, 0.5231), (1.0, 0.2211)])
def test_two_walkers_share_a_valley(big, c, p_same):
    ls, d, starts, _ = big
    gamma = 25.0
    gap = int(round(c * (gamma + LATTICE_SHIFT) ** 2 / 0.5))  # x sigma / Gamma_eff^2 = c
    first = starts[starts < ls.n_sites - gap]
    both = rg.valley_bottoms(d, rg.descend_sites(ls, np.concatenate([first, first + gap])), [gamma])[0]
    a, b = both[: first.size], both[first.size :]
    n_eff = _valleys(a)
    assert abs(np.mean(a == b) - p_same) < 5 * np.sqrt(p_same * (1 - p_same) / n_eff)


def test_metropolis_walkers_sit_in_the_valley_the_rg_predicts():
    """The RG with the default t0 puts the walkers where Metropolis finds them, and
    better than with t0 shifted by a factor e^2 either way."""
    ls = landscape.sinai(10**6, seed=3)
    scene = Scene(landscape=ls, walkers=5000, protocol=Tapping(temperature=1.0, taps=10**5), samples=[0, 10**5],
                  seed=2, observables=("positions",))
    sampled = montecarlo.run(scene, engine="rejection_free")
    predicted = montecarlo.run(scene, engine="rg")  # log_t0 = rg.DEFAULT_LOG_T0
    np.testing.assert_array_equal(predicted.positions[0], sampled.positions[0])  # the same chain, same starts
    decimation = rg.decimate(ls)
    descent = rg.descend_sites(ls, sampled.positions.values[-1])  # the local minimum each walker sits above
    bottom = predicted.positions.values[-1]
    n_eff = _valleys(bottom)  # walkers in one valley are correlated: count valleys (about 3200), not walkers

    # 1. A sampled walker is "in" the RG valley if its descent ends in it at the same Gamma.
    # Measured over six landscape and walker seeds (3/2, 4/2, 5/7, 6/8, 7/9, 8/10): 0.877..0.890,
    # binomial SE sqrt(0.88 * 0.12 / 3200) = 0.006; asserted 0.85, 5 SE below the lowest.
    # (Not sensitive to a too-small t0: a larger Gamma has larger valleys, which hold more walkers.)
    gamma = rg.scale(1.0, [10**5])
    where = rg.valley_bottoms(decimation, descent, gamma)[0] % ls.n_sites
    assert np.mean(where == bottom) > 0.85

    # 2. Sensitive to t0 both ways: the fraction of walkers whose local minimum is the RG
    # bottom itself peaks at the default log_t0. Measured over the six seeds: 0.340..0.355 at
    # log_t0 = 4, 0.045 +- 0.004 lower at 2 and 0.058 +- 0.003 lower at 6, i.e. 7.7..10.1 and
    # 9.4..10.9 standard errors of the paired difference (walker by walker, n_eff valleys).
    # Asserted: 5 standard errors.
    at_bottom = descent % ls.n_sites == bottom
    for shift in (-2.0, 2.0):
        other = montecarlo.run(scene, engine="rg", log_t0=rg.DEFAULT_LOG_T0 + shift).positions.values[-1]
        d = at_bottom.astype(float) - (descent % ls.n_sites == other)
        assert d.mean() > 5 * d.std(ddof=1) / np.sqrt(n_eff), f"log_t0 shifted by {shift}"
    assert predicted.attrs["engine"] == "rg" and predicted.attrs["rg_log_t0"] == 4.0


def test_rg_results_and_refusals():
    ls = landscape.sinai(2000, seed=1)
    ds = montecarlo.run(Scene(landscape=ls, walkers=100, protocol=Tapping(temperature=1.0, taps=10**30 // 10**20),
                              seed=1, observables=("density", "msd")), engine="rg", log_t0=2.0)
    assert np.all(np.diff(ds.density.values[1:]) >= 0)  # valleys only merge: the energy never rises
    assert ds.attrs["rg_log_t0"] == 2.0
    with pytest.raises(ValueError, match="equal neighbouring energies"):
        montecarlo.run(Scene(landscape=Landscape(energy=[0.0, 1.0, 1.0, 0.5]), walkers=5,
                             protocol=Tapping(temperature=1.0, taps=10)), engine="rg")
    with pytest.raises(ValueError, match="needs one temperature"):
        montecarlo.run(Scene(landscape=ls, walkers=5, protocol=montecarlo.Jump(
            temperature_before=1.0, temperature_after=2.0, taps_before=5, taps_after=5)), engine="rg")
    with pytest.raises(ValueError, match="log_t0 is an option of engine 'rg' only"):
        montecarlo.run(Scene(landscape=ls, walkers=5, protocol=Tapping(temperature=1.0, taps=10)), log_t0=1.0)
