"""``montecarlo.scan``: one scene over a grid of parameters, as one Dataset.

Points run in local processes by default, or on a Dask cluster when given a
``client``. Each point's seed derives from the scene's seed and the point's
values, so the result is the same serially, in processes and on Dask, and
adding or reordering grid points never changes the others. With ``store=`` every
finished point is written to disk as it completes (atomically), and a rerun
with the same store computes only the points still missing.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import logging
import multiprocessing
import os
import sys
import warnings
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

import numpy as np
import xarray as xr

from landscape import __version__
from _mesocompaction.checks import check_integer

from _mesocompaction.progress import progress_bar
from .engines import ENGINE_CHOICES, run

__all__ = ["scan", "SCAN_FIELDS"]

log = logging.getLogger(__name__)

#: Fields a scan can vary (scene fields, and scalar fields of the scene's protocol),
#: with the attrs of the grid coordinate they become.
SCAN_FIELDS = {
    "walkers": {"units": "1", "long_name": "number of walkers"},
    "temperature": {"units": "epsilon", "long_name": "temperature (tap amplitude)"},
    "temperature_before": {"units": "epsilon", "long_name": "temperature before the jump"},
    "temperature_after": {"units": "epsilon", "long_name": "temperature after the jump"},
    "steps_per_tap": {"units": "1", "long_name": "Monte Carlo steps per tap"},
    "quench": {"units": "1", "long_name": "zero-temperature relaxation after each tap"},
}
_SCENE_FIELDS = ("walkers",)


def _point_seed(seed: np.random.SeedSequence, point: dict) -> np.random.SeedSequence:
    """The point's seed derives from the scene seed and the point's *values*, so adding
    or reordering grid points never changes the others."""
    digest = hashlib.sha256(json.dumps(point, sort_keys=True).encode()).digest()
    words = tuple(int.from_bytes(digest[i : i + 4], "little") for i in range(0, 16, 4))
    return np.random.SeedSequence(seed.entropy, spawn_key=tuple(seed.spawn_key) + words)


def _point_scene(scene, point: dict):
    protocol_changes = {k: v for k, v in point.items() if k not in _SCENE_FIELDS}
    protocol = scene.protocol.replace(**protocol_changes) if protocol_changes else scene.protocol
    scene_changes = {k: v for k, v in point.items() if k in _SCENE_FIELDS}
    return scene.replace(protocol=protocol, seed=_point_seed(scene.seed, point), **scene_changes)


def _compute_point(scene, point: dict, engine: str) -> xr.Dataset:
    """One grid point (runs in a worker process or on a Dask worker)."""
    return run(_point_scene(scene, point), engine=engine, progress=False)


def _main_importable() -> bool:
    """Whether spawned workers can import the main module (Jupyter and guarded scripts
    can; code read from stdin or ``-c`` cannot, and then the scan runs in-process)."""
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if path is None or os.path.isfile(path):
        return True
    log.warning("scan: the main module (%s) cannot be imported by worker processes; running in-process", path)
    return False


def _init_worker(threads: int):
    import numba

    numba.set_num_threads(threads)


class _Store:
    """Finished points as NetCDF files in ``<store>.parts/``, one per point, written
    atomically; the combined Dataset goes to ``<store>`` at the end."""

    def __init__(self, path, identity: str):
        self.path = Path(path)
        self.parts = self.path.with_name(self.path.name + ".parts")
        self.identity = identity
        self.parts.mkdir(parents=True, exist_ok=True)

    def _file(self, point: dict) -> Path:
        return self.parts / (hashlib.sha256(json.dumps(point, sort_keys=True).encode()).hexdigest()[:24] + ".nc")

    def load(self, point: dict):
        path = self._file(point)
        if not path.exists():
            return None
        with xr.open_dataset(path) as ds:
            ds = ds.load()
        if ds.attrs.get("scan_identity") != self.identity:
            raise ValueError(
                f"store {self.path} holds points of a different scan (another scene, engine or version); "
                "give another store path or delete it")
        del ds.attrs["scan_identity"]
        return ds

    def save(self, point: dict, ds: xr.Dataset):
        path = self._file(point)
        tmp = path.with_suffix(".tmp")
        ds.assign_attrs(scan_identity=self.identity).to_netcdf(tmp)
        os.replace(tmp, path)  # atomic: a part file is always complete

    def finish(self, ds: xr.Dataset):
        tmp = self.path.with_name(self.path.name + ".tmp")
        ds.to_netcdf(tmp)
        os.replace(tmp, self.path)


def _check_grid(scene, grid: dict):
    if not grid:
        raise ValueError(f"scan needs at least one field to vary, among {', '.join(SCAN_FIELDS)}")
    valid = [f for f in SCAN_FIELDS if f in _SCENE_FIELDS or f in scene.protocol.to_dict()]
    for name, values in grid.items():
        if name not in valid:
            raise ValueError(f"scan field must be one of {', '.join(map(repr, valid))} for this scene, got {name!r}")
        if isinstance(values, (str, bytes)) or not hasattr(values, "__len__") or len(values) == 0:
            raise ValueError(f"scan field {name} needs a non-empty sequence of values, got {values!r}")
        if len(set(values)) != len(values):
            raise ValueError(f"scan field {name} must not repeat values, got {list(values)}")
    if "walkers" in grid and "positions" in scene.observables:
        raise ValueError("scan over walkers cannot record positions (the walker dimension would differ)")


def scan(scene, *, engine: str = "metropolis", client=None, workers: int | None = None, store=None,
         progress: bool | None = None, **grid) -> xr.Dataset:
    """Run ``scene`` at every point of a grid and return one Dataset with the grid as dimensions.

    Parameters
    ----------
    scene : Scene
        The base scene; each point replaces the scanned fields.
    engine : str
        Passed to :func:`montecarlo.run`. With "auto" each point chooses; when the
        choices differ the attrs say ``engine="mixed"`` and list every point's
        engine (``engine_by_point``) and reason (``engine_reason_by_point``) in
        the grid's C order, as JSON.
    client : dask.distributed.Client, optional
        Run the points on this Dask cluster (the ``dask`` extra).
    workers : int, optional
        Local worker processes (default: one per core, at most one per point;
        1 runs in this process). Each worker gets an equal share of the numba
        threads. Ignored with ``client``.
    store : path, optional
        A NetCDF file for the result; every finished point is saved beside it
        (in ``<store>.parts/``) as it completes, so an interrupted scan resumes
        where it stopped when rerun with the same store.
    progress : bool or None
        Progress bar over the points (None: when there are several).
    **grid : sequence
        Field name -> values, for fields in ``SCAN_FIELDS`` that the scene's
        protocol has (e.g. temperature, steps_per_tap, quench) and walkers.
        Dimensions appear in the order given.

    Examples
    --------
    >>> import landscape, montecarlo
    >>> scene = montecarlo.Scene(landscape=landscape.sinai(500, seed=1), walkers=200,
    ...                          protocol=montecarlo.Tapping(temperature=1.0, taps=100), seed=1)
    >>> montecarlo.scan(scene, temperature=[0.5, 1.0], workers=1).density.dims
    ('temperature', 'tap')
    """
    _check_grid(scene, grid)
    if engine not in ENGINE_CHOICES:
        raise ValueError(f"engine must be one of {', '.join(map(repr, ENGINE_CHOICES))}, got {engine!r}")
    names = list(grid)
    values = [[v.item() if hasattr(v, "item") else v for v in grid[n]] for n in names]
    points = [dict(zip(names, combo)) for combo in itertools.product(*values)]
    for point in points:  # every point's scene is validated before any work starts
        _point_scene(scene, point)
    cores = os.cpu_count() or 1
    if workers is None:
        workers = min(cores, len(points))
    workers = check_integer("workers", workers, minimum=1)
    if progress is None:
        progress = len(points) > 1
    identity = json.dumps({"scene": scene.to_json(), "engine": engine, "version": __version__})
    saved = _Store(store, identity) if store is not None else None
    results = {}
    if saved is not None:
        for i, point in enumerate(points):
            ds = saved.load(point)
            if ds is not None:
                results[i] = ds
        log.info("scan: %d of %d points already in %s", len(results), len(points), store)
    todo = [i for i in range(len(points)) if i not in results]

    def finished(i, ds):
        results[i] = ds
        if saved is not None:
            saved.save(points[i], ds)

    with progress_bar(len(points), "scan", bool(progress), unit="point") as bar:
        bar.update(len(results))
        if client is not None:
            from distributed import as_completed as dask_completed

            futures = {client.submit(_compute_point, scene, points[i], engine, pure=False): i for i in todo}
            for future in dask_completed(futures):
                finished(futures[future], future.result())
                bar.update()
        elif workers == 1 or len(todo) <= 1 or not _main_importable():
            for i in todo:
                finished(i, _compute_point(scene, points[i], engine))
                bar.update()
        else:
            context = multiprocessing.get_context("spawn")  # never fork a process running numba threads
            try:
                with ProcessPoolExecutor(workers, mp_context=context, initializer=_init_worker,
                                         initargs=(max(1, cores // workers),)) as pool:
                    futures = {pool.submit(_compute_point, scene, points[i], engine): i for i in todo}
                    try:
                        for future in as_completed(futures):
                            finished(futures[future], future.result())
                            bar.update()
                    except BaseException:
                        pool.shutdown(wait=False, cancel_futures=True)
                        raise
            except BrokenProcessPool:
                # Spawned workers import the main module: a script without an
                # `if __name__ == "__main__":` guard, or one read from stdin, cannot
                # start them. Finish here rather than fail.
                warnings.warn("scan: worker processes could not start (run scans from a script under "
                              "`if __name__ == '__main__':`, or pass workers=1); running the remaining "
                              "points in this process", RuntimeWarning, stacklevel=2)
                for i in todo:
                    if i not in results:
                        finished(i, _compute_point(scene, points[i], engine))
                        bar.update()
    out = _combine(scene, names, values, [results[i] for i in range(len(points))])
    if saved is not None:
        saved.finish(out)
    return out


def _combine(scene, names, values, datasets) -> xr.Dataset:
    grid = np.empty(len(datasets), dtype=object)
    for i, (combo, ds) in enumerate(zip(itertools.product(*values), datasets)):
        ds = ds.drop_vars([n for n in names if n in ds.coords])
        grid[i] = ds.assign_coords({n: v for n, v in zip(names, combo)})
    nested = grid.reshape([len(v) for v in values]).tolist()
    out = xr.combine_nested(nested, concat_dim=names, data_vars="all", coords="different", compat="equals",
                            join="outer", combine_attrs="drop_conflicts").transpose(*names, ...)
    for n in names:
        out[n].attrs = dict(SCAN_FIELDS[n])
    out.attrs["scene"] = scene.to_json()
    out.attrs["seed_entropy"] = scene.to_dict()["seed_entropy"]
    out.attrs["scan_grid"] = json.dumps({n: v for n, v in zip(names, values)})
    engines = [ds.attrs["engine"] for ds in datasets]
    if len(set(engines)) > 1:  # engine "auto" chose per point: say which, in the grid's order
        out.attrs["engine"] = "mixed"
        out.attrs["engine_by_point"] = json.dumps(engines)
    if "engine_reason" in datasets[0].attrs:
        out.attrs["engine_reason_by_point"] = json.dumps([ds.attrs["engine_reason"] for ds in datasets])
    return out
