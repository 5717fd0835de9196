"""Command line of the compaction model.

  python -m montecarlo demo [--out DIR]
      slow compaction on the built-in default scene (about 15 s)
  python -m montecarlo run SCENE.toml [--out DIR]
      a scene written as TOML (examples/small_scene.toml shows the fields)
  python -m montecarlo scan SCENE.toml --grid temperature=0.5,1,2 [--grid ...]
                         [--store scan.nc] [--workers N] [--out DIR]
      a scan over a grid of scene fields, resumable from its store

Each writes a NetCDF result and a PNG figure under DIR and prints a summary. The density
nu is 0 for the loosest packing (walkers spread uniformly) and 1 for the densest (every
walker at the landscape's minimum); energies and temperatures are in landscape units
(epsilon).
"""

from __future__ import annotations

import argparse
import sys
import time
from importlib import resources
from pathlib import Path

import matplotlib
import numpy as np

from _mesocompaction.files import atomic_path, check_output_file, check_output_folder

matplotlib.use("Agg")

DEFAULT_SCENE = resources.files("montecarlo") / "scenes" / "default.toml"

#: The table's line on what the density means.
NU_LINE = "density nu: 0 = loosest (walkers uniform), 1 = densest (all walkers at the landscape's minimum)"


def _run_file(path, out: Path, stem: str, progress: bool = True, demo: bool = False):
    from .engines import run
    from .scans import scan
    from .scenefile import load_scene_file

    check_output_folder(out)  # before the run: an unusable --out must not cost the computation
    scene, options = load_scene_file(path)
    start = time.perf_counter()
    if options["grid"]:
        ds = scan(scene, engine=options["engine"], workers=1, progress=progress, **options["grid"])
    else:
        ds = run(scene, engine=options["engine"], progress=progress)
    elapsed = time.perf_counter() - start
    written = [_write_netcdf(ds, out / f"{stem}.nc")]
    figure = _demo_figure(ds) if demo else _figure(ds)
    if figure is not None:
        written.append(_write_figure(figure, out / f"{stem}.png"))
    _print_table(ds, elapsed, written)
    return ds


def _figure(ds):
    """The figure of ``plot_compaction`` for ``ds``, or None (saying why) where it has none."""
    from .plotting import plot_compaction

    if "density" not in ds:
        return None
    try:
        axes = plot_compaction(ds)
    except ValueError as exc:
        print(f"no figure: {exc}")
        return None
    return np.ravel(axes)[0].figure


def _demo_figure(ds):
    """The main job's figure: the curves, their log-law lines and what nu means."""
    from .plotting import NU_MEANING, plot_compaction

    ax = plot_compaction(ds, log_law=True)
    ax.set_title("Slow compaction from a loose start")
    ax.legend(title="tap amplitude", fontsize=8, loc="upper left")
    ax.text(0.98, 0.03, NU_MEANING, transform=ax.transAxes, ha="right", va="bottom", fontsize=8,
            bbox={"boxstyle": "round", "facecolor": "white", "alpha": 0.85})
    return ax.figure


def _write_netcdf(ds, path: Path) -> Path:
    """Write ``ds`` to ``path`` atomically (see ``atomic_path``); return ``path``."""
    with atomic_path(path) as tmp:
        ds.to_netcdf(tmp)
    return path


def _write_figure(fig, path: Path) -> Path:
    """Save ``fig`` as a PNG at ``path`` atomically; return ``path``."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120)
    return path


def _parse_grid(items) -> dict:
    """``["temperature=0.5,1,2"]`` -> ``{"temperature": [0.5, 1.0, 2.0]}``; all-integer values stay
    ints (``steps_per_tap=1,2``), true/false are booleans (``quench=false,true``), and ``scan``
    makes each value its field's type, so
    ``temperature=1,2`` is the same scan as ``temperature=[1.0, 2.0]`` in Python."""
    grid = {}
    for item in items:
        name, sep, values = item.partition("=")
        if not sep or not values:
            raise ValueError(f"--grid must read NAME=V1,V2,..., got {item!r}")
        words = values.split(",")
        if all(w.lower() in _BOOLEANS for w in words):  # quench=false,true
            grid[name] = [_BOOLEANS[w.lower()] for w in words]
            continue
        try:
            grid[name] = [int(w) for w in words]
        except ValueError:
            try:
                grid[name] = [float(w) for w in words]
            except ValueError:
                raise ValueError(f"--grid {name} needs numbers (or true/false), got {values!r}") from None
    return grid


_BOOLEANS = {"true": True, "false": False}


def _scan_file(path, grid_items, store, workers, out: Path):
    from .scans import scan
    from .scenefile import load_scene_file

    check_output_folder(out)  # before the scan: an unusable --out or --store must not cost it
    if store is not None:
        check_output_file(store, "--store")
    scene, options = load_scene_file(path)
    grid = {**options["grid"], **_parse_grid(grid_items)}
    if not grid:
        raise ValueError("scan needs a grid: give --grid NAME=V1,V2,... or a list of temperatures in the file")
    start = time.perf_counter()
    ds = scan(scene, engine=options["engine"], store=store, workers=workers, progress=True, **grid)
    elapsed = time.perf_counter() - start
    stem = Path(path).stem
    written = _write_netcdf(ds, out / f"{stem}_scan.nc")
    figure = _figure(ds)
    if figure is not None:
        _write_figure(figure, out / f"{stem}_scan.png")
    print(f"scan of {ds.attrs['scan_grid']} in {elapsed:.1f} s; wrote {written}")
    return ds


def _print_table(ds, elapsed, written):
    """The final density and energy at each temperature (quenched means over realizations)."""
    last = int(ds.tap[-1])
    final = ds.isel(tap=-1)
    columns = [final.get(f"{name}_quenched", final.get(name)) for name in ("density", "energy")]
    over = f", means over {ds.sizes['realization']} realizations" if "realization" in ds.dims else ""
    print(f"\n{ds.attrs['engine']} run, {elapsed:.1f} s; final state after {last} taps{over}:")
    if columns[0] is not None:
        print(NU_LINE)
    print(f"{'temperature [epsilon]':>22} {'density nu':>11} {'energy [epsilon]':>17}")
    temps = final["temperature"].values.reshape(-1)
    for i, t in enumerate(temps):
        cells = []
        for column, width in zip(columns, (11, 17)):
            if column is None:
                cells.append(f"{'-':>{width}}")
            else:
                value = column.isel(temperature=i) if "temperature" in column.dims else column
                cells.append(f"{float(value):{width}.4f}")
        print(f"{t:22g} {cells[0]} {cells[1]}")
    print("wrote " + ", ".join(str(f) for f in written))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m montecarlo", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, metavar="{demo,run,scan}")
    out_help = "output folder for the NetCDF result and the PNG figure (default: out)"
    demo = sub.add_parser("demo", help="slow compaction on the built-in default scene (about 15 s)",
                          description="Slow compaction from a loose start on the built-in default scene: a "
                                      "Sinai landscape of 10^4 sites, 10^4 walkers, 10^5 taps at tap amplitudes "
                                      "0.5, 1 and 2 epsilon. Writes compaction.nc and compaction.png (density "
                                      "against taps with the log-law reference lines) and prints the final "
                                      "densities.")
    demo.add_argument("--out", type=Path, default=Path("out"), metavar="DIR", help=out_help)
    run_cmd = sub.add_parser("run", help="run a scene written as TOML",
                             description="Run a scene written as TOML (see examples/small_scene.toml) and write "
                                         "SCENE.nc and SCENE.png under the output folder.")
    run_cmd.add_argument("scene", type=Path, help="the scene file (TOML)")
    run_cmd.add_argument("--out", type=Path, default=Path("out"), metavar="DIR", help=out_help)
    scan_cmd = sub.add_parser("scan", help="run a scene file over a grid of parameters",
                              description="Run a scene file at every point of a grid of its fields and write "
                                          "SCENE_scan.nc and SCENE_scan.png under the output folder. With "
                                          "--store, finished points are kept and a rerun computes only the "
                                          "missing ones.")
    scan_cmd.add_argument("scene", type=Path, help="the scene file (TOML)")
    scan_cmd.add_argument("--grid", action="append", default=[], metavar="NAME=V1,V2,...",
                          help="a scanned field and its values in the field's units (temperature in epsilon, "
                               "steps_per_tap in steps, walkers as a count); repeat for more dimensions")
    scan_cmd.add_argument("--store", type=Path, default=None, metavar="FILE",
                          help="NetCDF file of the scan; finished points are kept beside it so a rerun resumes "
                               "(default: none)")
    scan_cmd.add_argument("--workers", type=int, default=None, metavar="N",
                          help="number of local worker processes (default: one per core)")
    scan_cmd.add_argument("--out", type=Path, default=Path("out"), metavar="DIR", help=out_help)
    args = parser.parse_args(argv)
    try:
        if args.command == "demo":
            with resources.as_file(DEFAULT_SCENE) as path:
                _run_file(path, args.out, "compaction", demo=True)
        elif args.command == "scan":
            _scan_file(args.scene, args.grid, args.store, args.workers, args.out)
        else:
            _run_file(args.scene, args.out, args.scene.stem)
    except (ValueError, TypeError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
