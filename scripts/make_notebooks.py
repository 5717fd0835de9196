"""Write the users' journeys in notebooks/ as .ipynb files (source of truth: this script).

Run:  python scripts/make_notebooks.py
Each notebook reads the environment variable MESOCOMPACTION_QUICK: when set (as
in CI, ``tests/test_notebooks.py``) the runs are small, so every notebook executes
in well under a minute; unset, the sizes are the full ones. The notebooks hold no
outputs; they run top to bottom from a fresh kernel and write only into their
working directory.
"""

from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

HERE = Path(__file__).resolve().parents[1] / "notebooks"


def md(text):
    return new_markdown_cell(text.strip("\n"))


def code(text):
    return new_code_cell(text.strip("\n"))


SETUP = """
import os
import time
import numpy as np
import matplotlib.pyplot as plt
import numba
import landscape
import montecarlo

QUICK = bool(os.environ.get('MESOCOMPACTION_QUICK'))  # set in CI: small sizes
# On a machine shared with other work two numba threads can be far slower than one: in CI, one.
numba.set_num_threads(1 if QUICK else numba.config.NUMBA_NUM_THREADS)
"""

NU_EQ = """
def nu_eq(ls, temperature):
    \"\"\"Equilibrium density: the mean energy of Boltzmann's p(x) ~ exp(-V(x)/T), mapped to nu.\"\"\"
    v = np.asarray(ls.energy, dtype=float)
    w = np.exp(-(v - v.min()) / temperature)
    energy = (w * v).sum() / w.sum()
    return 1.0 - (energy - ls.v_min) / (ls.v_mean - ls.v_min)
"""

# --------------------------------------------------------------------------------------
SLOW = [
    md("""
# 1. Slow compaction

A packing under taps is modelled by **walkers** (local configurations of the grains) on a
**random energy landscape**: each tap of amplitude Γ lets every walker explore the landscape
at temperature T = Γ (in landscape energy units) for `steps_per_tap` Monte Carlo steps. The
density is read from the walkers' mean energy E,

ν = 1 − (E − V_min) / (V_mean − V_min),

so ν = 0 for walkers spread uniformly (the loosest packing) and ν = 1 when all of them sit at
the landscape's lowest site. This notebook follows ν against the number of taps: at several
amplitudes, with and without a quench at the end of each tap, against the logarithmic law
of the renormalisation group, out to astronomically long times, and into equilibrium.
"""),
    code(SETUP + """
N_SITES = 5_000 if QUICK else 20_000
WALKERS = 1_000 if QUICK else 10_000
TAPS = 10**4 if QUICK else 10**5
TEMPERATURES = [0.5, 1.0, 2.0]
""" + NU_EQ),
    md("""
## A landscape

A Sinai landscape is a random walk in energy: V[i+1] = V[i] + N(0, step²). Its valleys
nest inside one another at every scale, which is what makes compaction slow: to go deeper a
walker must first climb over a barrier, and deeper valleys are guarded by higher barriers.
"""),
    code("""
ls = landscape.sinai(N_SITES, step=1.0, seed=1)
fig, ax = plt.subplots(figsize=(8, 3))
ax.plot(ls.energy, lw=0.5)
ax.axhline(ls.v_mean, color='k', ls='--', lw=0.8, label='V_mean (ν = 0)')
ax.axhline(ls.v_min, color='k', ls=':', lw=0.8, label='V_min (ν = 1)')
ax.set(xlabel='site', ylabel='V [epsilon]', title=f'Sinai landscape, {ls.n_sites} sites'); ax.legend()
print(f'v_mean - v_min = {ls.v_mean - ls.v_min:.1f} epsilon')
"""),
    md("""
## Walkers against the exact curve

The walkers start uniformly (`start='uniform'`, ν ≈ 0). Engine `'metropolis'` moves them step
by step; engine `'exact'` propagates their probability distribution over the sites (the
master equation) instead, so its curve is the average over infinitely many walkers, with no
sampling noise. The Metropolis points differ from it by the finite number of walkers: mostly an
offset, already there at tap 0, set by where the walkers happened to start.
"""),
    code("""
scene = montecarlo.Scene(landscape=ls, walkers=WALKERS, seed=7, samples=40,
                         protocol=montecarlo.Tapping(temperature=1.0, taps=TAPS, steps_per_tap=10))
walkers = montecarlo.run(scene, engine='metropolis', progress=False)
exact = montecarlo.run(scene, engine='exact', progress=False)
fig, ax = plt.subplots()
ax.plot(exact.tap[1:], exact.density[1:], label='exact (master equation)')
ax.plot(walkers.tap[1:], walkers.density[1:], '.', label=f'metropolis, {WALKERS} walkers')
ax.set(xscale='log', xlabel='taps', ylabel='density ν [1]', title='T = 1, 10 steps per tap'); ax.legend()
print('density at tap 0 (walkers, exact):', float(walkers.density[0]), float(exact.density[0]))
"""),
    md("""
## Several amplitudes, with and without the quench

In a tapping experiment the packing comes to rest after every tap. `Tapping(..., quench=True)`
models it: each tap ends with a zero-temperature relaxation in which every walker slides down
to the bottom of its local well. The exact engine runs quenched taps through the rest-to-rest
chain (one tap is a sparse Markov matrix over the rest sites, raised to the number of taps),
so even long quenched runs cost little.

A scan over `temperature` returns one Dataset over (temperature, tap).
"""),
    code("""
free_taps = montecarlo.scan(scene, temperature=TEMPERATURES, engine='exact', workers=1, progress=False)
quench_scene = scene.replace(protocol=montecarlo.Tapping(temperature=1.0, taps=TAPS, steps_per_tap=10, quench=True))
quenched = montecarlo.scan(quench_scene, temperature=TEMPERATURES, engine='exact', workers=1, progress=False)
fig, ax = plt.subplots()
for i, T in enumerate(TEMPERATURES):
    c = f'C{i}'
    a = free_taps.sel(temperature=T); q = quenched.sel(temperature=T)
    ax.plot(a.tap[1:], a.density[1:], color=c, label=f'T = {T}')
    ax.plot(q.tap[1:], q.density[1:], color=c, ls='--', label=f'T = {T}, quenched')
ax.set(xscale='log', xlabel='taps', ylabel='density ν [1]'); ax.legend(fontsize=8);
"""),
    md("""
The quench does two things. At first it lifts the density (a walker at rest sits at the bottom of
its well, without the thermal excursion up its walls), but it slows the compaction: every tap
starts again from the bottom of a well, so a walker must cross a barrier within the 10 steps of
one tap, where without the quench a climb can go on over several taps. At the higher amplitudes
the quenched curves fall below the free ones after a few hundred taps.

## The logarithmic law

The renormalisation group (Fisher, Le Doussal and Monthus) says that after t steps every walker
sits at the bottom of its valley at scale Γ = T ln(t/t0): it has gone down, on average,
(4/3) Γ below where it started. From a uniform start this gives

ν(t) ≈ (4/3) T / (V_mean − V_min) · ln(t / t0),

a straight line against ln t with a slope proportional to T. Below, the line (with t counted
in steps, t = 10 × taps, and ln t0 = 4, the shift that matches Metropolis at T = step = 1) is
drawn beside each unquenched curve.
"""),
    code("""
span = ls.v_mean - ls.v_min
fig, ax = plt.subplots()
for i, T in enumerate(TEMPERATURES):
    a = free_taps.sel(temperature=T)
    taps = a.tap.values[1:]
    law = 4 / 3 * T / span * (np.log(10 * taps) - 4.0)
    ax.plot(taps, a.density[1:], color=f'C{i}', label=f'T = {T}')
    ax.plot(taps, np.clip(law, 0, None), color=f'C{i}', ls=':', lw=1)
ax.plot([], [], 'k:', label='(4/3) T / (V_mean − V_min) ln(t / t0)')
ax.set(xscale='log', xlabel='taps', ylabel='density ν [1]'); ax.legend(fontsize=8)
slopes = montecarlo.fit.loglinear(free_taps.density.sel(tap=slice(100, None))).value.sel(parameter='b')
(slopes * span / free_taps.temperature).to_series().rename('slope / (T / (v_mean - v_min)), law: 4/3')
"""),
    md("""
Compare the slopes (printed above, divided by T / (V_mean − V_min): the law says 4/3), not the
offsets: the shift t0 = e^4 was measured at T = step = 1 and differs at other temperatures. The law
is asymptotic (step, T ≪ Γ ≪ Γ_eq), and on one landscape the slope also scatters by tens of percent
at these times, from one landscape to the next: the valleys that set it are few (try another
`seed`); the law is for the average. docs/model.md records Metropolis at T = 1 about 7 % below it
over 1e4..1e7 steps.

## Astronomically long times: exact and RG

The exact engine's cost does not grow with the number of steps (it evaluates the matrix power
by a contour integral), and the RG engine puts every walker directly at the bottom of its
valley at Γ = T ln(t/t0), at a cost independent of t. Both reach 10^17 taps (10^18 steps) in a fraction of a
second; Metropolis is shown where it can go.
"""),
    code("""
far = scene.replace(protocol=montecarlo.Tapping(temperature=1.0, taps=10**17, steps_per_tap=10), samples=60)
t0 = time.perf_counter(); ex_far = montecarlo.run(far, engine='exact', progress=False); t_exact = time.perf_counter() - t0
t0 = time.perf_counter(); rg_far = montecarlo.run(far, engine='rg', progress=False); t_rg = time.perf_counter() - t0
fig, ax = plt.subplots()
ax.plot(ex_far.tap[1:], ex_far.density[1:], label=f'exact ({t_exact:.2f} s)')
ax.plot(rg_far.tap[1:], rg_far.density[1:], '--', label=f'rg, {WALKERS} walkers ({t_rg:.2f} s)')
ax.plot(walkers.tap[1:], walkers.density[1:], '.', label='metropolis')
ax.axhline(nu_eq(ls, 1.0), color='k', lw=0.5, label='ν_eq(T = 1), Boltzmann')
ax.set(xscale='log', xlabel='taps', ylabel='density ν [1]', title='T = 1'); ax.legend()
print(f'Gamma_eq ~ 0.81 sqrt(n_sites) = {0.81 * np.sqrt(ls.n_sites):.0f} epsilon')
"""),
    md("""
The RG is asymptotic, yet it follows the exact curve over 17 decades. The steps of the curves are
the walkers finding, one after another, the rare deeper valleys of this landscape; the plateaus are
the long waits between them. At the end the curves approach ν_eq(T = 1) (the line), Boltzmann's
equilibrium of this finite landscape, which takes of order exp(Γ_eq / T) steps with
Γ_eq ≈ 0.81 step √n_sites on average (printed above; one landscape's deepest barrier may be lower).

## Why curves at different amplitudes cross

At long times the site distribution is Boltzmann's, p(x) ∝ exp(−V(x)/T), whose mean energy gives
the equilibrium density ν_eq(T). A hot tap compacts faster (the slope grows with T, barriers are
crossed sooner) but rests looser (ν_eq falls as T rises: hot walkers spend time up the valley
walls). Equilibrium takes t ~ exp(Γ_eq/T) steps with Γ_eq ≈ 0.81 step √n_sites, so on a small
landscape (200 sites, Γ_eq ≈ 11) every amplitude reaches it, and the curves cross.
"""),
    code("""
small = landscape.sinai(200, step=1.0, seed=5)
cross = montecarlo.scan(montecarlo.Scene(landscape=small, walkers=WALKERS, seed=1, samples=60,
                                         protocol=montecarlo.Tapping(temperature=1.0, taps=10**12)),
                        temperature=TEMPERATURES, engine='exact', workers=1, progress=False)
fig, ax = plt.subplots()
for i, T in enumerate(TEMPERATURES):
    c = cross.sel(temperature=T)
    ax.plot(c.tap[1:], c.density[1:], color=f'C{i}', label=f'T = {T}')
    ax.axhline(nu_eq(small, T), color=f'C{i}', ls='--', lw=0.8)
ax.plot([], [], 'k--', lw=0.8, label='ν_eq(T), Boltzmann')
ax.set(xscale='log', xlabel='taps', ylabel='density ν [1]', title='200 sites: compaction into equilibrium')
ax.legend(fontsize=8)
{T: round(nu_eq(small, T), 4) for T in TEMPERATURES}
"""),
]

# --------------------------------------------------------------------------------------
SCANS = [
    md("""
# 2. Scans and annealing

Where does a packing end up after a fixed number of taps, as a function of the amplitude? This
notebook scans the temperature (with a store that lets an interrupted scan resume), compares
the final density with the equilibrium density of the landscape, anneals a small landscape up
and down in amplitude to show the irreversible and reversible branches of Nowak et al. (1998),
and shows the memory effect after a sudden change of amplitude (Josserand et al. 2000).
"""),
    code(SETUP + """
import shutil
from pathlib import Path

WALKERS = 300 if QUICK else 2_000
TAPS = 10**4 if QUICK else 10**5
TEMPERATURES = np.round(np.geomspace(0.2, 5.0, 12), 3)
""" + NU_EQ),
    md("""
## A scan with a store

`montecarlo.scan(scene, temperature=[...], store=path)` runs every point and saves each one as
it finishes (here in the notebook's working directory: the file `scan_store.nc` and the folder
`scan_store.nc.parts/`, one file per finished point). Each point's seed derives from the
scene's seed and the point's values, so the result does not depend on the order or the
number of worker processes. Running the same call again loads the finished points instead
of computing them: after an interruption only the missing points run.
"""),
    code("""
ls = landscape.sinai(200, step=1.0, seed=2)
scene = montecarlo.Scene(landscape=ls, walkers=WALKERS, seed=11, samples=20,
                         protocol=montecarlo.Tapping(temperature=1.0, taps=TAPS))
store = Path('scan_store.nc')
for old in (store, Path('scan_store.nc.parts')):   # start afresh: a store left by an earlier run would load
    shutil.rmtree(old) if old.is_dir() else old.unlink(missing_ok=True)
t0 = time.perf_counter()
first = montecarlo.scan(scene, temperature=TEMPERATURES, store=store, workers=1, progress=False)
t_first = time.perf_counter() - t0
t0 = time.perf_counter()
again = montecarlo.scan(scene, temperature=TEMPERATURES, store=store, workers=1, progress=False)
t_again = time.perf_counter() - t0
print(f'first scan: {t_first:.2f} s; the same call again (every point loaded from the store): {t_again:.2f} s')
print('identical:', bool((first.density == again.density).all()))
"""),
    md("""
## Final density against the amplitude, and equilibrium

The equilibrium density ν_eq(T) follows from the landscape alone: Boltzmann's distribution
p(x) ∝ exp(−V(x)/T) and its mean energy. It falls as T rises. After a finite number of taps the
hot points have reached it; the cold ones have not (equilibrium takes t ~ exp(Γ_eq/T) steps, with
Γ_eq ≈ 0.81 √n_sites ≈ 11 on these 200 sites: about 300 steps at T = 2, 10^5 at T = 1, 10^10 at
T = 0.5), and below the temperature at which exp(Γ_eq/T) passes the number of taps their
density falls as T falls. In between lies the amplitude that packs best in the time given.
"""),
    code("""
final = first.density.isel(tap=-1)
temps = np.geomspace(0.1, 6, 200)
fig, ax = plt.subplots()
ax.plot(final.temperature, final, 'o-', label=f'after {TAPS} taps ({WALKERS} walkers)')
ax.plot(temps, [nu_eq(ls, T) for T in temps], 'k--', label='ν_eq(T), Boltzmann')
ax.set(xscale='log', xlabel='temperature T [epsilon]', ylabel='density ν [1]'); ax.legend()
print(f"best amplitude in {TAPS} taps: T = {float(final.idxmax('temperature')):.3g}")
"""),
    md("""
## Annealing: irreversible and reversible branches

`Annealing(temperatures, taps_per_temperature, cycles)` ramps the amplitude up through the
temperatures and back down, `cycles` times, sampling the end of every stage. Nowak et al. saw
an *irreversible* branch (from a loose start, the first ramp up) and a *reversible* one (every
later ramp, up or down, retraces the same curve, the steady density falling as the amplitude
rises).

Both show only on a suitable time scale. The landscape must be small enough that the hot
stages reach equilibrium within a stage: with 100 sites Γ_eq ≈ 0.81 √100 ≈ 8, so at T ≥ 1
equilibrium takes exp(8/T) ≲ 3000 steps, less than the 10^4 taps of a stage, while at T = 0.3
it would take 10^11. So the first ramp up from ν = 0 compacts irreversibly at the cold stages,
the hot stages equilibrate and forget it, and the ramp down follows ν_eq(T) until the cold
stages fall out of equilibrium and freeze. The exact engine makes this noise-free and its cost
does not depend on the taps per stage.
"""),
    code("""
tiny = landscape.sinai(100, step=1.0, seed=3)
ramp = montecarlo.Annealing(temperatures=[0.3, 0.5, 0.8, 1.2, 2.0, 3.0], taps_per_temperature=10_000, cycles=2)
ann = montecarlo.run(montecarlo.Scene(landscape=tiny, walkers=1_000, protocol=ramp, seed=3),
                     engine='exact', progress=False)
fig, ax = plt.subplots()
for cycle, marker in ((1, 'o'), (2, 's')):
    for branch, ls_ in (('up', '-'), ('down', '--')):
        sel = ann.where((ann.cycle == cycle) & (ann.branch == branch) & (ann.tap > 0), drop=True)
        ax.plot(sel.temperature, sel.density, marker=marker, ls=ls_, label=f'cycle {cycle}, {branch}')
temps = np.geomspace(0.25, 3.5, 100)
ax.plot(temps, [nu_eq(tiny, T) for T in temps], 'k:', label='ν_eq(T)')
ax.set(xlabel='temperature T [epsilon]', ylabel='density ν [1] at the end of the stage',
       title='100 sites, 10^4 taps per stage'); ax.legend(fontsize=8);
"""),
    md("""
The first ramp up (cycle 1, up) starts at ν = 0 and climbs: the irreversible branch. The ramp down
and the whole of cycle 2 lie on one curve, the reversible branch, which follows ν_eq(T) at the hot
end and bends below it at the cold end, where 10^4 taps are too few to equilibrate (cycle 1 down
lies under cycle 2 down).

## Memory: a sudden change of amplitude

After a jump of the amplitude the short-time response runs against the long-time trend
(Josserand et al. 2000). Jump up from T = 0.5 to T = 1: the density first *falls* (the walkers
climb the walls of their valleys, the thermal part of the energy grows at once), then compaction
resumes, faster than before, since the hotter walkers cross higher barriers. Jump down from 2
to 1: the density first rises at once (the walkers drop to the bottoms of their wells), then
compaction goes on more slowly. A packing tapped at T = 1 from the start is the
reference: the two histories do not join it at once, they remember where they came from.
"""),
    code("""
mid = landscape.sinai(2_000, step=1.0, seed=4)
base = montecarlo.Scene(landscape=mid, walkers=1_000, seed=5,
                        protocol=montecarlo.Tapping(temperature=1.0, taps=2 * TAPS))
fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4))
for before, c in ((0.5, 'C0'), (2.0, 'C1')):
    jump = montecarlo.Jump(temperature_before=before, temperature_after=1.0, taps_before=TAPS, taps_after=TAPS)
    ds = montecarlo.run(base.replace(protocol=jump), engine='exact', progress=False)
    ax.plot(ds.tap[1:], ds.density[1:], '.-', color=c, ms=3, label=f'T = {before} then 1')
    after = ds.sel(tap=slice(TAPS, None))
    ax2.plot(after.tap - TAPS, after.density - after.density[0], '.-', color=c, ms=3, label=f'T = {before} then 1')
ref = montecarlo.run(base.replace(samples=60), engine='exact', progress=False)
ax.plot(ref.tap[1:], ref.density[1:], 'k', lw=1, label='T = 1 throughout')
ax.axvline(TAPS, color='k', lw=0.5)
ax.set(xscale='log', xlabel='taps', ylabel='density ν [1]'); ax.legend(fontsize=8)
ax2.axhline(0, color='k', lw=0.5)
ax2.set(xscale='symlog', xlim=(0, TAPS), xlabel='taps since the jump', ylabel='ν − ν at the jump',
        title='the response');
"""),
]

# --------------------------------------------------------------------------------------
FITTING = [
    md("""
# 3. Fitting data

Experiments report a packing fraction ρ against taps. This notebook fits the compaction laws
of the literature to the shipped experiment-like series, ranks them, fits the landscape model
itself (and asks which of its parameters the data determine), and finally fits a CSV file of
your own.

The shipped series are **synthetic**: generated by `scripts/make_datasets.py` from Knight's law
plus Gaussian noise over the experimental ranges (their attrs say how).
"""),
    code(SETUP + """
from montecarlo import datasets, fit

knight = datasets.load_knight()
knight
"""),
    md("""
## Three laws

- Knight et al. (1995): ρ(t) = ρ_f − Δρ_∞ / [1 + B ln(1 + t/τ)]
- KWW, Philippe and Bideau (2002): ρ(n) = ρ_∞ − (ρ_∞ − ρ_0) exp[−(n/τ)^β]
- log-linear: ρ(t) = a + b ln t

Each fit runs along `tap` for every amplitude at once, with the noise level as `sigma`. A fit
that fails or leaves a parameter at a bound says so in `converged` and `reason`.
"""),
    code("""
sigma = float(knight.noise_sd)
laws = {'knight': fit.knight(knight.density, sigma=sigma),
        'kww': fit.kww(knight.density, sigma=sigma),
        'loglinear': fit.loglinear(knight.density.sel(tap=slice(1, None)), sigma=sigma)}
amplitudes = knight.tap_amplitude.values[::2]
fig, axes = plt.subplots(1, len(amplitudes), figsize=(12, 3.5), sharey=True)
for ax, a in zip(axes, amplitudes):
    d = knight.density.sel(tap_amplitude=a)
    ax.errorbar(d.tap[1:], d[1:], yerr=sigma, fmt='.', color='0.5', ms=3, label='data ± noise_sd')
    for name, r in laws.items():
        f = r.fitted.sel(tap_amplitude=a)
        ax.plot(f.tap[f.tap > 0], f[f.tap > 0], label=name)
    ax.set(xscale='log', xlabel='taps', title=f'Γ = {a:g}')
axes[0].set_ylabel('packing fraction ρ'); axes[0].legend(fontsize=8)
r = laws['knight']
table = r.value.to_pandas().round(4).astype(str) + ' ± ' + r.stderr.to_pandas().round(4).astype(str)
table['converged'] = r.converged.to_pandas()
table
"""),
    code("""
{name: r.reason.to_pandas().to_dict() for name, r in laws.items() if not bool(r.converged.all())}
"""),
    md("""
## Ranking the laws, and the model among them

`fit.compare` fits every law (each curve on its own) and, given a scene, the model (all curves at
once) to the same points, and ranks them by AIC = χ² + 2k (k the free parameters, counted for every
curve). The model here: a Sinai landscape of 1000 sites and a temperature that follows the
tap amplitude as a power law, T = temperature_ref (Γ / Γ_ref)^temperature_exponent
(`temperature_map='power'`), with the density map ρ = rho_loose + (rho_dense − rho_loose) ν fitted too.
"""),
    code("""
scene = montecarlo.Scene(landscape=landscape.sinai(100, step=1.0, seed=2), walkers=1_000, seed=1,
                         protocol=montecarlo.Tapping(temperature=1.0, taps=1))
free = {'temperature_ref': (0.05, 10.0), 'temperature_exponent': (-3.0, 3.0)}
ranking = fit.compare(knight.density, scene, free=free, sigma=sigma, temperature_map='power')
ranking[['chi_square', 'n_parameters', 'aic', 'bic', 'delta_aic', 'aic_rank', 'converged']].to_pandas()
"""),
    md("""
Knight's law generated these data and wins; KWW fails on two curves (ranked last, with an
infinite χ²); the model has four parameters for all six curves against 24 for Knight's law.

## The model itself, and what the data determine

`fit.model` returns the law fits' layout plus an identifiability report. In the logarithmic
regime ν grows as (4/3) T / (V_mean − V_min) ln(t s / t0): the temperature and the map's scale
`rho_dense − rho_loose` enter only through their product, so the data cannot fix both. The fit
does not hide this: a parameter whose standard error (in natural coordinates) exceeds 1 is
reported as NaN with `identifiable = False`, and the combinations the data *do* determine are
listed.
"""),
    code("""
model = fit.model(knight.density, scene, free, sigma=sigma, temperature_map='power', progress=False)
print('converged:', bool(model.converged), '| reason:', str(model.reason.values) or '-')
print('chi^2 =', round(float(model.chi_square), 1), 'on', int(model.degrees_of_freedom), 'degrees of freedom')
report = model[['value', 'stderr', 'best_fit', 'identifiable']].to_pandas()
report
"""),
    code("""
if 'combination' in model:
    combos = model[['combination', 'combination_value', 'combination_stderr']].to_pandas()
else:
    combos = 'every parameter is determined'
combos
"""),
    code("""
fig, ax = plt.subplots()
for i, a in enumerate(knight.tap_amplitude.values):
    d = knight.density.sel(tap_amplitude=a)
    ax.errorbar(d.tap[1:], d[1:], yerr=sigma, fmt='.', color=f'C{i}', ms=2)
    f = model.fitted.sel(tap_amplitude=a)
    ax.plot(f.tap[1:], f[1:], color=f'C{i}', label=f'Γ = {a:g}, T = {float(model.model_temperature[i]):.2f}')
ax.set(xscale='log', xlabel='taps', ylabel='packing fraction ρ', title='the model, all amplitudes at once')
ax.legend(fontsize=7);
"""),
    md("""
Knight's law generated these data, and it wins by far. The model runs on a small landscape here
(100 sites, which equilibrates within the data's taps at the warmer temperatures, so its curves can
level off like Knight's; 200 to 1000 sites were tried and fit worse). Every parameter is
determined: the temperature falls as the amplitude rises (an exponent of about −1.2, T from about
1.2 at Γ = 1.4 to 0.2 at Γ = 6.8), and the map spans ρ ≈ 0.592 to 0.665. Yet the model misses the
data by far (χ² ≈ 5700 on 284 degrees of freedom, against 227 for Knight's law with its 24
parameters): one landscape with one step per tap does not reproduce these curves, and the
information criteria say so.

## Your own data: a CSV file

`fit.read_series` reads a CSV with a header: the time column (taps, integers ≥ 0), the measured
value, optionally its standard error and a curve column. Here we write one in the notebook's
working directory, one series of 8 points between 100 and 10^4 taps as a user would bring it. So
that we can check what the fit recovers, the values are made from the model itself (T = 0.5, 10
steps per tap, ρ = 0.58 + 0.1 ν, noise 3e-4) on a 2000-site landscape; in practice they are your
measurements.
"""),
    code("""
user_scene = montecarlo.Scene(landscape=landscape.sinai(2_000, seed=3), walkers=1_000, seed=1,
                              protocol=montecarlo.Tapping(temperature=0.5, taps=10**4, steps_per_tap=10))
taps = np.unique(np.geomspace(100, 1e4, 8).round().astype(int))
nu = montecarlo.run(user_scene.replace(samples=list(taps)), engine='exact', progress=False).density
rho = 0.58 + 0.1 * nu.sel(tap=taps).values + np.random.default_rng(1).normal(0, 3e-4, taps.size)
with open('my_series.csv', 'w') as f:
    f.write('tap,rho,err\\n')
    for t, r in zip(taps, rho):
        f.write(f'{t},{r:.5f},0.0003\\n')
print(open('my_series.csv').read())
series = fit.read_series('my_series.csv', time='tap', value='rho', stderr='err')
series
"""),
    md("""
First with the temperature *and* the steps per tap free. Over this stretch the curve is in the
logarithmic regime, ν ≈ (4/3) T / (V_mean − V_min) ln(t s / t0): many pairs (T, s) give the same
curve, and the report says which parameter is undetermined and what the data fix instead.
"""),
    code("""
both = fit.model(series.rho, user_scene, {'temperature': (0.05, 5.0), 'steps_per_tap': (1, 1000)},
                 sigma=series.stderr, candidates=4, progress=False)
print('converged:', bool(both.converged), '| reason:', str(both.reason.values))
both[['value', 'stderr', 'best_fit', 'identifiable']].to_pandas()
"""),
    code("""
both[['combination', 'combination_value', 'combination_stderr']].to_pandas() if 'combination' in both else 'all determined'
"""),
    md("""
With the steps per tap known (held at the scene's 10), the temperature is determined and should
come back within its error of the 0.5 the series was made with:
"""),
    code("""
one = fit.model(series.rho, user_scene, {'temperature': (0.05, 5.0)}, sigma=series.stderr, progress=False)
fig, ax = plt.subplots()
ax.errorbar(series.tap, series.rho, yerr=series.stderr, fmt='o', label='my_series.csv')
ax.plot(one.fitted.tap, one.fitted, label='model, T free')
ax.plot(both.fitted.tap, both.fitted, '--', label='model, T and steps per tap free')
ax.set(xscale='log', xlabel='taps', ylabel='ρ'); ax.legend()
print('converged:', bool(one.converged), '| reduced chi^2:', round(float(one.reduced_chi_square), 2))
one[['value', 'stderr', 'identifiable']].to_pandas()
"""),
]

# --------------------------------------------------------------------------------------
DEM = [
    md("""
# 4. The DEM and its jamming-point history

The compact DEM (`dem_link`) simulates soft frictionless spheres in a periodic box. Cyclic
isotropic over-compression plays the role of tapping: each cycle compresses the packing to
φ_max and unloads it, and the **jamming point** φ_J of the unloading (where the reduced pressure
p* falls below 1e-5) rises slowly with the cycle, like the density under taps. This notebook
runs a small DEM job, then reads the shipped history (500 spheres, 3 packings, 4 amplitudes,
30 cycles), fits it with the stretched exponential and with the calibrated landscape model,
predicts a held-out amplitude, and compares shear in the DEM with heating in the model.
"""),
    code(SETUP + """
import dem_link
N_SPHERES = 150 if QUICK else 500
CYCLES = 2 if QUICK else 10
"""),
    md("""
## A small DEM run

`random_packing` places polydisperse spheres (radii uniform in [r_min, 3 r_min]) at a low volume
fraction, `prepare` compresses them quickly to φ = 0.62 and relaxes, and `run` follows a
`CyclicCompression` (loading fast, unloading slower: φ_J is read on the unloading and depends on
its rate). `jamming_points` reads φ_J of every unloading.
"""),
    code("""
packing = dem_link.prepare(dem_link.random_packing(n_spheres=N_SPHERES, phi=0.3, seed=1), phi=0.62)
protocol = dem_link.CyclicCompression(phi_min=0.62, phi_max=0.72, cycles=CYCLES,
                                      strain_rate=1e4, unload_strain_rate=2e3)
t0 = time.perf_counter()
res = dem_link.run(packing, protocol, progress=False)
print(f'{N_SPHERES} spheres, {CYCLES} cycles: {time.perf_counter() - t0:.1f} s')
trace = res.trace
hist = dem_link.jamming_points(trace)
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.5))
ax1.semilogy(trace.phi, trace.p_star.where(trace.p_star > 0), lw=0.7)
ax1.axhline(dem_link.P_STAR_THRESHOLD, color='k', ls=':', lw=0.8, label='p* threshold')
ax1.set(xlabel='φ', ylabel='reduced pressure p*', title='loading and unloading'); ax1.legend()
ax2.plot(hist.cycle, hist.phi_J, 'o-')
ax2.set(xlabel='cycle', ylabel='φ_J', title='jamming point of each unloading');
hist[['phi_J', 'coordination_J']].to_pandas()
"""),
    md("""
A single small packing over a couple of cycles is noisy: φ_J of one unloading moves by a few 1e-4
from packing to packing and cycle to cycle, so its trend needs many cycles and several packings,
which is what the shipped reference holds (it took 21 minutes to make). Read φ_J on slow unloadings:
a faster unloading gives a lower φ_J.

## The shipped history

The reference history: φ_J over (φ_max, packing, cycle), and its mean over the three packings with
the standard error of that mean. φ_J rises with the cycle at every amplitude.
"""),
    code("""
ref = dem_link.load_reference()
fig, ax = plt.subplots()
for i, a in enumerate(ref.phi_max.values):
    m = ref.phi_J_mean.sel(phi_max=a); s = ref.phi_J_stderr.sel(phi_max=a)
    ax.errorbar(ref.cycle, m, yerr=s, fmt='.-', color=f'C{i}', ms=3, capsize=2, label=f'φ_max = {a}')
ax.set(xlabel='cycle', ylabel='φ_J (mean ± stderr over 3 packings)', title=f'{int(ref.n_spheres)} spheres')
ax.legend(fontsize=8);
"""),
    md("""
## The model calibrated on the history, against KWW

`dem_link.calibrate` treats a cycle as a tap and φ_J as the model's mapped density
φ_J = rho_loose + (rho_dense − rho_loose) ν, with φ_max setting the temperature through a power law
shared by all amplitudes (4 parameters in all). The stretched exponential (KWW) is fitted to each
amplitude with the seed's shape (β = 0.3; 2 free parameters per amplitude). Both are compared by
χ², AIC and BIC, and each amplitude is predicted from the other three.
"""),
    code("""
t0 = time.perf_counter()
cal = dem_link.calibrate(ref)
print(f'calibrate: {time.perf_counter() - t0:.1f} s')
cal[['chi_square', 'n_parameters', 'aic', 'bic', 'rms_residual', 'converged']].to_pandas()
"""),
    code("""
cal[['value', 'stderr', 'identifiable']].to_pandas()
"""),
    code("""
fig, axes = plt.subplots(1, cal.sizes['phi_max'], figsize=(13, 3.5), sharey=True)
for ax, a in zip(axes, cal.phi_max.values):
    c = cal.sel(phi_max=a)
    ax.errorbar(c.cycle, c.phi_J, yerr=c.phi_J_stderr, fmt='.', color='0.4', ms=3, label='DEM')
    ax.plot(c.cycle, c.model_fitted, label='model (calibrated)')
    ax.plot(c.cycle, c.kww_fitted, label='KWW')
    ax.plot(c.cycle, c.predicted.sel(fit='model'), ':', color='C0', label='model, held out')
    ax.plot(c.cycle, c.predicted.sel(fit='kww'), ':', color='C1', label='KWW, held out')
    ax.set(xlabel='cycle', title=f'φ_max = {a}, T = {float(c.model_temperature):.2f}')
axes[0].set_ylabel('φ_J'); axes[0].legend(fontsize=7)
print(f'AIC margin (KWW - model, positive when the model wins): {float(cal.aic_margin):.1f}')
"""),
    md("""
The held-out prediction: each amplitude predicted from the other three, the model through its
fitted temperature map, KWW with each parameter a straight line in φ_max. The rms error of each,
and the depth and barrier of the valleys the calibrated walkers occupy at the last cycle:
"""),
    code("""
import pandas as pd
pd.DataFrame({'prediction rms, model': cal.prediction_rms.sel(fit='model').to_pandas(),
              'prediction rms, kww': cal.prediction_rms.sel(fit='kww').to_pandas(),
              'valley depth [eps]': cal.valley_depth.to_pandas(),
              'valley barrier [eps]': cal.valley_barrier.to_pandas(),
              'scale Γ [eps]': cal.valley_scale.to_pandas()})
"""),
    md("""
## Shear in the DEM, heating in the model

A packing below its isotropic φ_J jams once sheared enough: the shear-jamming strain ε_SJ(φ) falls as
φ rises, so under shear φ_J falls. The model's counterpart is a jump up in temperature after the
history's cycles. `shear_comparison` sets them side by side: both lower φ_J at once, and it
reports how fast (the strain, or the taps, to half the drop).
"""),
    code("""
shear = dem_link.shear_comparison(cal, ref)
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.5))
ax1.plot(shear.eps_d, shear.dem_phi_J, 'o-'); ax1.set(xlabel='deviatoric strain ε', ylabel='φ_J', title='DEM: shear')
ax2.plot(shear.taps_since_jump, shear.model_phi_J, '.-')
ax2.set(xscale='symlog', xlim=(0, None), xlabel='taps since the jump', ylabel='φ_J (model)', title='model: T doubled')
{k: float(shear[k]) for k in ('dem_drop_sign', 'model_drop_sign', 'dem_half_strain', 'model_half_taps')}
"""),
    md("""
Both drops have the same sign (−1: φ_J falls). The DEM loses half of its drop by a deviatoric strain
of about 0.12; the model loses half of its drop within about one tap of the jump, reaches its lowest
point within some ten taps, and then compacts again, faster than before, at the higher temperature
(the memory effect of notebook 2).
"""),
    md("""
## From particles to a continuum: pressure with a moving jamming point

`dem_link.continuum` states the isotropic pressure model p* = p0 (φ C/φ_c)(−ε_v)[1 − γ_p(−ε_v)],
ε_v = −ln(φ/φ_c), with the coordination C* = c0 + c1 (φ/φ_c − 1)^α of the non-rattlers and the
rattler fraction f_r = f_c exp(−β_r (φ/φ_c − 1)), C = (1 − f_r) C*. Its one state variable is
the jamming point φ_c. Calibrated on cycles 1–5 at φ_max = 0.76, it predicts the other cycles and
the other amplitudes, once with φ_c following the KWW law of the measured φ_J and once with φ_c
held at its first value:
"""),
    code("""
from dem_link import continuum
pred = continuum.isotropic_prediction(ref)
display(pred.relative_rms.to_dataframe().unstack('jamming_point').round(4))
pred.value.to_pandas().round(4)
"""),
    code("""
phi_max, cycles = 0.73, (1, 30)
t = ref.sel(phi_max=phi_max)
fig, ax = plt.subplots(figsize=(6, 4))
for m, colour in zip(cycles, ('C0', 'C3')):
    sel = (t.trace_cycle == m) & (t.trace_stage == 1) & (t.trace_p_star > 1e-5)
    phi, p = t.trace_phi.values[sel], t.trace_p_star.values[sel]
    ax.plot(phi, p, '.', ms=3, color=colour, label=f'DEM, unloading {m}')
    for variant, style in (('moving', '-'), ('fixed', '--')):
        phi_c = continuum.jamming_point_history(ref, phi_max, moving=variant == 'moving')(m)
        k = dict(zip(continuum.ISOTROPIC_CONSTANTS, pred.value.sel(jamming_point=variant).values))
        grid = np.linspace(phi_c, phi.max(), 100)
        ax.plot(grid, continuum.isotropic_laws(grid, phi_c, k)['p_star'], style, color=colour,
                label=f'model, φ_c {variant}')
ax.set(xlabel='φ', ylabel='p*', title=f'held out: φ_max = {phi_max}'); ax.legend(fontsize=7);
"""),
    md("""
With φ_c fixed the model cannot follow the pressure drop from cycle 1 to cycle 30 at the same φ: the
drop is the jamming point moving up. The seed's claim, "well predicted only by adding motion of the
jamming point", holds on our DEM: the held-out pressure errors are two to three times smaller with φ_c
moving (table above).
"""),
    md("""
## The jamming diagram with memory

`continuum.calibrate_jamming_diagram` makes φ_J a state variable of the strain path. Cycles of
over-compression raise it along each amplitude's KWW law, and deviatoric strain lowers it along
the shear law towards φ_SJ. Left: the packings' mean φ_J of the DEM against the diagram's
cycles from the same start. Right: the DEM's shear-jamming strains against the fitted shear law.
Then a path mixes both: 10 cycles at 0.76, a shear of 0.1 in small steps, 10 more cycles.
"""),
    code("""
from dem_link.jamming import shear_jamming_law
d = continuum.calibrate_jamming_diagram(ref)
fig, (ax1, ax2, ax3) = plt.subplots(1, 3, figsize=(13, 3.6))
for a, rho_0 in zip(ref.phi_max.values, d.rho_0):
    line, = ax1.plot(ref.cycle, ref.phi_J_mean.sel(phi_max=a), 'o', ms=3)
    ax1.plot(ref.cycle, d.evolve(rho_0, [('cycle', a)] * 30).phi_J, '-', color=line.get_color(), label=f'φ_max {a}')
ax1.set(xlabel='cycle M', ylabel='φ_J', title='isotropic cycles'); ax1.legend(fontsize=7)
grid = np.linspace(0.615, 0.652, 100)
ax2.errorbar(ref.shear_phi, ref.shear_eps_sj_mean, ref.shear_eps_sj_stderr, fmt='o', label='DEM')
ax2.plot(grid, shear_jamming_law(grid, d.rho_0[0], d.phi_sj, d.eps_0, d.alpha), label=f'law, α = {d.alpha:.2f}')
ax2.set(xlabel='φ', ylabel='ε_SJ', title='shear jamming'); ax2.legend(fontsize=7)
path = [('cycle', 0.76)] * 10 + [('shear', 0.005)] * 20 + [('cycle', 0.76)] * 10
ax3.plot(d.evolve(d.rho_0[2], path).phi_J, '.-')
ax3.set(xlabel='path step', ylabel='φ_J', title='10 cycles, shear 0.1, 10 cycles');
"""),
    md("""
## The anisotropy model on cyclic pure shear

`dem_link.anisotropy` evolves P*, σ*_dev and F_dev incrementally. It is calibrated on monotonic DEM
shears and predicts three cycles of pure shear from their initial state. The fabric's turn after
each reversal is where it fails: the DEM turns about four times more slowly than on the first
loading. The prediction errors are printed above the curves.
"""),
    code("""
from dem_link import anisotropy
cyc = anisotropy.predict_cyclic()
display(cyc.relative_rms.to_pandas().round(3))
fig, axes = plt.subplots(1, 3, figsize=(13, 3.4))
phi0 = float(cyc.cyclic_phi0[-1])
for ax, q in zip(axes, ['p_star', 'sigma_dev', 'F_dev']):
    ax.plot(cyc.dem.sel(cyclic_phi0=phi0, quantity=q), label='DEM (mean of 3 packings)')
    ax.plot(cyc.model.sel(cyclic_phi0=phi0, quantity=q), label='model')
    ax.set(xlabel='sample', title=f'{q}, φ = {phi0}')
axes[0].legend(fontsize=7);
"""),
    md("""
## The Z–fabric plasticity model at constant pressure

`dem_link.plasticity` evolves the coordination number Z and the deviatoric fabric A per unit strain
and gives the stress from them. It is calibrated on frictional DEM simple shears at constant volume
(μ = 0.3, three volume fractions), then predicts a DEM shear at constant pressure that reverses at
γ = 0.4. The stress ratio and Z come out within 22 % and 4 %. The volume change does not: the DEM
dilates on the first loading where the model compacts.
"""),
    code("""
from dem_link import plasticity
cal = plasticity.calibrate_plasticity()
display(cal.value.to_pandas().T.round(4))
rev = plasticity.predict_reversal(calibration=cal)
print({k.removeprefix('relative_rms_'): round(v, 3) for k, v in rev.attrs.items() if k.startswith('relative_rms')})
plasticity.plot_reversal(rev);
"""),
    md("""
## Boundary-condition scenarios

`dem_link.scenarios` puts the moving jamming point, the isotropic pressure law and the anisotropy
law into one state and integrates it along mixed paths: each loading variable is strain- or
stress-controlled, and a held stress solves the law for its strain rate. Each panel sets a scenario
against its DEM run (the isobaric ones with `StressControlled`); the titles give the relative RMS
errors.
"""),
    code("""
from dem_link import scenarios
results = scenarios.compare_scenarios()
scenarios.plot_scenarios(results);
"""),
]

# --------------------------------------------------------------------------------------
SPEED = [
    md("""
# 5. Speed and accuracy

Every engine solves the same chain (docs/model.md): `metropolis` samples it step by step,
`rejection_free` samples it exactly but skips rejected proposals by drawing holding times,
`exact` propagates the probability distribution (no noise), `rg` is the asymptotic
renormalisation (every walker at the bottom of its valley at Γ = T ln(t/t0)). Which one to use
depends on the scene. This notebook times them against their error on one small scene, then asks
`montecarlo.plan(scene, engine='auto')` what it would pick for a few scenes, and why.
"""),
    code(SETUP + """
import pandas as pd

N_SITES = 2_000 if QUICK else 10_000
TAPS = 10**4 if QUICK else 10**5
WALKER_COUNTS = [100, 1_000, 10_000] if QUICK else [100, 1_000, 10_000, 100_000]
"""),
    md("""
## Run time against error

One scene at a warm (T = 1) and a cold (T = 0.05) temperature. The exact engine gives the reference
curve; the error of a sampling engine is the largest deviation of its density from it over the
samples, and falls as 1/√walkers. Each run is timed (best of two) after a first call that compiles
the kernels; in CI (`MESOCOMPACTION_QUICK`) on one numba thread.
"""),
    code("""
ls = landscape.sinai(N_SITES, step=1.0, seed=1)

def timed(scene, engine):
    montecarlo.run(scene.replace(walkers=10), engine=engine, progress=False)   # compile / warm up
    best = np.inf
    for _ in range(2):   # the best of two: the machine may be shared
        t0 = time.perf_counter()
        ds = montecarlo.run(scene, engine=engine, progress=False)
        best = min(best, time.perf_counter() - t0)
    return ds, best

rows = []
for T in (1.0, 0.05):
    scene = montecarlo.Scene(landscape=ls, walkers=1_000, seed=3, samples=30,
                             protocol=montecarlo.Tapping(temperature=T, taps=TAPS))
    ref, t_ref = timed(scene, 'exact')
    rows.append(dict(T=T, engine='exact', walkers='-', seconds=t_ref, error=0.0))
    for engine in ('metropolis', 'rejection_free', 'rg'):
        for n in WALKER_COUNTS:
            ds, t = timed(scene.replace(walkers=n), engine)
            rows.append(dict(T=T, engine=engine, walkers=n, seconds=t,
                             error=float(abs(ds.density - ref.density).max())))
table = pd.DataFrame(rows)
table.round(4)
"""),
    code("""
fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
for ax, T in zip(axes, (1.0, 0.05)):
    for i, engine in enumerate(('metropolis', 'rejection_free', 'rg')):
        sel = table[(table['T'] == T) & (table.engine == engine)]
        ax.loglog(sel.seconds, sel.error, 'o-', color=f'C{i}', label=engine)
        for _, r in sel.iterrows():
            ax.annotate(f"{r.walkers}", (r.seconds, r.error), fontsize=7)
    t_exact = float(table[(table['T'] == T) & (table.engine == 'exact')].seconds.iloc[0])
    ax.axvline(t_exact, color='k', ls='--', lw=0.8, label='exact (no error)')
    ax.set(xlabel='wall time [s]', title=f'T = {T}')
axes[0].set_ylabel('max |density - exact|'); axes[0].legend(fontsize=8);
"""),
    md("""
What to look at: at equal walkers `metropolis` and `rejection_free` have the same error (they
sample the same chain), falling as 1/√walkers; they differ in cost. At T = 1 most proposals are
accepted and stepping is cheaper; at T = 0.05 almost every proposal is rejected and holding times
skip them, so rejection-free reaches the same error faster (the README's table, on the default
scene of 10^4 sites and 10^5 taps, measures about 2x for Metropolis at T = 1 and up to 50x for
rejection-free at T = 0.005). At the small sizes used in CI the fixed cost of a call weighs on the
shortest times. The RG costs almost nothing at any t, but its error stops falling with the walkers:
it is asymptotic, right only once Γ ≫ step, T. The exact engine has no error and, for the density
alone, is as cheap as any.

## What `engine='auto'` picks, and why

`plan` decides before any work: `'exact'` when only energy, density or occupation are asked (and the
propagation is affordable), else `'rejection_free'` when the acceptance at rest is below 0.2, else
`'metropolis'`; never `'rg'` (asymptotic). It also estimates the run's memory and wall time.
"""),
    code("""
base = montecarlo.Scene(landscape=ls, walkers=1_000, seed=3, samples=30,
                        protocol=montecarlo.Tapping(temperature=1.0, taps=TAPS))
scenes = {
    'warm, density': base,
    'cold, density': base.replace(protocol=montecarlo.Tapping(temperature=0.05, taps=TAPS)),
    'quenched taps, density': base.replace(protocol=montecarlo.Tapping(temperature=1.0, taps=10**9,
                                                                        steps_per_tap=10, quench=True)),
    'warm, positions and msd': base.replace(observables=('density', 'positions', 'msd')),
    'cold, positions and msd': base.replace(protocol=montecarlo.Tapping(temperature=0.05, taps=TAPS),
                                            observables=('density', 'positions', 'msd')),
}
plans = []
for name, s in scenes.items():
    p = montecarlo.plan(s, engine='auto')
    plans.append(dict(scene=name, engine=p.engine, seconds=round(p.seconds, 3),
                      memory_MB=round(p.memory / 1e6, 2), reason=p.reason))
pd.set_option('display.max_colwidth', 200)
pd.DataFrame(plans)
"""),
    md("""
A named engine that cannot run a scene is refused before any work, with the reason and the engine
that can:
"""),
    code("""
for name, engine in (('quenched taps, density', 'rg'), ('warm, positions and msd', 'exact')):
    try:
        montecarlo.plan(scenes[name], engine=engine)
    except ValueError as err:
        print(f'{engine} on {name!r}: {err}')
"""),
]

NOTEBOOKS = {
    "01_slow_compaction": SLOW,
    "02_scans_and_annealing": SCANS,
    "03_fitting_data": FITTING,
    "04_dem_jamming_history": DEM,
    "05_speed_and_accuracy": SPEED,
}


def main():
    HERE.mkdir(exist_ok=True)
    for name, cells in NOTEBOOKS.items():
        nb = new_notebook(cells=cells, metadata={"kernelspec": {"name": "python3", "display_name": "Python 3",
                                                                 "language": "python"}})
        nbformat.write(nb, HERE / f"{name}.ipynb")


if __name__ == "__main__":
    main()
