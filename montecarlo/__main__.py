"""Command line: ``python -m montecarlo demo|run SCENE.toml [--out DIR]``."""

from __future__ import annotations

import argparse
import sys
import time
from importlib import resources
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

DEFAULT_SCENE = resources.files("montecarlo") / "scenes" / "default.toml"


def _run_file(path, out: Path, stem: str, progress: bool = True):
    from .engines import run
    from .plotting import plot_compaction
    from .scans import scan
    from .scenefile import load_scene_file

    scene, options = load_scene_file(path)
    start = time.perf_counter()
    if options["grid"]:
        ds = scan(scene, engine=options["engine"], progress=progress, **options["grid"])
    else:
        ds = run(scene, engine=options["engine"], progress=progress)
    elapsed = time.perf_counter() - start
    out.mkdir(parents=True, exist_ok=True)
    ds.to_netcdf(out / f"{stem}.nc")
    if "density" in ds:
        ax = plot_compaction(ds)
        ax.figure.savefig(out / f"{stem}.png", dpi=120)
    _print_table(ds, elapsed, out, stem)
    return ds


def _print_table(ds, elapsed, out, stem):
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
    written = [f for f in (out / f"{stem}.nc", out / f"{stem}.png") if f.exists()]
    print("wrote " + ", ".join(str(f) for f in written))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m montecarlo", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="slow compaction on the built-in default scene")
    demo.add_argument("--out", type=Path, default=Path("out"), help="output folder (default: out)")
    run_cmd = sub.add_parser("run", help="run a scene written as TOML")
    run_cmd.add_argument("scene", type=Path, help="the scene file")
    run_cmd.add_argument("--out", type=Path, default=Path("out"), help="output folder (default: out)")
    args = parser.parse_args(argv)
    try:
        if args.command == "demo":
            with resources.as_file(DEFAULT_SCENE) as path:
                _run_file(path, args.out, "compaction")
        else:
            _run_file(args.scene, args.out, args.scene.stem)
    except (ValueError, TypeError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
