"""Generate the shipped DEM reference history ``dem_link/data/dem_reference.nc``.

Parameters (recorded in the file's attrs ``parameters``, ``script_parameters`` and
``shear_parameters``):
  N = 500 spheres, the seed's material (mean radius 1 mm, w = 3, 2000 kg/m^3,
  k_n = 5e8 kg/s^2, gamma_n = 1 kg/s, gamma_b = 0.1 kg/s), default time step
  (shortest contact time / 50, 2.03e-9 s). Three independent packings, seeds
  2024, 2025 and 2026: each a random start at phi = 0.3, fast preparation to
  phi_min = 0.64 and relaxation (20000 steps). From each prepared packing, for
  each amplitude phi_max in (0.70, 0.73, 0.76, 0.80): 30 cycles of isotropic
  compression to phi_max at a volumetric strain rate of 5000 1/s (strain 1e-5 per
  step) and decompression to phi_min at 1000 1/s (2e-6 per step), sampled every
  200 steps; phi_J by the p* = 1e-5 threshold (dem_link.jamming), through
  dem_link.cyclic_histories: phi_J over (phi_max, packing, cycle) and its mean and
  standard error over the packings (sample std, ddof = 1, / sqrt(3)). The traces
  (trace_* over (phi_max, sample)) are those of packing 0 only, which keeps the
  file small (0.67 MB).
  Shear-jamming series (variables shear_*): every prepared packing brought to
  phi in (0.62, 0.63, 0.635, 0.64, 0.645, 0.65) (1000 1/s), relaxed 100000 steps
  (2e-4 s; after the default 20000, p* is still about 1.3e-5 at 0.64, above the
  threshold, and the shear would count as jammed at once: after 100000 it is about
  5e-8), then sheared at constant volume at a deviatoric strain rate of 1000 1/s up
  to a deviatoric strain of 0.5 (dem_link.shear_jamming_series): shear_eps_sj over
  (shear_phi, packing), NaN where not jammed by 0.5, its mean and standard error
  over the packings.

Why these numbers: all of it must run in about 35 minutes on one numba thread
(about 1.2e7 particle-steps/s dense, measured here: one cycle to 0.80, 131 633
steps of 500 spheres, in 5.6 s). The steps grow as sum over amplitudes of
ln(phi_max/phi_min) x (1/rate_load + 1/rate_unload) / dt x cycles x packings, so
  - N = 500 rather than 1000 (half the cost per step; three packings of 500 give
    error bars, one of 1000 none);
  - phi_min = 0.64, 0.01 to 0.02 below every phi_J (0.655-0.665), the smallest
    safe unloading depth (0.62 would cost 30 % more);
  - a fast loading (5000 1/s): phi_J is read on the unloading only;
  - an unloading at 1000 1/s, not 300 1/s: phi_J comes out about 0.004 lower than
    quasi-static (1000 1/s vs 200 1/s), the same shift for every amplitude and
    cycle, so the trend over the cycles and amplitudes is kept; 300 1/s would
    take three times as long.
  Together about 3.3e7 steps of 500 spheres, 23 minutes; the shear series about 2
  minutes more.

Measured run time (attrs ``wall_time_s``, ``wall_time_history_s``): 1262 s on one
numba thread under ``nice``, 1114 s of it the histories and 148 s the shear series,
on 2 cores shared with other work (load average 2.4 to 4.8; a first run of the same
histories under a heavier load took 1483 s, with the same numbers bit for bit).

``--cycles M --phi-max A --packings K`` makes the first M cycles of amplitude A of
the first K packings only: the same numbers, bit for bit, as in the full file, since
every amplitude of a packing starts from that packing's prepared state and a cycle
does not depend on the later ones (tests/dem/test_dem_reference.py regenerates the
first cycle of packing 0 this way). ``--checkpoints DIR`` checkpoints every run
there; run again after an interruption, it continues them (dem_link.cyclic_history).

Run:  NUMBA_CACHE_DIR=/tmp/numba_dem NUMBA_NUM_THREADS=1 nice python
      scripts/make_dem_reference.py --threads 1 --checkpoints /tmp/dem_ref_ck [--quick]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import xarray as xr

import dem_link
from dem_link.reference import save_reference

PARAMS = dict(n_spheres=500, seeds=(2024, 2025, 2026), phi_start=0.3, phi_min=0.64,
              phi_max=(0.70, 0.73, 0.76, 0.80), cycles=30, strain_rate=5000.0,
              unload_strain_rate=1000.0, sample_every=200)

#: The shear-jamming series of every prepared packing (dem_link.shear_jamming_series).
SHEAR = dict(phi=(0.62, 0.63, 0.635, 0.64, 0.645, 0.65), strain_rate=1000.0, max_strain=0.5,
             relax_steps=100000)


def start(prm: dict, seed: int) -> dem_link.Packing:
    """The prepared state of packing ``seed``: random at phi_start, then phi_min."""
    p = dem_link.random_packing(n_spheres=prm["n_spheres"], phi=prm["phi_start"], seed=seed)
    return dem_link.prepare(p, phi=prm["phi_min"])


def history(starts: list, prm: dict, *, progress: bool = False, checkpoint_prefix=None):
    """The cyclic compressions of ``prm`` from each of ``starts``: (history, traces)."""
    return dem_link.cyclic_histories(
        starts, phi_min=prm["phi_min"], phi_max=prm["phi_max"], cycles=prm["cycles"],
        strain_rate=prm["strain_rate"], unload_strain_rate=prm["unload_strain_rate"],
        sample_every=prm["sample_every"], progress=progress,
        checkpoint_prefix=checkpoint_prefix)


def shear_series(starts: list, shear: dict) -> xr.Dataset:
    """The shear-jamming series ``shear`` of each of ``starts``, as ``shear_*`` variables.

    Over (``shear_phi``, ``packing``): ``shear_eps_sj``, ``shear_p_star_end`` and
    ``shear_coordination_end``; over ``shear_phi``: ``shear_eps_sj_mean`` and
    ``shear_eps_sj_stderr`` (NaN where a packing did not jam by max_strain).
    """
    runs = [dem_link.shear_jamming_series(p, **shear) for p in starts]
    ds = xr.concat(runs, dim="packing", combine_attrs="override").transpose("phi", "packing")
    ds = ds.rename({"phi": "shear_phi", **{name: f"shear_{name}" for name in ds.data_vars}})
    ds["shear_phi"].attrs["long_name"] = "volume fraction of the sheared packing"
    n = len(starts)
    eps = ds["shear_eps_sj"]
    ds["shear_eps_sj_mean"] = eps.mean("packing", skipna=False).assign_attrs(
        units="1", long_name=f"mean over the {n} packings of the shear-jamming strain "
                             "(NaN: a packing not jammed by max_strain)")
    ds["shear_eps_sj_stderr"] = (eps.std("packing", ddof=1, skipna=False) / np.sqrt(n)
                                 ).assign_attrs(
        units="1", long_name="standard error of shear_eps_sj_mean: sample standard "
                             f"deviation over the packings (ddof = 1) / sqrt({n})")
    for name in ("shear_eps_sj", "shear_p_star_end", "shear_coordination_end"):
        ds[name].attrs["long_name"] = "shear series: " + ds[name].attrs["long_name"]
    ds.attrs = {"shear_parameters": runs[0].attrs["parameters"]}
    return ds


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny run to test the script")
    ap.add_argument("--cycles", type=int, default=None,
                    help="only the first CYCLES cycles (the shipped file's, bit for bit)")
    ap.add_argument("--phi-max", type=float, nargs="+", default=None,
                    help="only these amplitudes, among the shipped file's")
    ap.add_argument("--packings", type=int, default=None,
                    help="only the first PACKINGS packings (the shipped file's, bit for bit)")
    ap.add_argument("--no-shear", action="store_true", help="leave the shear series out")
    ap.add_argument("--checkpoints", default=None,
                    help="checkpoint the runs in this folder (and continue those there)")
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
    if args.packings is not None:
        if not 1 <= args.packings <= len(PARAMS["seeds"]):
            ap.error(f"--packings must be 1 to {len(PARAMS['seeds'])}, got {args.packings}")
        prm["seeds"] = PARAMS["seeds"][:args.packings]
    prefix = None
    if args.checkpoints is not None:
        Path(args.checkpoints).mkdir(parents=True, exist_ok=True)
        prefix = str(Path(args.checkpoints) / "dem_reference")
    t0 = time.perf_counter()
    starts = [start(prm, s) for s in prm["seeds"]]
    hist, traces = history(starts, prm, progress=True, checkpoint_prefix=prefix)
    wall_history = time.perf_counter() - t0
    attrs = {"script": "scripts/make_dem_reference.py", "script_parameters": json.dumps(prm),
             "wall_time_history_s": round(wall_history, 1)}
    if not args.no_shear:
        shear = shear_series(starts, SHEAR)
        attrs.update(shear.attrs)
        hist = hist.merge(shear, combine_attrs="override")
    wall = time.perf_counter() - t0
    attrs["wall_time_s"] = round(wall, 1)
    save_reference(hist, traces, args.out, extra_attrs=attrs)
    size = Path(args.out).stat().st_size
    print(f"wrote {args.out}: {size / 1e6:.2f} MB, wall time {wall:.0f} s "
          f"({wall_history:.0f} s for the histories)")
    with np.printoptions(linewidth=150):
        for name in ("phi_J_mean", "phi_J_stderr", "coordination_J_mean"):
            print(name, hist[name].to_pandas().round(4), sep="\n")
        if not args.no_shear:
            print(hist[["shear_eps_sj_mean", "shear_eps_sj_stderr"]].to_pandas())
    if prm["cycles"] <= 4:  # the free fit has four parameters
        return
    fit = dem_link.fit_stretched_exponential(hist[["phi_J_mean", "phi_J_stderr"]].rename(
        phi_J_mean="phi_J"), fixed={"beta": 0.3})
    print("stretched exponential of phi_J_mean (sigma = phi_J_stderr, beta = 0.3 fixed):")
    print(fit["value"].to_pandas(), fit["stderr"].to_pandas(), fit["reason"].to_pandas(), sep="\n")


if __name__ == "__main__":
    main()
