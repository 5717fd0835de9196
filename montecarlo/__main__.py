"""Command line.

- ``python -m montecarlo demo [--out DIR]``: slow compaction on the built-in default scene;
- ``python -m montecarlo run SCENE.toml [--out DIR]``: a scene written as TOML;
- ``python -m montecarlo scan SCENE.toml --grid temperature=0.5,1,2 [--grid ...]
  [--store scan.nc] [--workers N] [--out DIR]``: a scan over a grid, resumable.
"""

from __future__ import annotations

import argparse
import sys
import time
from importlib import resources
from pathlib import Path

import matplotlib

from _mesocompaction.files import atomic_path, check_output_file, check_output_folder

matplotlib.use("Agg")

DEFAULT_SCENE = resources.files("montecarlo") / "scenes" / "default.toml"


def _run_file(path, out: Path, stem: str, progress: bool = True):
    from .engines import run
    from .plotting import plot_compaction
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
    if "density" in ds:
        written.append(_write_figure(plot_compaction(ds).figure, out / f"{stem}.png"))
    _print_table(ds, elapsed, written)
    return ds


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
    ints (``steps_per_tap=1,2``), and ``scan`` makes each value its field's type, so
    ``temperature=1,2`` is the same scan as ``temperature=[1.0, 2.0]`` in Python."""
    grid = {}
    for item in items:
        name, sep, values = item.partition("=")
        if not sep or not values:
            raise ValueError(f"--grid must read NAME=V1,V2,..., got {item!r}")
        words = values.split(",")
        try:
            grid[name] = [int(w) for w in words]
        except ValueError:
            try:
                grid[name] = [float(w) for w in words]
            except ValueError:
                raise ValueError(f"--grid {name} needs numbers, got {values!r}") from None
    return grid


def _scan_file(path, grid_items, store, workers, out: Path):
    from .plotting import plot_compaction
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
    if "density" in ds and list(grid) == ["temperature"] and "realization" not in ds.dims:
        _write_figure(plot_compaction(ds).figure, out / f"{stem}_scan.png")
    print(f"scan of {ds.attrs['scan_grid']} in {elapsed:.1f} s; wrote {written}")
    return ds


def _print_table(ds, elapsed, written):
    last = int(ds.tap[-1])
    print(f"\n{ds.attrs['engine']} run, {elapsed:.1f} s; final state after {last} taps:")
    print(f"{'temperature [epsilon]':>22} {'density nu':>11} {'energy [epsilon]':>17}")
    final = ds.isel(tap=-1)
    temps = final["temperature"].values.reshape(-1)
    for i, t in enumerate(temps):
        row = final if final["temperature"].ndim == 0 else final.isel(temperature=i)
        nu = f"{float(row['density']):11.4f}" if "density" in row else f"{'-':>11}"
        e = f"{float(row['energy']):17.4f}" if "energy" in row else f"{'-':>17}"
        print(f"{t:22g} {nu} {e}")
    print("wrote " + ", ".join(str(f) for f in written))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m montecarlo", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="slow compaction on the built-in default scene")
    demo.add_argument("--out", type=Path, default=Path("out"), help="output folder (default: out)")
    run_cmd = sub.add_parser("run", help="run a scene written as TOML")
    run_cmd.add_argument("scene", type=Path, help="the scene file")
    run_cmd.add_argument("--out", type=Path, default=Path("out"), help="output folder (default: out)")
    scan_cmd = sub.add_parser("scan", help="run a scene file over a grid of parameters")
    scan_cmd.add_argument("scene", type=Path, help="the scene file")
    scan_cmd.add_argument("--grid", action="append", default=[], metavar="NAME=V1,V2,...",
                          help="a scanned field and its values (repeat for more dimensions)")
    scan_cmd.add_argument("--store", type=Path, default=None,
                          help="NetCDF file; finished points are kept beside it so a rerun resumes")
    scan_cmd.add_argument("--workers", type=int, default=None, help="local worker processes (default: cores)")
    scan_cmd.add_argument("--out", type=Path, default=Path("out"), help="output folder (default: out)")
    args = parser.parse_args(argv)
    try:
        if args.command == "demo":
            with resources.as_file(DEFAULT_SCENE) as path:
                _run_file(path, args.out, "compaction")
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
