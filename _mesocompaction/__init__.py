"""Private infrastructure shared by ``landscape``, ``montecarlo`` and ``dem_link``: argument
checks, seeding (one table of stream ids), provenance attrs and progress bars.

Nothing here is public API; the three packages import it, never the other way round.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("mesocompaction")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0+unknown"
