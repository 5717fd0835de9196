"""``montecarlo.scan``: one scene over a grid of parameters, as one Dataset."""

from __future__ import annotations

import hashlib
import itertools
import json

import numpy as np
import xarray as xr

from ._progress import progress_bar
from .engines import run

__all__ = ["scan", "SCAN_FIELDS"]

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


def scan(scene, *, engine: str = "metropolis", progress: bool | None = None, **grid) -> xr.Dataset:
    """Run ``scene`` at every point of a grid and return one Dataset with the grid as dimensions.

    Parameters
    ----------
    scene : Scene
        The base scene; each point replaces the scanned fields.
    engine : str
        Passed to :func:`montecarlo.run`.
    progress : bool or None
        Progress bar over the points (None: when there are several); long
        runs show their own.
    **grid : sequence
        Field name -> values, for fields in ``SCAN_FIELDS`` that the scene's
        protocol has (e.g. temperature, steps_per_tap, quench) and walkers.
        Dimensions appear in the order given.

    Each point's seed derives from the scene's seed and the point's values.

    Examples
    --------
    >>> import landscape, montecarlo
    >>> scene = montecarlo.Scene(landscape=landscape.sinai(500, seed=1), walkers=200,
    ...                          protocol=montecarlo.Tapping(temperature=1.0, taps=100), seed=1)
    >>> montecarlo.scan(scene, temperature=[0.5, 1.0]).density.dims
    ('temperature', 'tap')
    """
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
    names = list(grid)
    values = [list(grid[n]) for n in names]
    points = list(itertools.product(*values))
    if progress is None:
        progress = len(points) > 1
    results = []
    with progress_bar(len(points), "scan", bool(progress), unit="point") as bar:
        for combo in points:
            point = dict(zip(names, (v.item() if hasattr(v, "item") else v for v in combo)))
            results.append(run(_point_scene(scene, point), engine=engine))
            bar.update()
    datasets = np.empty(len(points), dtype=object)
    for i, (combo, ds) in enumerate(zip(points, results)):
        ds = ds.drop_vars([n for n in names if n in ds.coords])
        datasets[i] = ds.assign_coords({n: v for n, v in zip(names, combo)})
    nested = datasets.reshape([len(v) for v in values]).tolist()
    out = xr.combine_nested(nested, concat_dim=names, data_vars="all", coords="different", compat="equals", join="outer",
                             combine_attrs="drop_conflicts").transpose(*names, ...)
    for n in names:
        out[n].attrs = dict(SCAN_FIELDS[n])
    out.attrs["scene"] = scene.to_json()
    out.attrs["seed_entropy"] = scene.to_dict()["seed_entropy"]
    out.attrs["scan_grid"] = json.dumps({n: v for n, v in zip(names, values)})
    return out
