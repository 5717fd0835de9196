"""``python -m dem_link``: a small cyclic-compression job on the defaults.

Writes ``dem_history.nc`` (jamming-point history over phi_max and cycle) and
``dem_history.png`` (p* and C* against phi for each cycle, phi_J against the
cycle) into ``--out``.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time

import dem_link
from _mesocompaction.files import atomic_path, check_output_folder
from dem_link.plotting import plot_history


def main(argv=None) -> int:
    """Run the job; return the exit status (2, with one ``error:`` line on stderr, for bad input)."""
    ap = argparse.ArgumentParser(prog="python -m dem_link", description=__doc__.splitlines()[0])
    ap.add_argument("--n-spheres", type=int, default=300, help="number of spheres (default 300)")
    ap.add_argument("--cycles", type=int, default=3, help="compression cycles (default 3)")
    ap.add_argument("--phi-min", type=float, default=0.60)
    ap.add_argument("--phi-max", type=float, nargs="+", default=[0.72])
    ap.add_argument("--strain-rate", type=float, default=1000.0,
                    help="volumetric strain rate [1/s] (default 1000)")
    ap.add_argument("--sample-every", type=int, default=100)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", default=".", help="output folder (default .)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    try:
        _run(args)
    except (ValueError, TypeError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:  # the run itself stopped (a blow-up, a box that became too small)
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


def _run(args):
    out = check_output_folder(args.out)  # before the DEM work: an unusable --out must not cost it
    t0 = time.perf_counter()
    p = dem_link.random_packing(n_spheres=args.n_spheres, phi=0.3, seed=args.seed)
    p = dem_link.prepare(p, phi=args.phi_min)
    hist, traces = dem_link.cyclic_history(
        p, phi_min=args.phi_min, phi_max=args.phi_max, cycles=args.cycles,
        strain_rate=args.strain_rate, sample_every=args.sample_every,
        progress=not args.quiet)
    with atomic_path(out / "dem_history.nc") as tmp:
        hist.to_netcdf(tmp)
    with atomic_path(out / "dem_history.png") as tmp:
        plot_history(traces, hist, tmp)
    print(f"N={args.n_spheres}, {args.cycles} cycles, phi_min={args.phi_min}, "
          f"phi_max={args.phi_max}: {time.perf_counter() - t0:.1f} s")
    print(hist["phi_J"].to_pandas().round(4).to_string())
    print(f"wrote {out / 'dem_history.nc'} and {out / 'dem_history.png'}")


if __name__ == "__main__":
    sys.exit(main())
