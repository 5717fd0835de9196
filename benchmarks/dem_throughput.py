"""DEM throughput: particle-steps per second, 1 and 2 threads, and where the time goes.

N = 2197 (13^3) spheres of the seed's material at the default step:
  - phi = 0.70: dense, jammed (compressed from a random start, relaxed with a
    strong drag, then run with the seed's material at fixed box);
  - phi = 0.30: a gas (random start with random velocities of 1 m/s).
1 and 2 threads are measured side by side: rounds alternate 1, 2, 1, 2, ...
from the same state, and each figure is the best round (the 2 cores are shared
with other work: the best round is the least disturbed one); the speed-up of the
medians compares the median rounds instead, to show how far the rounds spread. The
1-minute load average is written with every row. ``Simulation.advance`` chooses one thread
for a thin Verlet list (``simulation.parallel_worthwhile``) and otherwise times
slices of steps on 1 and on 2 threads and goes on with the faster
(``simulation.ADAPTIVE_THREADS``); the rows "forced parallel" run every step on
2 threads, as the kernels alone scale.

The second table times each kernel of a step alone, called directly at 1 and
2 threads (alternating; the least disturbed call and the mean over the calls):
an empty parallel region (the
start-up cost of one prange), the pair forces into the chunk buffers, the
merge of the buffers (the memory work of the kick region, which merges them
inside the half kick), a Verlet-list rebuild from cell lists (and its share
per step, from the number of rebuilds of the run), and the whole step.

Run:  NUMBA_CACHE_DIR=/tmp/numba_dem python benchmarks/dem_throughput.py [--steps 4000] [--readme] [--passive]
Writes the markdown to benchmarks/dem_throughput.md (and with --readme into
README.md between the dem_throughput markers).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numba
import numpy as np
from _readme import cpu_times, steal_share, write_table
from numba import njit, prange

import dem_link
from dem_link import Material, Packing, Simulation, _kernels, prepare, random_packing
from dem_link import simulation as _simulation


def states(n_spheres):
    dense = prepare(random_packing(n_spheres=n_spheres, phi=0.3, seed=1), phi=0.70, relax_steps=0)
    dense = prepare(dense.with_material(Material(gamma_b=20.0)), phi=0.70, relax_steps=5000)
    dense = dense.with_material(Material())
    gas = random_packing(n_spheres=n_spheres, phi=0.30, seed=2)
    v = np.random.default_rng(3).normal(0.0, 1.0, (n_spheres, 3))
    gas = Packing(radii=gas.radii, positions=gas.positions, velocities=v, box=gas.box,
                  material=gas.material)
    return {"0.70": dense, "0.30": gas}


@njit(parallel=True, cache=True)
def _empty_region(x):
    for c in prange(x.shape[0]):
        x[c] += 1.0


def _load():
    return os.getloadavg()[0]


def _run_once(p, steps, force_parallel):
    """One run of ``steps`` steps from ``p``: (wall, rebuilds, share of the steps
    run on more than one thread, Simulation). ``force_parallel``: without the
    choice of one thread (static and measured), as the kernels alone scale."""
    saved = _simulation.PARALLEL_MIN_PAIRS, _simulation.ADAPTIVE_THREADS
    if force_parallel:
        _simulation.PARALLEL_MIN_PAIRS, _simulation.ADAPTIVE_THREADS = 0.0, False
    try:
        sim = Simulation(p)
        r0 = sim.n_rebuilds
        t = time.perf_counter()
        sim.advance(steps)
        wall = time.perf_counter() - t
        return wall, sim.n_rebuilds - r0, sim.parallel_steps / steps, sim
    finally:
        _simulation.PARALLEL_MIN_PAIRS, _simulation.ADAPTIVE_THREADS = saved


def throughput(st, steps, rounds, maxt):
    """Rows (phi, threads, result) of whole runs, 1 and maxt threads alternating,
    and maxt threads forced parallel."""
    rows = []
    for phi, p in st.items():
        modes = [(1, False), (maxt, False), (maxt, True)]
        best, walls = {}, {}
        for th, forced in modes:
            numba.set_num_threads(th)
            _run_once(p, 200, forced)  # warm-up (and compilation on the first call)
        for _ in range(rounds):
            for th, forced in modes:
                numba.set_num_threads(th)
                load = _load()
                wall, nreb, share, sim = _run_once(p, steps, forced)
                key = (th, forced)
                walls.setdefault(key, []).append(wall)
                if key not in best or wall < best[key]["wall"]:
                    best[key] = {"wall": wall, "rebuilds": nreb, "share": share, "load": load,
                                 "pps": p.n_spheres * steps / wall, "pairs": float(sim.nn.mean()),
                                 "z": sim.measure()["coordination_all"]}
        for key, w in walls.items():
            best[key]["median_pps"] = p.n_spheres * steps / float(np.median(w))
        for th, forced in modes:
            rows.append((phi + (" forced parallel" if forced else ""), th, best[(th, forced)]))
    return rows


def _best_time(f, reps):
    """(least, mean) seconds of ``reps`` calls of ``f`` after one warm-up call:
    the least is the undisturbed cost, the mean includes the waits for threads
    the system took away."""
    f()
    least = np.inf
    t0 = time.perf_counter()
    for _ in range(reps):
        t = time.perf_counter()
        f()
        least = min(least, time.perf_counter() - t)
    return least, (time.perf_counter() - t0) / reps


def kernel_times(p, steps, rounds, maxt):
    """Per-kernel seconds per call at 1 and maxt threads (alternating, best)."""
    sim = Simulation(p)
    sim.advance(50)
    m = sim.material
    rates = np.zeros(3)
    x = np.zeros(_kernels.N_CHUNKS)
    probe = Simulation(p)
    probe.advance(steps)
    rebuilds_per_step = (probe.n_rebuilds - 1) / steps

    def pair():
        _kernels.pair_forces(sim.pos, sim.vpred, sim.radius, sim.box, rates, 0.0, 0.0, m.k_n,
                             m.gamma_n, sim.nbr, sim.nn, sim.bounds, sim.fbuf)

    def merge():
        _kernels.merge_forces(sim.fbuf, sim.vel, m.gamma_b, sim.force)

    def build():
        _kernels.build_neighbours(sim.pos, sim.radius, sim.box, sim.skin, sim.rc_max,
                                  sim.nbr, sim.nn, 0.0)

    def step():
        _kernels.run_steps(sim.pos, sim.vel, sim.force, sim.vpred, sim.radius, sim.inv_mass,
                           sim.box, rates, np.ones(3), 0.0, sim.le, m.k_n, m.gamma_n, m.gamma_b, sim.dt,
                           200, sim.nbr, sim.nn, sim.ref_s, sim.ref_box, sim.skin,
                           sim.rc_max, sim.bounds, sim.fbuf, sim.v2_max, sim.scratch,
                           False, sim.omega, sim.torque, sim.wpred, sim.inv_inertia, m.k_t,
                           m.gamma_t, m.mu, sim.xi, sim.tbuf, sim.work_t)

    kernels = [("empty parallel region", lambda: _empty_region(x), 300, 1),
               ("pair forces", pair, 100, 1), ("force merge", merge, 100, 1),
               ("list rebuild (per call)", build, 10, 1),
               ("whole step (run_steps, 200 steps a call)", step, 2, 200)]
    res = {}
    loads = []
    for _ in range(rounds):
        for th in sorted({1, maxt}):
            numba.set_num_threads(th)
            loads.append(_load())
            for name, f, reps, per in kernels:
                least, mean = _best_time(f, reps)
                for kind, t in (("least", least / per), ("mean", mean / per)):
                    res[(name, th, kind)] = min(res.get((name, th, kind), np.inf), t)
    sim.fbuf[:] = 0.0
    return res, [k[0] for k in kernels], rebuilds_per_step, (min(loads), max(loads))


def _row_lines(rows):
    base = {}
    out = []
    for phi, th, r in rows:
        b = base.setdefault(phi.split()[0], r)
        out.append(f"| {phi} | {th} | {100 * r['share']:.0f} % | {r['pps']:.3g} | "
                   f"{r['pps'] / b['pps']:.2f} | {r['median_pps'] / b['median_pps']:.2f} | "
                   f"{r['pairs']:.2f} | {r['z']:.2f} | {r['rebuilds']} | {r['load']:.2f} |")
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-spheres", type=int, default=2197)
    ap.add_argument("--steps", type=int, default=4000)
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--readme", action="store_true", help="also write the table into README.md")
    ap.add_argument("--passive", action="store_true",
                    help="also run the whole-run table with OMP_WAIT_POLICY=passive (a subprocess)")
    ap.add_argument("--rows-only", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    st = states(args.n_spheres)
    maxt = min(2, numba.config.NUMBA_NUM_THREADS)
    load0, cpu0 = _load(), cpu_times()
    rows = throughput(st, args.steps, args.rounds, maxt)
    steal = steal_share(cpu0, cpu_times())
    if args.rows_only:
        for line in _row_lines(rows):
            print(line)
        return
    lines = [f"DEM throughput, N = {args.n_spheres}, default step "
             f"({dem_link.Material().default_time_step():.3g} s), {args.steps} steps, "
             f"numba {numba.__version__} ({numba.threading_layer()} threads, OMP_WAIT_POLICY="
             f"{os.environ.get('OMP_WAIT_POLICY', 'unset')}), "
             f"{numba.config.NUMBA_NUM_THREADS} cores visible, 1 and {maxt} threads alternating, "
             f"best of {args.rounds} rounds; 1-min load average {load0:.2f} at the start, "
             f"{100 * steal:.0f} % of the CPU time taken by the hypervisor meanwhile "
             f"(2 cores shared with other work: at a load above 2 a parallel region waits "
             f"for a thread the system took away, and the forced-parallel figures collapse)", "",
             "| phi | threads | steps on 2 threads | particle-steps/s | speed-up | speed-up of the medians "
             "| list pairs/particle | contacts/particle | rebuilds | load |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    lines += _row_lines(rows)
    if args.passive:
        env = dict(os.environ, OMP_WAIT_POLICY="passive")
        cmd = [sys.executable, __file__, "--rows-only", "--n-spheres", str(args.n_spheres),
               "--steps", str(args.steps), "--rounds", str(args.rounds)]
        out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
        lines += ["", "The same with OMP_WAIT_POLICY=passive (waiting threads sleep instead of "
                  "spinning; set before the process starts):", "", lines[2], lines[3]]
        lines += [ln for ln in out.splitlines() if ln.startswith("| ")]
    lines += ["", "Where the time goes: each kernel alone, microseconds per call "
              "(per step for the whole step), 1 and 2 threads alternating, best of "
              f"{args.rounds} rounds; \"least\" is the least disturbed call, \"mean\" the mean "
              "over the calls (with the waits for threads the system took away); a rebuild's "
              "share per step is its time x the rebuilds per step of the run.", "",
              "| phi | kernel | least, 1 thread | least, 2 threads | speed-up | mean, 1 thread "
              "| mean, 2 threads | speed-up | load |",
              "|---|---|---|---|---|---|---|---|---|"]
    for phi, p in st.items():
        res, names, rps, (lo, hi) = kernel_times(p, args.steps, args.rounds, maxt)
        rows_k = [(name, 1.0) for name in names]
        rows_k.insert(4, ("list rebuild (per call)", rps))
        for name, scale in rows_k:
            cells = []
            for kind in ("least", "mean"):
                a = res[(name, 1, kind)] * scale
                b = res[(name, maxt, kind)] * scale
                cells += [f"{1e6 * a:.1f}", f"{1e6 * b:.1f}", f"{a / b if b else 1:.2f}"]
            label = name if scale == 1.0 else f"list rebuild (per step, {rps:.4f} a step)"
            lines.append(f"| {phi} | {label} | " + " | ".join(cells) + f" | {lo:.2f}-{hi:.2f} |")
    lines.append("")
    lines.append(f"1-min load average {_load():.2f} at the end.")
    table = "\n".join(lines)
    try:
        ref = dem_link.load_reference()
        wall = float(ref.attrs.get("wall_time_s", "nan"))
        lines += ["", f"Shipped reference history (N = {ref.attrs['n_spheres']}, "
                  f"{ref.sizes['phi_max']} amplitudes x {ref.sizes['packing']} packings x "
                  f"{ref.sizes['cycle']} cycles, and the shear series): wall time {wall:.0f} s "
                  f"(scripts/make_dem_reference.py, 1 thread, load 2.4-4.8)."]
    except (FileNotFoundError, OSError):
        pass
    text = "\n".join(lines)
    print(text)
    (Path(__file__).parent / "dem_throughput.md").write_text(text + "\n")
    if args.readme:
        write_table("dem_throughput", table)


if __name__ == "__main__":
    main()
