"""Scenes written as TOML files (see README, "Scene files").

A scene file has top-level keys for the scene (``walkers``, ``start``,
``observables``, ``samples``, ``seed``, ``engine``, ``realizations``) and two
tables: ``[landscape]`` (``generator = "sinai"`` (or "traps",
"gaussian_field") with its parameters, or ``file = "energies.npy"`` with
``boundary``) and ``[protocol]`` (``kind = "tapping"``, "schedule",
"annealing" or "jump" with its fields). With ``realizations = R`` the
landscape table is a recipe (no ``seed``: realizations derive theirs from the
scene's). A list of temperatures for tapping runs a scan over them. Unknown
keys are refused, so a typo never passes silently.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np

import landscape as _landscape

from .engines import ENGINE_CHOICES
from .protocols import PROTOCOLS
from .scene import Scene

__all__ = ["load_scene_file"]

GENERATORS = _landscape.GENERATORS
_SCENE_KEYS = {"walkers", "start", "observables", "samples", "seed", "engine", "landscape", "protocol",
               "realizations"}


def _check_keys(table: dict, allowed, where: str):
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise ValueError(f"{where}: unknown keys {unknown}; allowed: {sorted(allowed)}")


def _load_energy(name, base: Path) -> np.ndarray:
    """The energies of ``[landscape] file = name`` (a ``.npy`` file, relative to the scene file's folder)."""
    if not isinstance(name, str):
        raise TypeError(f"[landscape] file must be a path string, got {name!r} ({type(name).__name__})")
    path = base / name
    try:
        energy = np.load(path)  # allow_pickle=False: a scene file never runs pickled code
    except FileNotFoundError:
        raise ValueError(f"[landscape] file {path}: no such file") from None
    except OSError as exc:
        raise ValueError(f"[landscape] file {path} cannot be read: {exc.strerror or exc}") from None
    except (ValueError, EOFError) as exc:
        # np.load's own messages do not name the file.
        raise ValueError(f"[landscape] file {path} must be a NumPy .npy file of energies: {exc}") from None
    if not isinstance(energy, np.ndarray):
        energy.close()
        raise ValueError(f"[landscape] file {path} must be a .npy file holding one array, got an .npz archive")
    return energy


def _build_landscape(table: dict, base: Path, recipe: bool):
    table = dict(table)
    if "file" in table:
        _check_keys(table, {"file", "boundary"}, "[landscape] with file")
        return _landscape.Landscape(energy=_load_energy(table["file"], base),
                                    boundary=table.get("boundary", "reflecting"))
    name = table.pop("generator", None)
    if name not in GENERATORS:
        raise ValueError(f"[landscape] generator must be one of {sorted(GENERATORS)} (or give file=), got {name!r}")
    if recipe:
        return _landscape.Recipe(generator=name, params=table)
    try:
        return GENERATORS[name](**table)
    except TypeError as exc:
        raise ValueError(f"[landscape] {exc}") from None


def load_scene_file(path) -> tuple[Scene, dict]:
    """Read a TOML scene file: returns the scene and the run options.

    The options are ``engine`` and ``grid`` (the scanned fields, e.g. a list
    of temperatures; empty for a single run).
    """
    path = Path(path)
    with open(path, "rb") as fh:
        doc = tomllib.load(fh)
    _check_keys(doc, _SCENE_KEYS, str(path))
    for table in ("landscape", "protocol"):
        if not isinstance(doc.get(table), dict):
            raise ValueError(f"{path}: a [{table}] table is required")
    ls = _build_landscape(doc["landscape"], path.parent, recipe="realizations" in doc)
    protocol_table = dict(doc["protocol"])
    kind = protocol_table.pop("kind", "tapping")
    if kind not in PROTOCOLS:
        raise ValueError(f"[protocol] kind must be one of {sorted(PROTOCOLS)}, got {kind!r}")
    grid = {}
    if kind == "tapping" and isinstance(protocol_table.get("temperature"), list):
        if not protocol_table["temperature"]:
            raise ValueError("[protocol] temperature must be a number or a non-empty list of numbers "
                             "(one scan point each), got []")
        grid["temperature"] = protocol_table["temperature"]
        protocol_table["temperature"] = grid["temperature"][0]
    try:
        protocol = PROTOCOLS[kind](**protocol_table)
    except TypeError as exc:
        raise ValueError(f"[protocol] {exc}") from None
    fields = {k: doc[k] for k in ("walkers", "start", "observables", "samples", "seed", "realizations") if k in doc}
    scene = Scene(landscape=ls, protocol=protocol, **fields)
    engine = doc.get("engine", "metropolis")
    if engine not in ENGINE_CHOICES:
        raise ValueError(f"engine must be one of {', '.join(map(repr, ENGINE_CHOICES))}, got {engine!r}")
    return scene, {"engine": engine, "grid": grid}
