"""``montecarlo.scan``: one scene over a grid of parameters, as one Dataset.

A grid varies fields of the scene (walkers), of its protocol (temperature,
taps, ...) and of its landscape recipe (n_sites, step, ...), each named as the
field it changes (``SCAN_FIELDS``).

Points run in local processes by default, or on a Dask cluster when given a
``client``. Each point's seed derives from the scene's seed and the point's
values, taken as their field's type (temperature 1 is 1.0), so the result is
the same serially, in processes and on Dask, from Python, scene files and the
command line, and adding or reordering grid points never changes the others.
With ``store=`` every finished point is written to disk as it completes
(atomically, with a checksum), and a rerun with the same store computes only
the points still missing.
"""

from __future__ import annotations

import collections
import contextlib
import hashlib
import inspect
import itertools
import json
import logging
import multiprocessing
import os
import socket
import sys
import tempfile
import warnings
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Callable, NamedTuple

import numpy as np
import xarray as xr

from landscape import GENERATORS, Recipe, __version__
from _mesocompaction.checks import check_integer, check_real
from _mesocompaction.files import atomic_path
from _mesocompaction.progress import progress_bar
from _mesocompaction.seeding import point_seed

from .engines import ENGINE_CHOICES, plan, run
from .results import VARIABLE_ATTRS

__all__ = ["scan", "SCAN_FIELDS", "ScanField"]

log = logging.getLogger(__name__)


def _check_bool(name: str, value) -> bool:
    """``value`` as a ``bool``; only True and False (also numpy's) are accepted."""
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be True or False, got {value!r} ({type(value).__name__})")
    return bool(value)


class ScanField(NamedTuple):
    """A field a scan can vary.

    Attributes
    ----------
    part : {"scene", "protocol", "landscape"}
        What the field belongs to: the scene itself, the scene's protocol, or
        the parameters of the scene's landscape recipe.
    canonical : callable
        ``canonical(name, value)`` returns ``value`` as the field's Python type
        (float, int or bool) or raises TypeError naming ``name``.
    attrs : dict
        The attrs of the grid coordinate the field becomes.
    """

    part: str
    canonical: Callable[[str, object], object]
    attrs: dict


#: Fields a scan can vary, by the name of the field they change: one name, one field.
#: ``part`` says where it lives; a scene can vary those its protocol or recipe has.
SCAN_FIELDS = {
    "walkers": ScanField("scene", check_integer, {"units": "1", "long_name": "number of walkers"}),
    "realizations": ScanField("scene", check_integer, {"units": "1", "long_name": "landscape realizations"}),
    "temperature": ScanField("protocol", check_real, {"units": "epsilon", "long_name": "temperature (tap amplitude)"}),
    "temperature_before": ScanField("protocol", check_real,
                                    {"units": "epsilon", "long_name": "temperature before the jump"}),
    "temperature_after": ScanField("protocol", check_real,
                                   {"units": "epsilon", "long_name": "temperature after the jump"}),
    "taps": ScanField("protocol", check_integer, {"units": "1", "long_name": "number of taps"}),
    "taps_before": ScanField("protocol", check_integer, {"units": "1", "long_name": "taps before the jump"}),
    "taps_after": ScanField("protocol", check_integer, {"units": "1", "long_name": "taps after the jump"}),
    "taps_per_temperature": ScanField("protocol", check_integer,
                                      {"units": "1", "long_name": "taps at each temperature of the ramp"}),
    "cycles": ScanField("protocol", check_integer, {"units": "1", "long_name": "annealing cycles"}),
    "steps_per_tap": ScanField("protocol", check_integer, {"units": "1", "long_name": "Monte Carlo steps per tap"}),
    "quench": ScanField("protocol", _check_bool,
                        {"units": "1", "long_name": "zero-temperature relaxation after each tap"}),
    "n_sites": ScanField("landscape", check_integer, {"units": "1", "long_name": "number of sites"}),
    "step": ScanField("landscape", check_real, {"units": "epsilon", "long_name": "size of the Sinai increments"}),
    "drift": ScanField("landscape", check_real,
                       {"units": "epsilon per site", "long_name": "drift (minus the mean increment)"}),
    "depth": ScanField("landscape", check_real, {"units": "epsilon", "long_name": "mean trap depth"}),
    "correlation_length": ScanField("landscape", check_real,
                                    {"units": "site", "long_name": "correlation length of the energy"}),
    "amplitude": ScanField("landscape", check_real,
                           {"units": "epsilon", "long_name": "standard deviation of the energy"}),
}
_PARTS = ("scene", "protocol", "landscape")
#: Observables with a walker or a site dimension: points that differ in walkers or sites cannot share them.
_WALKER_OBSERVABLES = ("positions", "valleys")
_SITE_OBSERVABLES = ("occupation",)


def _point_scene(scene, point: dict):
    """The scene of one grid point: the point's fields replaced, and its own seed."""
    changes = {part: {k: v for k, v in point.items() if SCAN_FIELDS[k].part == part} for part in _PARTS}
    protocol = scene.protocol.replace(**changes["protocol"]) if changes["protocol"] else scene.protocol
    recipe = scene.landscape
    if changes["landscape"]:
        recipe = Recipe(generator=recipe.generator, params={**recipe.params, **changes["landscape"]})
    return scene.replace(landscape=recipe, protocol=protocol, seed=point_seed(scene.seed, point),
                         **changes["scene"])


def _compute_point(scene, point: dict, engine: str) -> xr.Dataset:
    """One grid point (runs in a worker process or on a Dask worker)."""
    return run(_point_scene(scene, point), engine=engine, progress=False)


def _unimportable_main() -> str | None:
    """The main module's file when spawned workers cannot import it (code read from
    stdin), else None (scripts, and Jupyter, whose main module has no file)."""
    path = getattr(sys.modules.get("__main__"), "__file__", None)
    return None if path is None or os.path.isfile(path) else path


def _init_worker(threads: int):
    import numba

    numba.set_num_threads(threads)


def _worker_ready() -> bool:
    """The probe task: a worker that runs it has started (imported the main module)."""
    return True


def _in_processes(scene, engine: str, points: list, todo: list, finished, workers: int, threads: int,
                  store) -> bool:
    """Compute the points ``todo`` in ``workers`` spawned processes, calling
    ``finished(i, ds)`` for each.

    Returns
    -------
    bool
        False when no worker could start (nothing computed), True when all finished.

    Raises
    ------
    RuntimeError
        When a worker died while computing (killed by the OS, or crashed).
    """
    context = multiprocessing.get_context("spawn")  # never fork a process running numba threads
    waiting = collections.deque(todo)
    running = {}  # future -> point index
    with ProcessPoolExecutor(workers, mp_context=context, initializer=_init_worker, initargs=(threads,)) as pool:
        probe = pool.submit(_worker_ready)  # first in the queue: it fails only if no worker starts

        def fill():  # one point per worker at most, so a dead worker's point is among `running`
            while waiting and len(running) < workers:
                future = pool.submit(_compute_point, scene, points[waiting[0]], engine)
                running[future] = waiting.popleft()

        try:
            fill()
            while running:
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                for future in done:
                    ds = future.result()
                    finished(running.pop(future), ds)
                fill()
        except BrokenProcessPool as exc:
            if probe.exception() is not None:  # not even the probe ran: no worker started
                return False
            for future in [f for f in running if f.exception() is None]:  # results that came with the break
                finished(running.pop(future), future.result())
            raise RuntimeError(_died_message([points[i] for i in sorted(running.values())], len(points),
                                             len(running) + len(waiting), store)) from exc
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
    return True


def _died_message(running: list, total: int, unfinished: int, store) -> str:
    """Why the scan stopped: the points that were running when a worker died, and what is kept."""
    if not running:
        which = "between points"
    elif len(running) == 1:
        which = f"while computing point {running[0]}"
    else:
        which = "while computing one of the points " + ", ".join(map(str, running))
    if store is None:
        kept = "; pass store= to keep finished points across reruns"
    else:
        kept = f", kept in {store}: a rerun with this store computes only the others"
    return (f"scan: a worker process died {which} (killed by the operating system, "
            f"e.g. for lack of memory, or crashed); {total - unfinished} of the {total} points "
            f"had finished{kept}. Rerun with workers=1 (one point at a time) or fewer walkers")


_CHECKSUM = "scan_checksum"  # the attr of a part that holds the SHA-256 of its contents


def _checksum(ds: xr.Dataset) -> str:
    """SHA-256 of a Dataset's contents.

    Covers every variable's and coordinate's name, dims, dtype, shape, bytes and
    attrs, and the Dataset's attrs (but ``scan_checksum`` itself).
    """
    digest = hashlib.sha256()

    def feed(value):
        array = np.asarray(value)
        if array.dtype.kind == "O":  # strings read back from netCDF: hash their text, not object pointers
            array = array.astype(str)
        for chunk in (array.dtype.str.encode(), repr(array.shape).encode(), array.tobytes()):
            digest.update(len(chunk).to_bytes(8, "little") + chunk)  # length first: no two inputs run together

    def feed_attrs(attrs):
        for key in sorted(k for k in attrs if k != _CHECKSUM):
            feed(key)
            feed(attrs[key])

    for name in sorted(ds.variables, key=str):
        variable = ds.variables[name]
        feed(str(name))
        feed(list(variable.dims))
        feed(variable.values)
        feed_attrs(variable.attrs)
    feed_attrs(ds.attrs)
    return digest.hexdigest()


class _Store:
    """Finished points as NetCDF files in ``<store>.parts/``, one per point, written
    atomically; the combined Dataset goes to ``<store>`` at the end.

    The parts folder records the scan it belongs to (``identity.json``: scene,
    engine and version) and is held under an exclusive lock (``.lock``) from
    opening to :meth:`close`. Every part carries the SHA-256 of its contents
    (attr ``scan_checksum``); a part that fails it or cannot be read is moved
    aside to ``<part>.corrupt`` with a warning, and its point computed again.

    Parameters
    ----------
    path : path
        The store: the file the combined Dataset is written to.
    identity : str
        The scan's identity, as JSON of a dict (scene, engine, version).

    Raises
    ------
    ValueError
        When ``path`` cannot be used (a directory, under a regular file, in a
        folder that cannot be written), or holds points of another scan.
    RuntimeError
        When another process holds the store.
    """

    def __init__(self, path, identity: str):
        self.path = Path(path)
        self.parts = self.path.with_name(self.path.name + ".parts")
        self.identity = identity
        self._check_usable()
        self._lock = self._take_lock()
        try:
            for stale in self.parts.glob(".*.tmp*"):  # left by a killed writer: under the lock none is being written
                stale.unlink()
            self._check_identity()
        except BaseException:
            self.close()
            raise

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self.close()

    def close(self):
        """Release the store for other scans."""
        os.close(self._lock)  # closing the file releases its flock

    def _unusable(self, why: str) -> ValueError:
        return ValueError(f"store {self.path} cannot be used: {why}; give another store path")

    def _check_usable(self):
        """Refuse a path the scan could not write, before any point is computed."""
        if self.path.is_dir():
            raise self._unusable(f"{self.path} is a directory (the store is the file the result is written to)")
        for folder in self.path.parents:
            if folder.exists():
                if not folder.is_dir():
                    raise self._unusable(f"{folder} is a file, not a folder")
                break
        if self.parts.exists() and not self.parts.is_dir():
            raise self._unusable(f"{self.parts}, the folder for its finished points, is a file")
        try:
            self.parts.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryFile(dir=self.path.parent):  # the combined file is written beside the store
                pass
        except OSError as exc:
            raise self._unusable(f"{exc.filename or self.path.parent} cannot be written ({exc.strerror})") from exc

    def _take_lock(self) -> int:
        """The open lock file, exclusively flock-ed; the OS releases it when this process dies, so
        a killed scan never blocks the next one."""
        import fcntl  # POSIX only (flock): on Windows a scan with a store stops here

        lock = self.parts / ".lock"
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise self._unusable(f"{lock} cannot be written ({exc.strerror})") from exc
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 200, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise RuntimeError(f"store {self.path} is in use by process {holder} (another scan writes to it, "
                               f"locked through {lock}); wait for it to finish, or give another store path") from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()} on {socket.gethostname()}".encode())  # for the refusal above
        return fd

    def _check_identity(self):
        """Refuse a parts folder of another scan (whether or not a point of this grid is in it);
        a new folder records this scan's identity."""
        record = self.parts / "identity.json"
        mine = json.loads(self.identity)
        if record.exists():
            try:
                theirs = json.loads(record.read_text())
            except (OSError, ValueError) as exc:
                raise self._unusable(f"{record}, the record of its scan, cannot be read ({exc})") from exc
            if theirs != mine:
                differ = [key for key in mine if theirs.get(key) != mine[key]] or ["identity"]
                raise ValueError(f"store {self.path} holds points of a different scan (another "
                                 f"{' and '.join(differ)}, recorded in {record}); give another store path, "
                                 f"or delete {self.path} and {self.parts} to start this scan there afresh")
        elif any(self.parts.glob("*.nc")):
            raise ValueError(f"store {self.path} holds points without a record of their scan ({record} is "
                             f"missing: written by an older version); give another store path, or delete "
                             f"{self.parts} to compute its points again")
        else:
            with atomic_path(record) as tmp:
                tmp.write_text(json.dumps(mine, indent=1))

    def _file(self, point: dict) -> Path:
        return self.parts / (hashlib.sha256(json.dumps(point, sort_keys=True).encode()).hexdigest()[:24] + ".nc")

    def _set_aside(self, path: Path, point: dict, why: str) -> None:
        """Move a damaged part out of the way (kept for a look) so that its point is computed again."""
        aside = path.with_name(path.name + ".corrupt")
        os.replace(path, aside)
        warnings.warn(f"scan: part {path} of store {self.path} is damaged ({why}); moved to {aside}, "
                      f"its point {point} will be recomputed", RuntimeWarning, stacklevel=4)

    def load(self, point: dict) -> xr.Dataset | None:
        """The stored Dataset of ``point``, or None when it is not stored (or was damaged)."""
        path = self._file(point)
        if not path.exists():
            return None
        try:
            with xr.open_dataset(path) as ds:
                ds = ds.load()
        except Exception as exc:  # damage shows as OSError, ValueError, KeyError, RuntimeError... from netCDF/HDF5
            first = str(exc).split(". ")[0].splitlines()  # xarray's "no matching IO backend" goes on for lines
            return self._set_aside(path, point, f"it cannot be read: {type(exc).__name__}: {first[0] if first else ''}")
        if ds.attrs.get(_CHECKSUM) != _checksum(ds):
            return self._set_aside(path, point, "its contents do not match their checksum" if _CHECKSUM in ds.attrs
                                   else "it has no checksum")
        if ds.attrs.get("scan_identity") != self.identity:  # a part copied in from another store
            raise ValueError(f"store {self.path} holds points of a different scan (part {path}: another scene, "
                             f"engine or version); give another store path, or delete {path}")
        ds.attrs = {k: v for k, v in ds.attrs.items() if k not in ("scan_identity", _CHECKSUM)}
        return ds

    def save(self, point: dict, ds: xr.Dataset):
        """Write ``point``'s Dataset with its checksum, atomically: a part file is always complete."""
        with atomic_path(self._file(point)) as tmp:
            ds.assign_attrs(scan_identity=self.identity).to_netcdf(tmp)
            with xr.open_dataset(tmp) as back:  # the checksum of what a load reads back, decoded
                checksum = _checksum(back.load())
            xr.Dataset(attrs={_CHECKSUM: checksum}).to_netcdf(tmp, mode="a")

    def finish(self, ds: xr.Dataset):
        """Write the combined Dataset to the store, atomically."""
        with atomic_path(self.path) as tmp:
            ds.to_netcdf(tmp)


def _scan_fields(scene) -> list:
    """The names in ``SCAN_FIELDS`` that ``scene`` has: its own, its protocol's and its recipe's."""
    protocol = scene.protocol.to_dict()
    recipe = (inspect.signature(GENERATORS[scene.landscape.generator]).parameters
              if isinstance(scene.landscape, Recipe) else {})
    has = {"scene": lambda name: name != "realizations" or isinstance(scene.landscape, Recipe),
           "protocol": protocol.__contains__, "landscape": recipe.__contains__}
    return [name for name, field in SCAN_FIELDS.items() if has[field.part](name)]


def _canonical_grid(scene, grid: dict) -> dict:
    """The grid checked, with every value as its field's type (``SCAN_FIELDS``)."""
    valid = _scan_fields(scene)
    if not grid:
        raise ValueError(f"scan needs at least one field to vary, among {', '.join(valid)} for this scene")
    out = {}
    for name, values in grid.items():
        if name not in valid:
            hint = ""
            needs_recipe = name in SCAN_FIELDS and SCAN_FIELDS[name].part == "landscape"
            if needs_recipe and not isinstance(scene.landscape, Recipe):
                hint = (" (a landscape parameter needs a landscape.Recipe as the scene's landscape: "
                        "in a scene file, give realizations)")
            raise ValueError(f"scan field must be one of {', '.join(map(repr, valid))} for this scene{hint}, "
                             f"got {name!r}")
        if isinstance(values, (str, bytes)) or not hasattr(values, "__len__") or len(values) == 0:
            raise ValueError(f"scan field {name} needs a non-empty sequence of values, got {values!r}")
        canonical = SCAN_FIELDS[name].canonical
        out[name] = [canonical(f"scan field {name}[{i}]", v) for i, v in enumerate(values)]
        if len(set(out[name])) != len(out[name]):
            raise ValueError(f"scan field {name} must not repeat values, got {out[name]}")
    return out


def _check_shared_shape(scene, points: list, scenes: list):
    """Refuse, before any work, a grid whose points would not share their coordinates: the
    sampled taps, and the walkers or sites of observables with such a dimension."""
    first = scenes[0]
    for point, other in zip(points, scenes):
        if other.sample_taps != first.sample_taps:
            raise ValueError(f"scan: point {point} samples other taps than point {points[0]} "
                             f"({len(other.sample_taps)} taps up to {other.sample_taps[-1]} vs "
                             f"{len(first.sample_taps)} up to {first.sample_taps[-1]}); the points of a scan "
                             f"must share them: give the scene samples=[...], a list of taps that every point reaches")
        for observables, field, dim in ((_WALKER_OBSERVABLES, "walkers", "walker"),
                                        (_SITE_OBSERVABLES, "n_sites", "site")):
            asked = [o for o in scene.observables if o in observables]
            if asked and getattr(other, field) != getattr(first, field):
                raise ValueError(f"scan over {field} cannot record {asked[0]} (the {dim} dimension would differ "
                                 f"between points)")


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
        threads. Ignored with ``client``. Workers import the main module: where
        they cannot start (code read from stdin, a script that scans without
        ``if __name__ == "__main__":``) the scan warns once and runs in this
        process. A worker that dies while computing (killed for lack of memory,
        or crashed) stops the scan with a RuntimeError naming the points that
        were running; the finished ones stay in ``store``.
    store : path, optional
        A NetCDF file for the result; every finished point is saved beside it
        (in ``<store>.parts/``) as it completes, so an interrupted scan resumes
        where it stopped when rerun with the same store. A store belongs to one
        scan (scene, engine and version, recorded in ``<store>.parts/identity.json``):
        another scan on it is refused (ValueError), as is a path that cannot be
        written, before any point starts. A running scan holds its store: a
        second scan on it is refused (RuntimeError) until the first ends or
        dies. A stored point that is damaged (it fails its checksum, or cannot
        be read) is moved aside to ``<part>.corrupt`` with a RuntimeWarning and
        computed again.
    progress : bool or None
        Progress bar over the points (None: when there are several).
    **grid : sequence
        Field name -> values. A field is named as what it changes, one name for
        one field (``SCAN_FIELDS``): walkers, a scalar field of the scene's
        protocol (temperature, taps, steps_per_tap, quench; temperature_before,
        taps_after... of a Jump; taps_per_temperature, cycles of an Annealing),
        or a parameter of the scene's landscape recipe (n_sites, step, drift of
        sinai; depth of traps; correlation_length, amplitude of gaussian_field),
        which needs a ``landscape.Recipe``. A name the scene lacks is refused
        (ValueError) listing those it has. Realizations can be scanned with a
        ``landscape.Recipe``: the result then keeps the quenched averages and
        their standard errors (NaN for one realization), not the per-realization
        variables. Samples are not scanned (every point must share the taps), nor
        are list and string fields. Dimensions appear in the order given. Each value
        is first converted to its field's type (``SCAN_FIELDS[name].canonical``):
        temperatures and recipe parameters but n_sites to float (1, 1.0 and
        ``np.float64(1.0)`` are the same point, with the same seed, store entry
        and float64 coordinate), counts to int (2.0 and 1e3 too, but 2.5 is
        refused, TypeError), quench to bool. The points must sample the same
        taps: a scan over taps needs the scene's ``samples`` as a list of taps
        that every point reaches, else it is refused (ValueError) before any
        point starts, as is a scan over walkers or n_sites with an observable
        per walker or per site.

    Examples
    --------
    >>> import landscape, montecarlo
    >>> scene = montecarlo.Scene(landscape=landscape.sinai(500, seed=1), walkers=200,
    ...                          protocol=montecarlo.Tapping(temperature=1.0, taps=100), seed=1)
    >>> montecarlo.scan(scene, temperature=[0.5, 1.0], workers=1).density.dims
    ('temperature', 'tap')
    """
    grid = _canonical_grid(scene, grid)
    if engine not in ENGINE_CHOICES:
        raise ValueError(f"engine must be one of {', '.join(map(repr, ENGINE_CHOICES))}, got {engine!r}")
    names = list(grid)
    values = list(grid.values())
    points = [dict(zip(names, combo)) for combo in itertools.product(*values)]
    scenes = [_point_scene(scene, point) for point in points]
    for point_scene in scenes:  # every point is checked (scene, engine, memory) before any work starts
        plan(point_scene, engine=engine)
    _check_shared_shape(scene, points, scenes)
    cores = os.cpu_count() or 1
    if workers is None:
        workers = min(cores, len(points))
    workers = check_integer("workers", workers, minimum=1)
    if progress is None:
        progress = len(points) > 1
    identity = json.dumps({"scene": scene.to_json(), "engine": engine, "version": __version__})
    with (_Store(store, identity) if store is not None else contextlib.nullcontext()) as saved:
        results = {}
        if saved is not None:
            for i, point in enumerate(points):
                ds = saved.load(point)
                if ds is not None:
                    results[i] = ds
            log.info("scan: %d of %d points already in %s", len(results), len(points), store)
        todo = [i for i in range(len(points)) if i not in results]

        with progress_bar(len(points), "scan", bool(progress), unit="point") as bar:
            bar.update(len(results))

            def finished(i, ds):
                results[i] = ds
                if saved is not None:
                    saved.save(points[i], ds)
                bar.update()

            if client is not None:
                from distributed import as_completed as dask_completed

                futures = {client.submit(_compute_point, scene, points[i], engine, pure=False): i for i in todo}
                for future in dask_completed(futures):
                    finished(futures[future], future.result())
            elif workers > 1 and len(todo) > 1:
                main = _unimportable_main()
                if main is not None:
                    warnings.warn(f"scan: the main module ({main}) cannot be imported by worker processes; "
                                  f"running the {len(todo)} points in this process", RuntimeWarning, stacklevel=2)
                elif not _in_processes(scene, engine, points, todo, finished, workers, max(1, cores // workers), store):
                    warnings.warn("scan: worker processes could not start (each imports the main module: a script "
                                  "must scan under `if __name__ == '__main__':`, or pass workers=1); running the "
                                  f"{len(todo)} points in this process", RuntimeWarning, stacklevel=2)
            for i in todo:  # workers == 1, a single point, or workers that could not start
                if i not in results:
                    finished(i, _compute_point(scene, points[i], engine))
        out = _combine(scene, names, values, [results[i] for i in range(len(points))])
        if saved is not None:
            saved.finish(out)
    return out


def _check_shared_coords(points: list, datasets: list):
    """Every point must have the first point's coordinates (taps, realizations, ...):
    combining them otherwise would pad the points with NaN and hide the mismatch."""
    first = datasets[0].indexes
    for point, ds in zip(points, datasets):
        for dim in sorted(set(first) | set(ds.indexes)):
            if dim not in first or dim not in ds.indexes or not ds.indexes[dim].equals(first[dim]):
                head = [x.indexes[dim][:4].tolist() if dim in x.indexes else None for x in (ds, datasets[0])]
                raise ValueError(f"scan: point {point} has other {dim!r} coordinates than point {points[0]} "
                                 f"(starting {head[0]} vs {head[1]}); the points of a scan must share them")


def _quenched_only(ds: xr.Dataset) -> xr.Dataset:
    """A point of a scan over realizations: its quenched averages and their standard errors
    (NaN for one realization), without the per-realization variables, whose lengths differ."""
    out = ds.drop_dims("realization")
    for name in ("energy", "density"):
        if f"{name}_quenched" in out and f"{name}_quenched_sem" not in out:
            out[f"{name}_quenched_sem"] = xr.full_like(out[f"{name}_quenched"], np.nan).assign_attrs(
                VARIABLE_ATTRS[f"{name}_quenched_sem"])
    return out


def _combine(scene, names, values, datasets) -> xr.Dataset:
    combos = list(itertools.product(*values))
    if "realizations" in names:
        datasets = [_quenched_only(ds) for ds in datasets]
    _check_shared_coords([dict(zip(names, combo)) for combo in combos], datasets)
    grid = np.empty(len(datasets), dtype=object)
    for i, (combo, ds) in enumerate(zip(combos, datasets)):
        ds = ds.drop_vars([n for n in names if n in ds.coords])
        grid[i] = ds.assign_coords({n: v for n, v in zip(names, combo)})
    nested = grid.reshape([len(v) for v in values]).tolist()
    out = xr.combine_nested(nested, concat_dim=names, data_vars="all", coords="different", compat="equals",
                            join="exact", combine_attrs="drop_conflicts").transpose(*names, ...)
    for n in names:
        out[n].attrs = dict(SCAN_FIELDS[n].attrs)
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
