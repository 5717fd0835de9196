"""Provenance attrs, built in one place for every result the toolkit returns.

Attrs hold only strings and numbers, so every result can be written to NetCDF.
"""

from __future__ import annotations

from . import __version__

#: The software name recorded in every result.
SOFTWARE = "mesocompaction"


def provenance(title: str, function: str, **extra) -> dict:
    """The attrs every result carries: title, software, version and the function that
    made it, followed by ``extra`` (seed entropy, parameters as JSON, ...).

    >>> provenance("DEM trace", "dem_link.run")["software"]
    'mesocompaction'
    """
    return {"title": title, "software": SOFTWARE, "version": __version__, "function": function, **extra}
