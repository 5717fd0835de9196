"""Run time against error: every engine on the default compaction scene and on a cold one.

Scenes: the built-in default scene (``montecarlo/scenes/default.toml``: Sinai landscape
of 1e4 sites, uniform start, 1e5 taps, 60 log-spaced samples) at T = 1, and the same
scene at T = 0.005, a cold scene whose walkers accept well under 1 % of their
proposals. For metropolis, rejection_free and rg with 1e2 .. 1e6 walkers (2 numba
threads), the wall time of ``montecarlo.run`` and the largest absolute error of the
density over the samples against engine "exact" (which has no sampling noise; its own
accuracy is about 1e-13, see ``montecarlo.exact``).

"Speed-up at equal error" compares each rejection_free run with the metropolis time
interpolated (log-log) at the same error; "at equal walkers" compares runs of the same
chain with the same walkers, whose errors agree in distribution.

Also timed (median of 5 after a warm-up): exact on 4096 sites with 50 samples out to
1e8 steps, reflecting and periodic; rg on 1e7 sites (1e4 walkers, 50 samples out to
1e18 taps).

Run:  python benchmarks/time_vs_error.py [--max-walkers 1000000] [--readme]
(about 15 minutes with 1e6 walkers on 2 cores); writes time_vs_error.png beside it.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numba
import numpy as np
from _readme import report

import landscape
import montecarlo
from montecarlo.__main__ import DEFAULT_SCENE
from montecarlo.scenefile import load_scene_file

SAMPLERS = ("metropolis", "rejection_free", "rg")
COLD_T = 0.005
FIGURE = Path(__file__).with_name("time_vs_error.png")


def wall(fn):
    t = time.perf_counter()
    out = fn()
    return time.perf_counter() - t, out


def median_time(fn, rounds=5):
    fn()  # compile and warm up outside the timing
    return statistics.median(wall(fn)[0] for _ in range(rounds))


def mean_acceptance(scene, exact):
    """The acceptance averaged over the run: sum_x p_t(x) a(x) from the exact occupation,
    trapezoid over the sampled taps."""
    ls = scene.landscape
    left, right = np.empty(ls.n_sites), np.empty(ls.n_sites)
    montecarlo._exact_kernels.move_probabilities(ls.energy, scene.protocol.temperature, ls.boundary == "periodic",
                                             left, right)
    per_sample = (exact.occupation.values / scene.walkers) @ (left + right)
    taps = exact.tap.values.astype(float)
    return np.trapezoid(per_sample, taps) / taps[-1]


def sweep(scene, walker_counts):
    """Rows (engine, walkers, seconds, max |density error|) and the exact run's time."""
    exact_scene = scene.replace(observables=("density", "occupation"))
    t_exact, exact = wall(lambda: montecarlo.run(exact_scene, engine="exact", progress=False))
    rows = []
    for walkers in walker_counts:
        for engine in SAMPLERS:
            s = scene.replace(walkers=walkers)
            seconds, ds = wall(lambda: montecarlo.run(s, engine=engine, progress=False))
            error = float(np.abs(ds.density.values - exact.density.values).max())
            rows.append((engine, walkers, seconds, error))
            print(f"  {engine:15s} {walkers:>8d} walkers  {seconds:8.3f} s  max|dnu| = {error:.2e}", flush=True)
    return rows, t_exact, mean_acceptance(exact_scene, exact)


def equal_error_speedups(rows):
    """rejection_free time against metropolis's interpolated at the same error."""
    met = sorted((e, t) for name, _, t, e in rows if name == "metropolis")
    log_e, log_t = np.log([e for e, _ in met]), np.log([t for _, t in met])
    order = np.argsort(log_e)
    out = []
    for name, walkers, t, e in rows:
        if name == "rejection_free" and log_e.min() <= np.log(e) <= log_e.max():
            out.append((walkers, np.exp(np.interp(np.log(e), log_e[order], log_t[order])) / t))
    return out


def targets():
    ls = landscape.sinai(4096, seed=1)
    scene = montecarlo.Scene(landscape=ls, walkers=1, protocol=montecarlo.Tapping(temperature=1.0, taps=10**8),
                             samples=50, seed=1)
    reflecting = median_time(lambda: montecarlo.run(scene, engine="exact", progress=False))
    ring = scene.replace(landscape=landscape.sinai(4096, seed=1, boundary="periodic"))
    periodic = median_time(lambda: montecarlo.run(ring, engine="exact", progress=False))
    big = montecarlo.Scene(landscape=landscape.sinai(10**7, seed=1), walkers=10_000,
                           protocol=montecarlo.Tapping(temperature=1.0, taps=10**18), samples=50, seed=1)
    rg = median_time(lambda: montecarlo.run(big, engine="rg", progress=False), rounds=3)
    return reflecting, periodic, rg


def plot(results):
    fig, axes = plt.subplots(1, len(results), figsize=(5.5 * len(results), 4.2), sharey=True)
    for ax, (title, (rows, t_exact, _)) in zip(axes, results.items()):
        for engine, marker in zip(SAMPLERS, "osd"):
            pts = sorted((t, e, w) for name, w, t, e in rows if name == engine)
            ax.loglog([p[0] for p in pts], [p[1] for p in pts], marker=marker, label=engine)
            for t, e, w in pts:
                ax.annotate(f"{w:.0e}".replace("e+0", "e"), (t, e), fontsize=7, xytext=(3, 3),
                            textcoords="offset points")
        ax.axvline(t_exact, color="k", ls="--", lw=1, label=f"exact ({t_exact:.2g} s, no noise)")
        ax.set_xlabel("wall time [s]")
        ax.set_title(title)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("max over samples of |density - exact|")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(FIGURE, dpi=120)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--max-walkers", type=int, default=10**6)
    parser.add_argument("--readme", action="store_true", help="write the table into README.md")
    args = parser.parse_args()
    numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
    default, _ = load_scene_file(DEFAULT_SCENE)
    default = default.replace(protocol=default.protocol.replace(temperature=1.0))
    cold = default.replace(protocol=default.protocol.replace(temperature=COLD_T))
    counts = [w for w in (10**2, 10**3, 10**4, 10**5, 10**6) if w <= args.max_walkers]
    for s in (default, cold):  # compile every engine outside the timings
        for engine in SAMPLERS + ("exact",):
            montecarlo.run(s.replace(walkers=10), engine=engine, progress=False)
    results = {}
    for title, scene in (("default scene, T = 1", default), (f"cold scene, T = {COLD_T:g}", cold)):
        print(title, flush=True)
        results[title] = sweep(scene, counts)
    reflecting, periodic, rg = targets()
    plot(results)

    lines = [
        f"Run time against error ({os.cpu_count()} cores, 2 numba threads, numba {numba.__version__}): the default "
        f"scene (Sinai, 1e4 sites, 1e5 taps, 60 samples) at T = 1 and at T = {COLD_T:g}; error = max over the "
        "samples of |density - exact|.",
        "",
        "| scene | engine | walkers | wall time | max abs error of density |",
        "|---|---|---:|---:|---:|",
    ]
    for title, (rows, t_exact, acceptance) in results.items():
        lines.append(f"| {title} (mean acceptance {acceptance:.2%}) | exact | - | {t_exact:.3f} s | reference |")
        for engine, walkers, seconds, error in sorted(rows, key=lambda r: (SAMPLERS.index(r[0]), r[1])):
            lines.append(f"| {title} | {engine} | {walkers:.0e} | {seconds:.3f} s | {error:.2e} |")
    cold_rows = results[f"cold scene, T = {COLD_T:g}"][0]
    by_walkers = {(n, w): t for n, w, t, _ in cold_rows}
    same_walkers = [by_walkers["metropolis", w] / by_walkers["rejection_free", w] for w in counts]
    equal_error = equal_error_speedups(cold_rows)
    lines += [
        "",
        "| target | measured |",
        "|---|---:|",
        "| cold scene: rejection_free speed-up over metropolis at equal walkers (1e2 .. "
        f"{counts[-1]:.0e}) | " + ", ".join(f"{r:.0f}x" for r in same_walkers) + " |",
        "| cold scene: rejection_free speed-up at equal error (interpolated) | "
        + (", ".join(f"{r:.0f}x ({w:.0e})" for w, r in equal_error) or "-") + " |",
        f"| exact, 4096 sites reflecting, 50 samples to 1e8 steps (< 2 s) | {reflecting:.3f} s |",
        f"| exact, the same periodic (< 10x reflecting) | {periodic:.3f} s ({periodic / reflecting:.1f}x) |",
        f"| rg, 1e7 sites, 1e4 walkers, 50 samples to 1e18 taps (< 5 s) | {rg:.2f} s |",
        "",
        f"![run time against error](benchmarks/{FIGURE.name})",
    ]
    report("time_vs_error", "\n".join(lines), args.readme)


if __name__ == "__main__":
    main()
