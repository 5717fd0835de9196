"""Generate the shipped DEM reference history ``dem_link/data/dem_reference.nc``.

Parameters (recorded in the file's attrs):
  N = 1000 spheres, the seed's material (mean radius 1 mm, w = 3, 2000 kg/m^3,
  k_n = 5e8 kg/s^2, gamma_n = 1 kg/s, gamma_b = 0.1 kg/s), default time step
  (shortest contact time / 50), seed 2024; random start at phi = 0.3, fast
  preparation to phi_min = 0.62 and relaxation (20000 steps); then from that
  same state, for each amplitude phi_max in (0.70, 0.80): 10 cycles of
  isotropic compression to phi_max at a volumetric strain rate of 1000 1/s
  (strain 2e-6 per step) and decompression to phi_min at 300 1/s (slower,
  because the jamming point is read on the unloading), sampled every 200
  steps; phi_J by the p* = 1e-5 threshold (dem_link.jamming).

``--cycles M --phi-max A`` makes the first M cycles of amplitude A only: the same
numbers, bit for bit, as in the full file, since every amplitude starts from the
same prepared state and a cycle does not depend on the later ones
(tests/dem/test_dem_reference.py regenerates the first cycle this way).

Run:  NUMBA_CACHE_DIR=/tmp/numba_dem python scripts/make_dem_reference.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import dem_link
from dem_link.reference import save_reference

PARAMS = dict(n_spheres=1000, seed=2024, phi_start=0.3, phi_min=0.62, phi_max=(0.70, 0.80),
              cycles=10, strain_rate=1000.0, unload_strain_rate=300.0, sample_every=200)


def start(prm: dict) -> dem_link.Packing:
    """The prepared state every amplitude starts from: random at phi_start, then phi_min."""
    p = dem_link.random_packing(n_spheres=prm["n_spheres"], phi=prm["phi_start"], seed=prm["seed"])
    return dem_link.prepare(p, phi=prm["phi_min"])


def history(packing: dem_link.Packing, prm: dict, *, progress: bool = False):
    """The cyclic compressions of ``prm`` from ``packing``: (history, traces)."""
    return dem_link.cyclic_history(
        packing, phi_min=prm["phi_min"], phi_max=prm["phi_max"], cycles=prm["cycles"],
        strain_rate=prm["strain_rate"], unload_strain_rate=prm["unload_strain_rate"],
        sample_every=prm["sample_every"], progress=progress)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny run to test the script")
    ap.add_argument("--cycles", type=int, default=None,
                    help="only the first CYCLES cycles (the shipped file's, bit for bit)")
    ap.add_argument("--phi-max", type=float, nargs="+", default=None,
                    help="only these amplitudes, among the shipped file's")
    ap.add_argument("--threads", type=int, default=None, help="numba threads")
    ap.add_argument("--out", default=str(Path(dem_link.__file__).parent / "data"
                                         / "dem_reference.nc"))
    args = ap.parse_args()
    if args.threads:
        import numba
        numba.set_num_threads(args.threads)
    prm = dict(PARAMS)
    if args.quick:
        prm.update(n_spheres=200, cycles=2)
    if args.cycles is not None:
        prm["cycles"] = args.cycles
    if args.phi_max is not None:
        prm["phi_max"] = tuple(args.phi_max)
    t0 = time.perf_counter()
    hist, traces = history(start(prm), prm, progress=True)
    wall = time.perf_counter() - t0
    save_reference(hist, traces, args.out, extra_attrs={
        "script": "scripts/make_dem_reference.py", "wall_time_s": round(wall, 1),
        "script_parameters": json.dumps(prm)})
    size = Path(args.out).stat().st_size
    print(f"wrote {args.out}: {size / 1e6:.2f} MB, wall time {wall:.0f} s")
    print(hist["phi_J"].to_pandas().round(4))
    print(hist["coordination_J"].to_pandas().round(2))
    if prm["cycles"] <= 4:  # the free fit has four parameters
        return
    fit = dem_link.fit_stretched_exponential(hist, fixed={"tau": 1.0, "beta": 0.3})
    free = dem_link.fit_stretched_exponential(hist)
    print("stretched exponential with the seed's shape (tau = 1, beta = 0.3 fixed):")
    print(fit["value"].to_pandas(), fit["stderr"].to_pandas(), fit["reason"].to_pandas(), sep="\n")
    print("all four parameters free (ill-conditioned with 10 cycles):")
    print(free["value"].to_pandas(), free["stderr"].to_pandas(), free["reason"].to_pandas(), sep="\n")


if __name__ == "__main__":
    main()
