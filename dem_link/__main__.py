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

_DESCRIPTION = """\
A small cyclic-compression job: random spheres are compressed to phi_min, then
compressed to phi_max and back to phi_min, cycle after cycle; the jamming point
phi_J of every cycle is found from the pressure. phi is the solid volume
fraction (the fraction of the box the spheres fill, no unit)."""

_EPILOG = """\
outputs (in --out):
  dem_history.nc   jamming-point history over phi_max and cycle (NetCDF)
  dem_history.png  p* and C* against phi for each cycle, phi_J against the cycle

Counts may be written as integral floats (--n-spheres 1e3). A bad value prints
an error and exits with status 2; a run that stops (a blow-up, a box grown
too small for the neighbour cutoff) prints one "error:" line and exits 1."""


def _count(text: str):
    """A count as the command line gives it: an int, or a float for the checks to judge (1e3)."""
    try:
        return int(text)
    except ValueError:
        try:
            return float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None


def main(argv=None) -> int:
    """Run the job; return the exit status (2, with one ``error:`` line on stderr, for bad input)."""
    ap = argparse.ArgumentParser(prog="python -m dem_link", description=_DESCRIPTION, epilog=_EPILOG,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n-spheres", type=_count, default=300, metavar="N",
                    help="number of spheres, >= 2 (default %(default)s)")
    ap.add_argument("--cycles", type=_count, default=3, metavar="M",
                    help="compression cycles, >= 1 (default %(default)s)")
    ap.add_argument("--phi-min", type=float, default=0.60, metavar="PHI",
                    help="volume fraction [1] the spheres are first compressed to, and the lower turning "
                         "point of every cycle (default %(default)s)")
    ap.add_argument("--phi-max", type=float, nargs="+", default=[0.72], metavar="PHI",
                    help="volume fraction [1] of the upper turning point; several values run one history "
                         "each, from the same start (default 0.72)")
    ap.add_argument("--strain-rate", type=float, default=1000.0, metavar="RATE",
                    help="volumetric strain rate |d ln V / dt| of the compressions and decompressions "
                         "[1/s], > 0 (default %(default)g)")
    ap.add_argument("--sample-every", type=_count, default=100, metavar="STEPS",
                    help="recording interval [time steps], >= 1 (default %(default)s)")
    ap.add_argument("--seed", type=int, default=1, metavar="SEED",
                    help="seed of the random packing, an integer >= 0 (default %(default)s)")
    ap.add_argument("--out", default=".", metavar="DIR", help="output folder, created if missing (default .)")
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
    print(f"N={p.n_spheres}, {hist.sizes['cycle']} cycles, phi_min={args.phi_min}, "
          f"phi_max={args.phi_max}: {time.perf_counter() - t0:.1f} s")
    print(hist["phi_J"].to_pandas().round(4).to_string())
    print(f"wrote {out / 'dem_history.nc'} and {out / 'dem_history.png'}")


if __name__ == "__main__":
    sys.exit(main())
