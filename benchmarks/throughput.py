"""Throughput of every engine: the samplers against vectorised numpy, the crossover
between the two samplers, and the engines without walkers (exact, rg).

Scene: 1e4 walkers on a Sinai landscape of 2**20 sites (reflecting), T = 1,
20000 steps (numpy: 1000), uniform start. The engines are timed through ``montecarlo.run``
(table building, seeding and result included; the landscape's basin weights, which size
rejection_free's kernel calls, are computed once per landscape, so only the first round pays
them, as the second run of any user's scan or fit) on 1 and 2 numba threads
(rejection_free at T = 1, where most proposals are accepted: its worst case). In the
same rounds:

- "probe": a bare numba kernel with the engine's own draw (one xoshiro256** draw per
  walker-step) and acceptance table, no observables, no chunking; timed on the kernel
  alone, its threads run as the engines run theirs (ranges of walkers in Python threads,
  ``montecarlo._threads.in_threads``; a numba parallel loop in the same process leaves
  OpenMP threads spinning that slow the engine measured next). Width 1 is the scalar
  kernel (one walker at a time); widths 4 and 8 advance that many walkers per inner
  iteration, so their independent dependency chains overlap: the limit the interleaved
  engine is measured against;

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

Compile time: for each engine a fresh process with an empty NUMBA_CACHE_DIR times
its first ``montecarlo.run`` of a tiny scene (100 sites, 10 walkers, 10^4 taps: "exact" takes
its contour path there, the one of the default scene's long times; cold), then a second fresh process with
the cache the first wrote (cached). Each process first builds a small xarray Dataset,
so xarray's own lazy imports are not counted as the engine's. ``--compile-only``
prints only this table.

Run:  python benchmarks/throughput.py [--rounds 5] [--readme] [--compile-only]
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
from _readme import cpu_times, report, steal_share
from numba import njit
import numpy as np

import landscape
import montecarlo

from montecarlo._metropolis_kernels import thresholds
from montecarlo._random import next_draw, seed_walkers
from montecarlo._threads import in_threads

N_SITES, WALKERS, STEPS, TEMPERATURE = 2**20, 10_000, 20_000, 1.0
PROBE_WIDTHS = (1, 4, 8)

_PROBE = """
def probe(first, stop, positions, state, thresh, steps):
    for g in range(first, stop):
        i = g * {w}
{load}
        for _ in range(steps):
{step}
{store}
"""


def make_probe(width):
    """The probe kernel advancing ``width`` walkers per inner iteration (generated: one
    set of named locals per walker, as a hand-written interleaved kernel has them)."""
    ind = " " * 8
    load = "\n".join(f"{ind}x{j} = np.uint64(positions[i + {j}])\n"
                     f"{ind}a{j}, b{j}, c{j}, d{j} = state[i + {j}, 0], state[i + {j}, 1], state[i + {j}, 2], "
                     f"state[i + {j}, 3]" for j in range(width))
    step = "\n".join(f"{ind}    r{j}, a{j}, b{j}, c{j}, d{j} = next_draw(a{j}, b{j}, c{j}, d{j})\n"
                     f"{ind}    e{j} = r{j} & ONE\n"
                     f"{ind}    k{j} = ((r{j} >> S11) - thresh[TWO * x{j} + e{j}]) >> S63\n"
                     f"{ind}    x{j} += k{j} * (TWO * e{j}) - k{j}" for j in range(width))
    store = "\n".join(f"{ind}positions[i + {j}] = np.int64(x{j})\n"
                      f"{ind}state[i + {j}, 0], state[i + {j}, 1], state[i + {j}, 2], state[i + {j}, 3] = "
                      f"a{j}, b{j}, c{j}, d{j}" for j in range(width))
    namespace = {"np": np, "next_draw": next_draw, "ONE": np.uint64(1), "TWO": np.uint64(2),
                 "S11": np.uint64(11), "S63": np.uint64(63)}
    exec(_PROBE.format(w=width, load=load, step=step, store=store), namespace)
    # threads as the engines run theirs: ranges of groups in Python threads (in_threads)
    return njit(nogil=True)(namespace["probe"])


class Probe:
    """A probe of one width on the benchmark's landscape (reflecting, T = TEMPERATURE)."""

    def __init__(self, energy, width):
        self.thresh = np.empty(2 * energy.size, dtype=np.uint64)
        thresholds(0, energy.size, energy, TEMPERATURE, False, self.thresh)
        self.kernel = make_probe(width)
        self.start = np.random.default_rng(1).integers(0, energy.size, WALKERS)
        self.state = np.empty((WALKERS, 4), dtype=np.uint64)
        seed_walkers(np.array([1, 2], dtype=np.uint64), 0, self.state, 0, self.start[:0])
        self.width = width
        self.kernel(0, 1, self.start[:width].copy(), self.state[:width].copy(), self.thresh, 1)  # compile

    def __call__(self, threads, steps=STEPS):
        numba.set_num_threads(threads)
        positions, state = self.start.copy(), self.state.copy()
        t = time.perf_counter()
        in_threads(self.kernel, WALKERS // self.width, positions, state, self.thresh, steps)
        return time.perf_counter() - t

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
import sys, time
t0 = time.perf_counter()
import numpy as np, xarray
import landscape, montecarlo
t_import = time.perf_counter() - t0
xarray.Dataset({"a": ("x", np.zeros(2))}, coords={"x": [0, 1]})  # xarray's lazy imports, not the engine's
scene = montecarlo.Scene(landscape=landscape.sinai(100, seed=1), walkers=10,
                         protocol=montecarlo.Tapping(temperature=1.0, taps=10_000), seed=1)
t0 = time.perf_counter()
montecarlo.run(scene, engine=sys.argv[1], progress=False)
print(t_import, time.perf_counter() - t0)
"""
COMPILED = ("metropolis", "rejection_free", "exact", "rg")


def compile_times():
    """Per engine: (import, first run) in a fresh process with an empty numba cache, then
    the same in a fresh process from the cache the first wrote."""
    out = {}
    for name in COMPILED:
        with tempfile.TemporaryDirectory() as cache:
            env = {**os.environ, "NUMBA_CACHE_DIR": cache}
            out[name] = []
            for _ in range(2):  # cold, then from the cache
                res = subprocess.run([sys.executable, "-c", COMPILE_SNIPPET, name], env=env, capture_output=True,
                                     text=True, check=True)
                out[name].append([float(v) for v in res.stdout.split()])
    return out


def compile_table(times, load):
    lines = [
        f"Compile time: the first `montecarlo.run` of a tiny scene (100 sites, 10 walkers, 10^4 taps: long enough that "
        f"\"exact\" takes its contour path, as at the default scene's times) in a fresh "
        f"process per engine, numba {numba.__version__}; 1-min load average {load[0]:.2f} before and "
        f"{load[1]:.2f} after.",
        "",
        "| first run of `montecarlo.run` (fresh process) | " + " | ".join(COMPILED) + " |",
        "|---|" + "---:|" * len(COMPILED),
        "| cold (empty numba cache) | " + " | ".join(f"{times[e][0][1]:.2f} s" for e in COMPILED) + " |",
        "| from cache | " + " | ".join(f"{times[e][1][1]:.2f} s" for e in COMPILED) + " |",
        "| (import of landscape and montecarlo, cold) | " + " | ".join(f"{times[e][0][0]:.2f} s" for e in COMPILED)
        + " |",
    ]
    return lines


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
    parser.add_argument("--compile-only", action="store_true", help="only the compile-time table, not into README")
    args = parser.parse_args()
    if args.compile_only:
        load = [os.getloadavg()[0]]
        times = compile_times()
        print("\n".join(compile_table(times, load + [os.getloadavg()[0]])))
        return

    ls = landscape.sinai(N_SITES, seed=1)
    scene = montecarlo.Scene(landscape=ls, walkers=WALKERS,
                             protocol=montecarlo.Tapping(temperature=TEMPERATURE, taps=STEPS),
                             samples=[0, STEPS], seed=1)
    engine(scene, 1)  # compile outside the timing
    engine(scene, 1, "rejection_free")
    probes = {width: Probe(ls.energy, width) for width in PROBE_WIDTHS}
    methods = {}
    for threads in (1, 2):
        s_ = "" if threads == 1 else "s"
        for width, probe in probes.items():
            label = "scalar kernel" if width == 1 else f"interleaved x{width}"
            methods[f"probe, {label}, {threads} thread{s_}"] = (threads, lambda p=probe, t=threads: p(t))
        methods[f"montecarlo metropolis, {threads} thread{s_}"] = (threads, lambda t=threads: engine(scene, t))
        methods[f"montecarlo rejection_free, {threads} thread{s_}"] = (
            threads, lambda t=threads: engine(scene, t, "rejection_free"))
    methods["numpy, direct"] = (None, lambda: numpy_direct(ls.energy, STEPS // 20, np.random.default_rng(1)))
    methods["numpy, tabulated"] = (None, lambda: numpy_tabulated(ls.energy, STEPS // 20, np.random.default_rng(1)))
    steps_of = {name: STEPS // 20 if name.startswith("numpy") else STEPS for name in methods}
    rates = {name: [] for name in methods}
    load, cpu = [os.getloadavg()[0]], cpu_times()
    for _ in range(args.rounds):
        for name, (_, fn) in methods.items():
            t = time.perf_counter()
            kernel_time = fn()  # a probe times its kernel alone
            elapsed = kernel_time if isinstance(kernel_time, float) else time.perf_counter() - t
            rates[name].append(WALKERS * steps_of[name] / elapsed)
    load.append(os.getloadavg()[0])
    steal = steal_share(cpu, cpu_times())
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    median = {name: statistics.median(r) for name, r in rates.items()}
    scalar = {t: median[f"probe, scalar kernel, {t} thread{'' if t == 1 else 's'}"] for t in (1, 2)}
    interleaved = {t: max(median[f"probe, interleaved x{w}, {t} thread{'' if t == 1 else 's'}"]
                          for w in PROBE_WIDTHS if w > 1) for t in (1, 2)}
    cross = crossover(ls, args.rounds)
    exact_scene = scene.replace(walkers=1, protocol=montecarlo.Tapping(temperature=TEMPERATURE, taps=10**12),
                                samples=[0, STEPS, 10**12])
    montecarlo.run(exact_scene, engine="exact", progress=False)
    exact_time = timed(lambda: montecarlo.run(exact_scene, engine="exact", progress=False), args.rounds)
    rg_scene = scene.replace(protocol=montecarlo.Tapping(temperature=TEMPERATURE, taps=10**18), samples=50)
    montecarlo.run(rg_scene, engine="rg", progress=False)
    rg_time = timed(lambda: montecarlo.run(rg_scene, engine="rg", progress=False), args.rounds)
    compile_load = [os.getloadavg()[0]]
    compiled = compile_times()
    compile_load.append(os.getloadavg()[0])

    lines = [
        f"Sampling-engine throughput: {WALKERS:,} walkers, Sinai landscape of 2^20 sites, T = {TEMPERATURE:g}, "
        f"median of {args.rounds} alternating rounds ({os.cpu_count()} cores, numba {numba.__version__}, "
        f"numpy {np.__version__}); 1-min load average {load[0]:.2f} before the rounds and {load[1]:.2f} after, "
        f"{100 * steal:.0f} % of the CPU time taken by the hypervisor during the rounds (2 cores shared with other "
        "work: with a load above 2, or CPU time taken, the 2-thread figures fall towards the 1-thread ones). "
        "\"vs probe\" compares with the faster interleaved probe on the same number of threads.",
        "",
        "| method | walker-steps/s | vs numpy, direct | vs numpy, tabulated | vs scalar kernel | vs probe |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for name, rate in median.items():
        threads = methods[name][0]
        rel = (f"{rate / scalar[threads]:.2f}x | {rate / interleaved[threads]:.2f}x" if threads else "- | -")
        lines.append(f"| {name} | {rate / 1e6:,.0f} M | {rate / median['numpy, direct']:.1f}x "
                     f"| {rate / median['numpy, tabulated']:.1f}x | {rel} |")
    rf_ratio = [median[f"montecarlo rejection_free, {t} thread{'' if t == 1 else 's'}"]
                / median[f"montecarlo metropolis, {t} thread{'' if t == 1 else 's'}"] for t in (1, 2)]
    lines += [
        "",
        f"rejection_free at T = {TEMPERATURE:g} against metropolis: {rf_ratio[0]:.2f}x on 1 thread, "
        f"{rf_ratio[1]:.2f}x on 2.",
        "",
        f"Sampler crossover (same landscape, {WALKERS:,} walkers, {CROSSOVER_STEPS} steps, 2 threads): "
        "engine \"auto\" samples "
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
    ] + compile_table(compiled, compile_load)
    report("throughput", "\n".join(lines), args.readme)


if __name__ == "__main__":
    main()
