"""The valley observables ("valley_overlap", "valleys"): the labelling against a walk by
hand, the definition in every engine, and the laws of Fisher, Le Doussal and Monthus."""


import numpy as np
import pytest

import landscape
import montecarlo
from landscape import Landscape
from montecarlo import Scene, Tapping, rg
from montecarlo.engines import ENGINES

import naive
from traced import traced_peak

VALLEY_OBS = ("valley_overlap", "valleys", "positions")
GAMMAS = [0.0, 0.5, 1.5, 3.0, 6.0, 1e9]  # from every extremum alive to a single valley


def _small(boundary, seed, increments="gaussian"):
    return landscape.sinai(60, boundary=boundary, seed=seed, increments=increments)


@pytest.mark.parametrize("increments", ["gaussian", "binary"])  # binary: equal energies, tied barriers
@pytest.mark.parametrize("boundary", ["reflecting", "periodic"])
@pytest.mark.parametrize("seed", range(3))
def test_valleys_match_the_walk_by_hand(boundary, seed, increments):
    ls = _small(boundary, seed, increments)
    n = ls.n_sites
    # unwrapped positions: on a ring also one turn either way
    positions = np.arange(-n, 2 * n) if boundary == "periodic" else np.arange(n)
    pairs = np.random.default_rng(seed).choice(positions, size=(400, 2))
    for v in rg.valleys(ls, GAMMAS):
        walked = naive.rg_valleys(ls.energy, boundary, v.gamma, positions.tolist())
        k = v.index(positions)
        np.testing.assert_array_equal(ls.energy[v.bottom[k]], [w[2] for w in walked])
        np.testing.assert_array_equal(v.barrier[k], [w[3] for w in walked])
        ids = v.ids(positions)
        same = {(a, b): ids[a - positions[0]] == ids[b - positions[0]] for a, b in pairs.tolist()}
        for a, b in pairs.tolist():
            left, right, _, _ = walked[a - positions[0]]
            assert same[a, b] == ((left is None or left <= b) and (right is None or b < right)), (v.gamma, a, b)


def test_one_valley_left_has_the_global_barrier_on_a_ring_and_none_between_walls():
    for boundary, expected in (("periodic", lambda e: e.max() - e.min()), ("reflecting", lambda e: np.inf)):
        ls = _small(boundary, 1)
        last = next(rg.valleys(ls, [1e9]))
        assert last.bottom.size == 1 and ls.energy[last.bottom[0]] == ls.v_min
        assert last.barrier[0] == expected(ls.energy)


def test_valleys_refuse_decreasing_scales():
    with pytest.raises(ValueError, match="gammas must be nondecreasing"):
        list(rg.valleys(_small("reflecting", 0), [2.0, 1.0]))


@pytest.mark.parametrize("boundary", ["reflecting", "periodic"])
def test_valley_means_of_a_distribution(boundary):
    ls = _small(boundary, 2)
    p = np.random.default_rng(1).random((3, ls.n_sites))
    gammas = [0.5, 3.0, 1e9]
    depth, barrier = rg.valley_means(ls, p, gammas)
    for j, g in enumerate(gammas):
        walked = naive.rg_valleys(ls.energy, boundary, g, list(range(ls.n_sites)))
        q = p[j] / p[j].sum()
        assert depth[j] == pytest.approx(sum(q[x] * (ls.v_mean - w[2]) for x, w in enumerate(walked)), rel=1e-12)
        expected = sum(q[x] * w[3] for x, w in enumerate(walked))  # inf between walls at one valley
        assert barrier[j] == pytest.approx(expected, rel=1e-12) if np.isfinite(expected) else barrier[j] == expected
    one_site = np.eye(ls.n_sites)[7]  # a distribution on one site: its valley's depth and barrier
    v = next(rg.valleys(ls, [3.0]))
    assert rg.valley_means(ls, one_site, 3.0) == (ls.v_mean - ls.energy[v.bottom[v.index(7)]], v.barrier[v.index(7)])
    with pytest.raises(ValueError, match="p must have shape"):
        rg.valley_means(ls, np.ones(5), 1.0)


def _definition(ls, positions, gammas):
    """The valley observables of sites between walls (there the sites are the unwrapped
    positions), from the walk by hand."""
    s = len(gammas)
    overlap = np.full((s, s), np.nan)
    depth, barrier = np.empty(positions.shape), np.empty(positions.shape)
    for j, g in enumerate(gammas):
        walked = naive.rg_valleys(ls.energy, ls.boundary, g, positions[j].tolist())
        depth[j] = [ls.v_mean - w[2] for w in walked]
        barrier[j] = [w[3] for w in walked]
        for i in range(j, s):
            overlap[j, i] = np.mean([(left is None or left <= x) and (right is None or x < right)
                                     for (left, right, _, _), x in zip(walked, positions[i])])
    return overlap, depth, barrier


@pytest.mark.parametrize("engine", ["metropolis", "rejection_free", "rg"])
def test_engines_give_the_valley_observables_of_their_positions(engine):
    ls = landscape.sinai(80, seed=4)
    scene = Scene(landscape=ls, walkers=50, protocol=Tapping(temperature=0.8, taps=20_000, steps_per_tap=2),
                  samples=6, seed=3, observables=VALLEY_OBS)
    ds = montecarlo.run(scene, engine=engine)
    gammas = rg.scale(0.8, ds.step.values)
    np.testing.assert_array_equal(ds.valley_scale, gammas)
    overlap, depth, barrier = _definition(ls, ds.positions.values, gammas)
    np.testing.assert_array_equal(ds.valley_overlap, overlap)  # NaN below the diagonal, 1 on it
    np.testing.assert_array_equal(np.diag(ds.valley_overlap), 1.0)
    np.testing.assert_array_equal(ds.valley_depth, depth)
    np.testing.assert_array_equal(ds.valley_barrier, barrier)
    np.testing.assert_array_equal(ds.valley_depth_mean, depth.mean(axis=1))
    np.testing.assert_array_equal(ds.valley_barrier_mean, barrier.mean(axis=1))
    assert ds.attrs["valley_log_t0"] == rg.DEFAULT_LOG_T0
    assert ds.valley_overlap.attrs["units"] == "1" and "5/3" in ds.valley_overlap.attrs["formula"]
    for name in ("valley_scale", "valley_depth", "valley_barrier", "valley_depth_mean", "valley_barrier_mean"):
        assert ds[name].attrs["units"] == landscape.ENERGY_UNITS and ds[name].attrs["long_name"]


def test_rg_valleys_follow_its_log_t0():
    scene = Scene(landscape=landscape.sinai(500, seed=1), walkers=20, protocol=Tapping(temperature=0.5, taps=10**6),
                  samples=[10**3, 10**6], seed=1, observables=("valley_overlap",))
    ds = montecarlo.run(scene, engine="rg", log_t0=2.0)
    assert ds.attrs["valley_log_t0"] == ds.attrs["rg_log_t0"] == 2.0
    np.testing.assert_allclose(ds.valley_scale, 0.5 * (np.log([1e3, 1e6]) - 2.0))


def test_on_a_ring_going_round_leaves_the_valley():
    # one valley at the last sample's scale: walkers that went round are in another copy
    ls = landscape.sinai(12, seed=1, boundary="periodic", step=0.3)
    scene = Scene(landscape=ls, walkers=200, protocol=Tapping(temperature=1.0, taps=3000), samples=[0, 3000],
                  seed=2, observables=("valley_overlap", "msd"))
    ds = montecarlo.run(scene, engine="metropolis")
    v = next(rg.valleys(ls, [1e9]))
    assert v.bottom.size == 1 and ds.valley_overlap.values[0, 1] < 1.0  # walkers have left the tap-0 valley
    late = montecarlo.run(scene.replace(samples=[2000, 3000]), engine="metropolis")
    assert rg.scale(1.0, [2000])[0] > ls.energy.max() - ls.energy.min()  # one valley from tap 2000 on
    assert 0 < late.valley_overlap.values[0, 1] < 1  # site-wise it would be 1: unwrapped, winding counts


def test_rg_walkers_keep_their_valley_by_the_aging_law():
    """At the RG's bottoms Pi(t', t) is the chance that the Gamma(t) bottom is still the
    Gamma(t') one (a Gamma(t')-valley holds one Gamma(t')-minimum): Pi(h) of Fisher, Le
    Doussal and Monthus with the lattice's Gamma_eff = Gamma + 1.165 step (test_rg.py)."""
    ls = landscape.sinai(10**6, seed=5)
    temperature, gammas = 2.0, np.array([15.0, 22.5, 30.0, 45.0])  # T = 2: Gamma = 45 within 2^63 steps
    taps = np.round(np.exp(gammas / temperature + rg.DEFAULT_LOG_T0)).astype(np.int64)
    ds = montecarlo.run(Scene(landscape=ls, walkers=20_000, protocol=Tapping(temperature=temperature,
                                                                           taps=int(taps[-1])),
                              samples=taps.tolist(), seed=1, observables=VALLEY_OBS), engine="rg")
    g = ds.valley_scale.values
    n_eff = np.unique(ds.positions.values[0]).size  # walkers in one valley are correlated: count valleys
    for i in (1, 2, 3):
        h_eff = (g[i] + 2 * 0.5826) / (g[0] + 2 * 0.5826)
        law = float(rg.aging_law(h_eff))
        assert abs(ds.valley_overlap.values[0, i] - law) < 5 * np.sqrt(law * (1 - law) / n_eff), (h_eff, law)


def test_rg_depth_reached_from_a_uniform_start():
    """V(start) - V(bottom) = valley_depth - (v_mean - V(start)): its mean is (4/3) Gamma
    + 0.98 step on the lattice (test_rg.py) and w = W / Gamma exceeds 1 with chance
    2 - 4/e (the density 2 (e - 2) e^-w beyond 1)."""
    ls = landscape.sinai(10**6, seed=6)
    gamma = 20.0
    tap = int(round(np.exp(gamma + rg.DEFAULT_LOG_T0)))
    ds = montecarlo.run(Scene(landscape=ls, walkers=50_000, protocol=Tapping(temperature=1.0, taps=tap),
                              samples=[0, tap], seed=2, observables=("valleys", "positions")), engine="rg")
    start = ls.energy[ds.positions.values[0]]
    w = (ds.valley_depth.values[1] - (ls.v_mean - start)) / gamma
    n_eff = np.unique(ds.positions.values[1]).size
    # w has standard deviation 1.03 (from its density); starts in one valley are correlated: count valleys
    assert abs(w.mean() * gamma - (4 / 3 * gamma + 0.98)) < 5 * 1.03 * gamma / np.sqrt(n_eff)
    p = 2 - 4 / np.e
    assert abs(np.mean(w - 0.98 / gamma > 1) - p) < 5 * np.sqrt(p * (1 - p) / n_eff)


@pytest.mark.parametrize("boundary", ["reflecting", "periodic"])
@pytest.mark.parametrize("n_sites, walkers, observables", [(500_000, 1000, ("valleys",)),  # the valleys dominate
                                                           (10_000, 50_000, ("valley_overlap", "valleys")),
                                                           (10_000, 50_000, ("valley_overlap",))])
@pytest.mark.parametrize("engine", ["metropolis", "rejection_free", "rg"])
def test_memory_estimate_within_35_percent_of_the_traced_peak(engine, n_sites, walkers, observables, boundary):
    # as in test_engines.py (measured 0.96 .. 1.32, the rest of the margin for other seeds)
    ls = landscape.sinai(n_sites, seed=2, boundary=boundary)
    taps = 10**6 if engine == "rg" else 20
    scene = Scene(landscape=ls, walkers=walkers, protocol=Tapping(temperature=1.0, taps=taps),
                  observables=observables, samples=12, seed=1)
    peak, _ = traced_peak(scene, engine, scene.replace(landscape=landscape.sinai(50, seed=2, boundary=boundary),
                                                       walkers=10))
    estimate = ENGINES[engine].memory(scene)
    assert abs(estimate / peak - 1) < 0.35, f"estimate {estimate / 1e6:.1f} MB, traced peak {peak / 1e6:.1f} MB"


@pytest.mark.parametrize("observable", ["valley_overlap", "valleys"])
def test_scene_refuses_valleys_where_they_are_undefined(observable):
    ls = landscape.sinai(100, seed=1)
    with pytest.raises(ValueError, match=f"observables: '{observable}' needs a protocol with one temperature "
                                         "stage.*got 2 stages"):
        Scene(landscape=ls, walkers=5, observables=(observable,),
              protocol=montecarlo.Jump(temperature_before=1.0, temperature_after=2.0, taps_before=5, taps_after=5))
    with pytest.raises(ValueError, match=f"observables: '{observable}' needs a landscape with no equal "
                                         "neighbouring energies.*sites 1 and 2 have energy 1.0"):
        Scene(landscape=Landscape(energy=[0.0, 1.0, 1.0, 0.5]), walkers=5, observables=(observable,),
              protocol=Tapping(temperature=1.0, taps=10))
    if observable == "valley_overlap":  # a two-time joint distribution: the exact engine has only marginals
        with pytest.raises(ValueError, match="engine 'exact' returns ensemble means only"):
            montecarlo.run(Scene(landscape=ls, walkers=5, observables=(observable,),
                                 protocol=Tapping(temperature=1.0, taps=10)), engine="exact")


def test_exact_valley_means_agree_with_metropolis_walkers():
    # The exact engine averages depth and barrier over the site distribution; Metropolis over
    # 4000 walkers. They agree within 5 standard errors of the walkers' mean (std / sqrt(W);
    # the walkers are independent, so a false failure has odds below 1e-6 per sample).
    scene = Scene(landscape=landscape.sinai(400, seed=2), walkers=4000, seed=3, samples=[0, 30, 300, 3000],
                  observables=("valleys",), protocol=Tapping(temperature=1.0, taps=3000))
    exact = montecarlo.run(scene, engine="exact")
    sampled = montecarlo.run(scene, engine="metropolis")
    np.testing.assert_array_equal(exact.valley_scale, sampled.valley_scale)
    for name in ("valley_depth", "valley_barrier"):
        se = sampled[name].std("walker") / np.sqrt(scene.walkers)
        assert np.all(np.abs(exact[f"{name}_mean"] - sampled[f"{name}_mean"]) <= 5 * se + 1e-12), name
    assert "valley_depth" not in exact  # no walkers: the means only


# Metropolis against the laws: 4 Sinai landscapes of 2e5 sites (Gamma_eq ~ 360 >> 10), 2000
# walkers each from a uniform start, T = step = 1, samples at Gamma = 2 .. 10 (t = e^(Gamma + 4)
# up to 1.2e6 steps); about 45 s on 2 cores.
AGING_LANDSCAPES, AGING_SITES, AGING_WALKERS = 4, 200_000, 2000
AGING_GAMMAS = np.arange(2.0, 11.0)


def metropolis_valleys():
    """Per landscape, the valley overlap (tap_w, tap) and V(start) - V(bottom) per walker
    (tap, walker), and the sample scales."""
    taps = np.round(np.exp(AGING_GAMMAS + rg.DEFAULT_LOG_T0)).astype(np.int64).tolist()
    overlaps, depths = [], []
    for r in range(AGING_LANDSCAPES):
        ls = landscape.sinai(AGING_SITES, seed=100 + r)
        ds = montecarlo.run(Scene(landscape=ls, walkers=AGING_WALKERS, protocol=Tapping(temperature=1.0,
                                                                                      taps=taps[-1]),
                                  samples=[0] + taps, seed=7 + r, observables=VALLEY_OBS),
                            engine="metropolis", progress=False)
        overlaps.append(ds.valley_overlap.values[1:, 1:])
        start = ls.energy[ds.positions.values[0]]
        depths.append(ds.valley_depth.values[1:] - (ls.v_mean - start))
    return np.array(overlaps), np.concatenate(depths, axis=1), ds.valley_scale.values[1:]


def metropolis_aging_table():
    """The measured table: h = Gamma / Gamma', h_eff, Pi +- its binomial standard error
    (walkers x landscapes), the law at h and at h_eff."""
    overlaps, _, g = metropolis_valleys()
    pi, n = overlaps.mean(axis=0), AGING_LANDSCAPES * AGING_WALKERS
    rows = ["Gamma'  Gamma      h  h_eff  Pi (Metropolis)   law(h)  law(h_eff)"]
    for j in range(g.size):
        for i in range(j + 1, g.size):
            h, h_eff = g[i] / g[j], (g[i] + 2 * 0.5826) / (g[j] + 2 * 0.5826)
            se = np.sqrt(pi[j, i] * (1 - pi[j, i]) / n)
            law, law_eff = float(rg.aging_law(h)), float(rg.aging_law(h_eff))
            rows.append(f"{g[j]:6.1f} {g[i]:6.1f} {h:6.3f} {h_eff:6.3f}  {pi[j, i]:.4f} +- {se:.4f}  "
                        f"{law:.4f}  {law_eff:.4f}")
    return "\n".join(rows)


@pytest.fixture(scope="module")
def sampled():
    return metropolis_valleys()


@pytest.mark.slow
def test_metropolis_walkers_keep_their_valley_by_the_aging_law(sampled):
    """Pi(h_eff) of Fisher, Le Doussal and Monthus, h_eff = (Gamma + 1.165) / (Gamma' + 1.165)
    the lattice's (test_rg.py). Tolerance: 5 binomial standard errors over walkers x
    landscapes plus a systematic allowance of 0.05. Basis: measured with these seeds, Pi
    exceeds the law by 0.025 to 0.043 at every pair with Gamma' = 4 .. 9, with no clear
    trend in Gamma' or h (Gamma' = 2, 3 are left out: not >> step, T): the law is
    asymptotic, and a Metropolis walker is spread thermally about its bottom, not on it."""
    overlaps, _, g = sampled
    pi, n = overlaps.mean(axis=0), AGING_LANDSCAPES * AGING_WALKERS
    for j in np.flatnonzero(g >= 4.0):
        for i in range(j + 1, g.size):
            h_eff = (g[i] + 2 * 0.5826) / (g[j] + 2 * 0.5826)
            law = float(rg.aging_law(h_eff))
            se = np.sqrt(pi[j, i] * (1 - pi[j, i]) / n)
            assert abs(pi[j, i] - law) < 5 * se + 0.05, (g[j], g[i], pi[j, i], law)


@pytest.mark.slow
def test_metropolis_depth_reached_from_a_uniform_start(sampled):
    """Mean V(start) - V(bottom of the walker's Gamma-valley) against (4/3) Gamma + 0.98 step.
    Tolerance: 5 standard errors over the walkers plus a systematic allowance of 1.0 step.
    Basis: measured with these seeds, Metropolis exceeds it by 0.55 to 0.73 at Gamma = 4 .. 10
    (0.57 at 10; standard errors 0.05 to 0.13 over walkers, about 1.6 times more over the
    3000 valleys that hold the 8000 walkers at Gamma = 10, which the allowance covers):
    walkers that crossed a higher barrier than Gamma sit in deeper valleys."""
    _, depth, g = sampled
    for j in np.flatnonzero(g >= 4.0):
        se = depth[j].std() / np.sqrt(depth.shape[1])
        assert abs(depth[j].mean() - (4 / 3 * g[j] + 0.98)) < 5 * se + 1.0, (g[j], depth[j].mean())
