"""Throughput of every engine: the samplers against vectorised numpy, the crossover
between the two samplers, and the engines without walkers (exact, rg).

Scene: 1e4 walkers on a Sinai landscape of 2**20 sites (reflecting), T = 1,
20000 steps (numpy: 1000), uniform start. The engine is timed through ``montecarlo.run``
(table building, seeding and result included) on 1 and 2 numba threads, and
rejection_free on 2 (at T = 1 most proposals are accepted, its worst case); two
numpy versions of the same chain are timed in the same rounds:

- "numpy, direct": what a user writes first: per step, draw directions and
  uniforms, look up both energies, compute exp(-dV/T), accept;
- "numpy, tabulated": the same with the acceptance of every move tabulated
  once (the engine's own trick), the fastest numpy we found.

Rounds alternate the methods (this machine is shared and noisy) and each
figure is the median over rounds.

Crossover: metropolis and rejection_free (2 threads) on the same scene at
temperatures 0.15..2, with the acceptance at rest (``montecarlo.engines.
resting_acceptance``) that engine "auto" compares with ``REJECTION_FREE_BELOW``.

Engines without walkers: "exact" (site distribution of the 2^20 sites, one
sample at 2e4 steps and one at 1e12: the cost does not depend on steps) and
"rg" (2^20 sites, 1e4 walkers, 50 samples out to 1e18 taps).

Compile time is measured in fresh processes, cold (empty NUMBA_CACHE_DIR) and
from cache, for the first call of each engine.

Run:  python benchmarks/throughput.py [--rounds 5] [--readme]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numba
from _readme import report
import numpy as np

import landscape
import montecarlo

N_SITES, WALKERS, STEPS, TEMPERATURE = 2**20, 10_000, 20_000, 1.0
CROSSOVER_STEPS = 40_000


def numpy_direct(energy, steps, rng):
    n = energy.size
    x = rng.integers(0, n, WALKERS)
    for _ in range(steps):
        y = x + 2 * rng.integers(0, 2, WALKERS) - 1
        inside = (y >= 0) & (y < n)
        y = np.where(inside, y, x)
        dv = energy[y] - energy[x]
        accept = inside & (rng.random(WALKERS) < np.exp(-np.maximum(dv, 0.0) / TEMPERATURE))
        x = np.where(accept, y, x)
    return x


def numpy_tabulated(energy, steps, rng):
    n = energy.size
    dv = np.full((n, 2), np.inf)
    dv[1:, 0] = energy[:-1] - energy[1:]
    dv[:-1, 1] = energy[1:] - energy[:-1]
    acceptance = np.exp(-np.maximum(dv, 0.0) / TEMPERATURE).ravel()
    x = rng.integers(0, n, WALKERS)
    for _ in range(steps):
        d = rng.integers(0, 2, WALKERS)
        x += (rng.random(WALKERS) < acceptance[2 * x + d]) * (2 * d - 1)
    return x


def engine(scene, threads, name="metropolis"):
    numba.set_num_threads(threads)
    montecarlo.run(scene, engine=name, progress=False)


COMPILE_SNIPPET = """
import time
t0 = time.perf_counter()
import landscape, montecarlo
times = [time.perf_counter() - t0]
scene = montecarlo.Scene(landscape=landscape.sinai(100, seed=1), walkers=10,
                         protocol=montecarlo.Tapping(temperature=1.0, taps=100), seed=1)
for engine in ENGINES:
    t0 = time.perf_counter()
    montecarlo.run(scene, engine=engine)
    times.append(time.perf_counter() - t0)
print(*times)
"""
COMPILED = ("metropolis", "rejection_free", "exact", "rg")


def compile_times():
    """[import, first run of each engine] in a cold process, then in one from cache."""
    snippet = COMPILE_SNIPPET.replace("ENGINES", repr(COMPILED))
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        out = []
        for _ in range(2):  # cold, then from the cache the first run wrote
            res = subprocess.run([sys.executable, "-c", snippet], env=env, capture_output=True,
                                 text=True, check=True)
            out.append([float(v) for v in res.stdout.split()])
    return out


def timed(fn, rounds):
    """Median wall time of ``fn()`` over ``rounds`` calls."""
    times = []
    for _ in range(rounds):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def crossover(ls, rounds):
    """Rows (T, acceptance at rest, metropolis s, rejection_free s) on the same scene."""
    rows = []
    steps = CROSSOVER_STEPS
    for temperature in (0.01, 0.05, 0.15, 0.3, 0.5, 1.0):
        scene = montecarlo.Scene(landscape=ls, walkers=WALKERS, protocol=montecarlo.Tapping(
            temperature=temperature, taps=steps), samples=[0, steps], seed=1)
        acceptance = montecarlo.engines.resting_acceptance(scene, ls)
        times = {name: [] for name in ("metropolis", "rejection_free")}
        for _ in range(rounds):  # alternate the two engines
            for name in times:
                t = time.perf_counter()
                engine(scene, 2, name)
                times[name].append(time.perf_counter() - t)
        rows.append((temperature, acceptance, statistics.median(times["metropolis"]),
                     statistics.median(times["rejection_free"])))
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--readme", action="store_true", help="write the table into README.md")
    args = parser.parse_args()

    ls = landscape.sinai(N_SITES, seed=1)
    scene = montecarlo.Scene(landscape=ls, walkers=WALKERS,
                             protocol=montecarlo.Tapping(temperature=TEMPERATURE, taps=STEPS),
                             samples=[0, STEPS], seed=1)
    engine(scene, 1)  # compile outside the timing
    engine(scene, 1, "rejection_free")
    methods = {
        "montecarlo metropolis, 1 thread": lambda: engine(scene, 1),
        "montecarlo metropolis, 2 threads": lambda: engine(scene, 2),
        "montecarlo rejection_free, 2 threads": lambda: engine(scene, 2, "rejection_free"),
        "numpy, direct": lambda: numpy_direct(ls.energy, STEPS // 20, np.random.default_rng(1)),
        "numpy, tabulated": lambda: numpy_tabulated(ls.energy, STEPS // 20, np.random.default_rng(1)),
    }
    steps_of = {name: STEPS // 20 if name.startswith("numpy") else STEPS for name in methods}
    rates = {name: [] for name in methods}
    for _ in range(args.rounds):
        for name, fn in methods.items():
            t = time.perf_counter()
            fn()
            rates[name].append(WALKERS * steps_of[name] / (time.perf_counter() - t))
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    median = {name: statistics.median(r) for name, r in rates.items()}
    cross = crossover(ls, args.rounds)
    exact_scene = scene.replace(walkers=1, protocol=montecarlo.Tapping(temperature=TEMPERATURE, taps=10**12),
                                samples=[0, STEPS, 10**12])
    montecarlo.run(exact_scene, engine="exact", progress=False)
    exact_time = timed(lambda: montecarlo.run(exact_scene, engine="exact", progress=False), args.rounds)
    rg_scene = scene.replace(protocol=montecarlo.Tapping(temperature=TEMPERATURE, taps=10**18), samples=50)
    montecarlo.run(rg_scene, engine="rg", progress=False)
    rg_time = timed(lambda: montecarlo.run(rg_scene, engine="rg", progress=False), args.rounds)
    cold, warm = compile_times()

    lines = [
        f"Sampling-engine throughput: {WALKERS:,} walkers, Sinai landscape of 2^20 sites, T = {TEMPERATURE:g}, "
        f"median of {args.rounds} alternating rounds ({os.cpu_count()} cores, numba {numba.__version__}, "
        f"numpy {np.__version__}).",
        "",
        "| method | walker-steps/s | vs numpy, direct | vs numpy, tabulated |",
        "|---|---:|---:|---:|",
    ]
    for name, rate in median.items():
        lines.append(f"| {name} | {rate / 1e6:,.0f} M | {rate / median['numpy, direct']:.1f}x "
                     f"| {rate / median['numpy, tabulated']:.1f}x |")
    lines += [
        "",
        f"Sampler crossover (same landscape, {WALKERS:,} walkers, {CROSSOVER_STEPS} steps, 2 threads): engine \"auto\" samples "
        f"with holding times below an acceptance at rest of {montecarlo.engines.REJECTION_FREE_BELOW}.",
        "",
        "| T | acceptance at rest | metropolis | rejection_free | rejection_free speed-up |",
        "|---:|---:|---:|---:|---:|",
    ]
    for temperature, acceptance, t_m, t_rf in cross:
        lines.append(f"| {temperature:g} | {acceptance:.3g} | {t_m:.2f} s | {t_rf:.2f} s | {t_m / t_rf:.2f}x |")
    lines += [
        "",
        "| engine without walkers (2^20 sites) | wall time |",
        "|---|---:|",
        f"| exact: samples at 0, 2e4 and 1e12 steps | {exact_time:.2f} s |",
        f"| rg: 1e4 walkers, 50 samples out to 1e18 taps | {rg_time:.2f} s |",
        "",
        "| first call of `montecarlo.run` (fresh process) | import | " + " | ".join(COMPILED) + " |",
        "|---|---:|" + "---:|" * len(COMPILED),
        "| cold (empty numba cache) | " + " | ".join(f"{t:.2f} s" for t in cold) + " |",
        "| from cache | " + " | ".join(f"{t:.2f} s" for t in warm) + " |",
    ]
    report("throughput", "\n".join(lines), args.readme)


if __name__ == "__main__":
    main()
