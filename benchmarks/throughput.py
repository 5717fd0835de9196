"""Walker-steps per second: the sampling engines against vectorised numpy.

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
figure is the median over rounds. Compile time is measured in fresh processes:
cold (empty NUMBA_CACHE_DIR) and from cache.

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
t1 = time.perf_counter()
scene = montecarlo.Scene(landscape=landscape.sinai(100, seed=1), walkers=10,
                         protocol=montecarlo.Tapping(temperature=1.0, taps=10), seed=1)
montecarlo.run(scene)
t2 = time.perf_counter()
print(t1 - t0, t2 - t1)
"""


def compile_times():
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        out = []
        for _ in range(2):  # cold, then from the cache the first run wrote
            res = subprocess.run([sys.executable, "-c", COMPILE_SNIPPET], env=env, capture_output=True,
                                 text=True, check=True)
            out.append([float(v) for v in res.stdout.split()])
    return out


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
    (cold_import, cold_run), (warm_import, warm_run) = compile_times()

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
        "| first call of `montecarlo.run` (fresh process) | import | compile + run |",
        "|---|---:|---:|",
        f"| cold (empty numba cache) | {cold_import:.2f} s | {cold_run:.2f} s |",
        f"| from cache | {warm_import:.2f} s | {warm_run:.2f} s |",
    ]
    report("throughput", "\n".join(lines), args.readme)


if __name__ == "__main__":
    main()
