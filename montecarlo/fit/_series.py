"""Bring a measured series from a CSV file into the fits."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import xarray as xr

__all__ = ["read_series"]


def read_series(path, *, time: str = "tap", value: str = "density", stderr: str | None = None,
                curve: str | None = None, units: str = "1", time_units: str = "tap",
                dim: str = "tap") -> xr.Dataset:
    """Read a measured compaction series from a CSV file with a header row.

    Columns: ``time`` (taps or cycles, integers >= 0 for :func:`model`), ``value`` (the
    measured quantity, e.g. a packing fraction, in ``units``), optionally ``stderr`` (its
    standard error, same units) and ``curve`` (e.g. the tap amplitude; every curve must
    have the same times). Other columns are ignored.

    Returns
    -------
    xarray.Dataset
        ``value`` (named after the column) over ``dim`` (and ``curve``), and ``stderr`` when
        given, each with ``units``; pass ``ds[value]`` as the data and ``ds["stderr"]`` as
        ``sigma`` of the fits.

    Examples
    --------
    >>> import tempfile, os
    >>> text = "tap,rho,err\\n0,0.580,0.001\\n10,0.592,0.001\\n100,0.601,0.001\\n"
    >>> path = os.path.join(tempfile.mkdtemp(), "series.csv")
    >>> _ = open(path, "w").write(text)
    >>> ds = read_series(path, value="rho", stderr="err")
    >>> ds.rho.dims, ds.tap.values.tolist(), float(ds.stderr[0])
    (('tap',), [0, 10, 100], 0.001)
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"path must be an existing CSV file, got {str(path)!r}")
    with open(path, newline="", encoding="utf-8") as handle:
        reader = csv.DictReader(handle)
        header = reader.fieldnames or []
        wanted = [c for c in (time, value, stderr, curve) if c is not None]
        missing = [c for c in wanted if c not in header]
        if missing:
            raise ValueError(f"{path.name} must have the columns {missing} (header: {header})")
        table = {c: [] for c in wanted}
        for line, row in enumerate(reader, start=2):
            for c in wanted:
                try:
                    number = float(row[c])
                except (TypeError, ValueError):
                    raise ValueError(f"{path.name}, line {line}, column {c!r}: not a number: {row[c]!r}") from None
                if not np.isfinite(number):
                    raise ValueError(f"{path.name}, line {line}, column {c!r}: must be finite, got {row[c]!r}")
                table[c].append(number)
    columns = {c: np.array(v) for c, v in table.items()}
    if columns[time].size == 0:
        raise ValueError(f"{path.name} holds no data rows")
    if stderr is not None and not np.all(columns[stderr] > 0):
        raise ValueError(f"{path.name}, column {stderr!r}: standard errors must be > 0")
    times = columns[time]
    if np.all(times == np.round(times)):
        times = times.astype(np.int64)
    time_attrs = {"units": time_units, "long_name": f"{time} (from {path.name})"}
    value_attrs = {"units": units, "long_name": f"{value} (from {path.name})"}
    if curve is None:
        order = np.argsort(times, kind="stable")
        if np.unique(times).size != times.size:
            raise ValueError(f"{path.name}, column {time!r}: a time appears twice (give curve= for several curves)")
        coords = {dim: (dim, times[order], time_attrs)}
        variables = {value: (dim, columns[value][order], value_attrs)}
        if stderr is not None:
            variables["stderr"] = (dim, columns[stderr][order], {"units": units, "long_name": "standard error"})
        return xr.Dataset(variables, coords=coords, attrs={"source": str(path)})
    labels = np.unique(columns[curve])
    grid = np.unique(times)
    shape = (labels.size, grid.size)
    values, errors, seen = np.full(shape, np.nan), np.full(shape, np.nan), np.zeros(shape, dtype=bool)
    for i in range(times.size):
        a, t = np.searchsorted(labels, columns[curve][i]), np.searchsorted(grid, times[i])
        if seen[a, t]:
            raise ValueError(f"{path.name}: {curve}={labels[a]:g}, {time}={grid[t]} appears twice")
        seen[a, t] = True
        values[a, t] = columns[value][i]
        if stderr is not None:
            errors[a, t] = columns[stderr][i]
    if not seen.all():
        a, t = np.argwhere(~seen)[0]
        raise ValueError(f"{path.name}: every curve must have the same times; {curve}={labels[a]:g} lacks "
                         f"{time}={grid[t]}")
    coords = {curve: (curve, labels, {"units": "1", "long_name": curve}), dim: (dim, grid, time_attrs)}
    variables = {value: ((curve, dim), values, value_attrs)}
    if stderr is not None:
        variables["stderr"] = ((curve, dim), errors, {"units": units, "long_name": "standard error"})
    return xr.Dataset(variables, coords=coords, attrs={"source": str(path)})
