"""DEM throughput: particle-steps per second, 1 and 2 threads, neighbour search apart.

N = 2197 (13^3) spheres of the seed's material at the default step:
  - phi = 0.70: dense, jammed (compressed from a random start, relaxed with a
    strong drag, then run with the seed's material at fixed box);
  - phi = 0.30: a gas (random start with random velocities of 1 m/s).
Each figure is the best of 3 runs (the 2 cores are shared with other work).
The neighbour-search share is (number of Verlet-list rebuilds during the run)
x (time of one rebuild from cell lists, timed separately on the same state).
Also reports the wall time recorded in the shipped reference history.

Run:  NUMBA_CACHE_DIR=/tmp/numba_dem python benchmarks/dem_throughput.py [--steps 4000]
Writes the markdown table to benchmarks/dem_throughput.md as well.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numba
import numpy as np

import dem_link
from dem_link import Material, Packing, Simulation, prepare, random_packing
from dem_link import _kernels


def states(n_spheres):
    dense = prepare(random_packing(n_spheres=n_spheres, phi=0.3, seed=1), phi=0.70, relax_steps=0)
    dense = prepare(dense.with_material(Material(gamma_b=20.0)), phi=0.70, relax_steps=5000)
    dense = dense.with_material(Material())
    gas = random_packing(n_spheres=n_spheres, phi=0.30, seed=2)
    v = np.random.default_rng(3).normal(0.0, 1.0, (n_spheres, 3))
    gas = Packing(radii=gas.radii, positions=gas.positions, velocities=v, box=gas.box,
                  material=gas.material)
    return {"0.70": dense, "0.30": gas}


def bench(p, threads, steps, repeats=3):
    """Best of ``repeats`` runs of ``steps`` steps from the same state (the machine
    is shared: the best run is the least disturbed one)."""
    numba.set_num_threads(threads)
    Simulation(p).advance(200)  # warm-up (and compilation on the first call)
    wall = np.inf
    for _ in range(repeats):
        sim = Simulation(p)
        r0 = sim.n_rebuilds
        t = time.perf_counter()
        sim.advance(steps)
        w = time.perf_counter() - t
        if w < wall:
            wall, nreb = w, sim.n_rebuilds - r0
    reps = 20
    t = time.perf_counter()
    for _ in range(reps):
        _kernels.build_neighbours(sim.pos, sim.radius, sim.box, sim.skin, sim.rc_max,
                                  sim.nbr, sim.nn)
    t_build = (time.perf_counter() - t) / reps
    return {"pps": p.n_spheres * steps / wall, "wall": wall, "rebuilds": nreb,
            "nsearch": nreb * t_build, "pairs": float(sim.nn.mean()),
            "z": sim.measure()["coordination_all"]}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-spheres", type=int, default=2197)
    ap.add_argument("--steps", type=int, default=4000)
    args = ap.parse_args()
    st = states(args.n_spheres)
    load0 = os.getloadavg()[0]
    maxt = min(2, numba.config.NUMBA_NUM_THREADS)
    rows = []
    base = {}
    for phi, p in st.items():
        for th in sorted({1, maxt}):
            r = bench(p, th, args.steps)
            base.setdefault(phi, r["pps"])
            rows.append((phi, th, r, r["pps"] / base[phi]))
    lines = [f"DEM throughput, N = {args.n_spheres}, default step "
             f"({dem_link.Material().default_time_step():.3g} s), {args.steps} steps, "
             f"numba {numba.__version__}, {numba.config.NUMBA_NUM_THREADS} cores visible, "
             f"best of 3; 1-min load average {load0:.2f} before and "
             f"{os.getloadavg()[0]:.2f} after (2 cores shared with other work: with "
             f"a load above 1 the 2-thread figures collapse)", "",
             "| phi | threads | particle-steps/s | per thread | speed-up | list pairs/particle "
             "| contacts/particle | rebuilds | neighbour search |",
             "|---|---|---|---|---|---|---|---|---|"]
    for phi, th, r, sp in rows:
        lines.append(f"| {phi} | {th} | {r['pps']:.3g} | {r['pps'] / th:.3g} | {sp:.2f} | "
                     f"{r['pairs']:.2f} | {r['z']:.2f} | {r['rebuilds']} | "
                     f"{r['nsearch']:.3f} s of {r['wall']:.2f} s "
                     f"({100 * r['nsearch'] / r['wall']:.0f} %) |")
    try:
        ref = dem_link.load_reference()
        lines += ["", f"Shipped reference history (N = {ref.attrs['n_spheres']}, "
                  f"{ref.sizes['cycle']} cycles x {ref.sizes['phi_max']} amplitudes x "
                  f"{ref.sizes['packing']} packings): "
                  f"wall time {ref.attrs.get('wall_time_s', 'n/a')} s "
                  f"(scripts/make_dem_reference.py, 1 thread)."]
    except (FileNotFoundError, OSError):
        pass
    text = "\n".join(lines)
    print(text)
    (Path(__file__).parent / "dem_throughput.md").write_text(text + "\n")


if __name__ == "__main__":
    main()
