"""Scan speed-up: 2 local worker processes against a serial scan, side by side.

Scene: a Sinai landscape of 1e4 sites, 4000 walkers, 4e5 taps, scanned over
four temperatures (6.4e9 walker-steps). Methods, alternating in rounds (this
machine is shared and noisy), median wall time of each:

- serial, 1 numba thread: one point after another in this process;
- serial, 2 numba threads: the same, each point parallel over walkers;
- 2 worker processes, 1 numba thread each (the default on 2 cores), which
  includes starting the processes and loading the compiled kernels.

Run:  python benchmarks/scan_speedup.py [--rounds 3] [--readme]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numba
from _readme import report

import landscape
import montecarlo

GRID = {"temperature": [0.5, 1.0, 1.5, 2.0]}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--readme", action="store_true", help="write the table into README.md")
    args = parser.parse_args()
    scene = montecarlo.Scene(landscape=landscape.sinai(10_000, seed=1), walkers=4000,
                             protocol=montecarlo.Tapping(temperature=1.0, taps=400_000), samples=30, seed=2)
    montecarlo.scan(scene, workers=1, progress=False, temperature=[1.0])  # compile and fill the cache

    def serial(threads):
        numba.set_num_threads(threads)
        try:
            return montecarlo.scan(scene, workers=1, progress=False, **GRID)
        finally:
            numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)

    methods = {
        "serial, 1 numba thread": lambda: serial(1),
        "serial, 2 numba threads": lambda: serial(2),
        "2 worker processes, 1 thread each": lambda: montecarlo.scan(scene, workers=2, progress=False, **GRID),
    }
    times = {name: [] for name in methods}
    results = {}
    for _ in range(args.rounds):
        for name, fn in methods.items():
            t = time.perf_counter()
            results[name] = fn()
            times[name].append(time.perf_counter() - t)
    first = next(iter(results.values()))
    same = all(first.identical(ds) for ds in results.values())
    median = {name: statistics.median(t) for name, t in times.items()}
    base = median["serial, 1 numba thread"]
    lines = [
        f"Scan of 4 temperatures (4000 walkers, 4e5 taps each, 1e4 sites), median of {args.rounds} "
        f"alternating rounds; results identical across methods: {same}.",
        "",
        "| method | wall time | speed-up vs serial, 1 thread |",
        "|---|---:|---:|",
    ]
    lines += [f"| {name} | {t:.2f} s | {base / t:.2f}x |" for name, t in median.items()]
    report("scan_speedup", "\n".join(lines), args.readme)


if __name__ == "__main__":
    main()
