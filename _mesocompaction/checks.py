"""Input checks shared by every package of the toolkit.

Each helper raises a ``TypeError`` or ``ValueError`` whose message names the
field, the rule and the value, so bad input is refused before any work starts.
"""

from __future__ import annotations

import math
import numbers
import os

import numpy as np

__all__ = [
    "check_integer",
    "check_real",
    "check_choice",
    "check_memory",
    "available_memory",
    "format_bytes",
    "as_float_array",
]


#: The largest float whose integral neighbours are all floats too (2**53): a count
#: written as a float above it may not be the number meant, so it must be an int.
_EXACT_FLOAT_LIMIT = 2**53


def check_integer(name: str, value, *, minimum: int | None = None, maximum: int | None = None) -> int:
    """Return ``value`` as an ``int`` after checking it is an integer within bounds.

    A count may be written as a float with an integral value (``1e5``,
    ``np.float64(10.0)``), up to 2**53 in magnitude, where floats stop holding
    every integer. Other floats (1.5, NaN, infinities, 1e17), booleans, strings
    and other types are refused with a TypeError naming the field, the rule and
    the value; an integer outside the bounds with a ValueError.

    Parameters
    ----------
    name : str
        The field, for the messages.
    value : int, numpy integer, float or numpy float
        The count.
    minimum, maximum : int, optional
        Inclusive bounds.

    Returns
    -------
    int

    Raises
    ------
    TypeError
        When ``value`` is not an integer nor an integral float up to 2**53.
    ValueError
        When it lies outside the bounds.

    Examples
    --------
    >>> check_integer("walkers", 10, minimum=1)
    10
    >>> check_integer("taps", 1e5)
    100000
    """
    if isinstance(value, (float, np.floating)):
        if not math.isfinite(value) or not float(value).is_integer():
            raise TypeError(f"{name} must be an integer (a float only with an integral value, such as 1e5), "
                            f"got {value!r} ({type(value).__name__})")
        if abs(value) > _EXACT_FLOAT_LIMIT:
            raise TypeError(f"{name} must be written as an int above 2**53 = {_EXACT_FLOAT_LIMIT} (a float there "
                            f"does not hold every integer), got {value!r} ({type(value).__name__})")
    elif isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an integer, got {value!r} ({type(value).__name__})")
    value = int(value)
    if minimum is not None and value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    if maximum is not None and value > maximum:
        raise ValueError(f"{name} must be <= {maximum}, got {value}")
    return value


def check_real(
    name: str,
    value,
    *,
    positive: bool = False,
    nonnegative: bool = False,
    minimum: float | None = None,
    maximum: float | None = None,
    allow_inf: bool = False,
) -> float:
    """Return ``value`` as a ``float`` after checking it is a finite real number
    (within ``minimum`` and ``maximum``, inclusive, when given).

    >>> check_real("temperature", 0.5, positive=True)
    0.5
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {value!r} ({type(value).__name__})")
    value = float(value)
    if math.isnan(value):
        raise ValueError(f"{name} must not be NaN, got {value}")
    if math.isinf(value) and not allow_inf:
        raise ValueError(f"{name} must be finite, got {value}")
    if positive and not value > 0:
        raise ValueError(f"{name} must be > 0, got {value}")
    if nonnegative and not value >= 0:
        raise ValueError(f"{name} must be >= 0, got {value}")
    if minimum is not None and value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    if maximum is not None and value > maximum:
        raise ValueError(f"{name} must be <= {maximum}, got {value}")
    return value


def check_choice(name: str, value, choices) -> str:
    """Return ``value`` if it is one of ``choices``; the message lists them.

    >>> check_choice("boundary", "periodic", ("reflecting", "periodic"))
    'periodic'
    """
    if not isinstance(value, str) or value not in choices:
        valid = ", ".join(repr(c) for c in choices)
        raise ValueError(f"{name} must be one of {valid}, got {value!r}")
    return value


def available_memory() -> int:
    """Bytes of memory this process can still allocate (MemAvailable, else total RAM)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def format_bytes(n: float) -> str:
    """Human-readable size: ``format_bytes(3 * 2**30) == '3.0 GiB'``."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024
    raise AssertionError("unreachable")


def check_memory(name: str, needed_bytes: float, *, fraction: float = 0.8) -> None:
    """Refuse work whose arrays would not fit in memory, saying how much it needs.

    ``needed_bytes`` is the caller's estimate of what it will allocate; the
    limit is ``fraction`` of the memory available now.
    """
    limit = fraction * available_memory()
    if needed_bytes > limit:
        raise ValueError(
            f"{name} needs about {format_bytes(needed_bytes)} of memory, more than the "
            f"{format_bytes(limit)} available for it ({fraction:.0%} of free memory); "
            "use fewer walkers, sites or samples"
        )


def as_float_array(name: str, values, *, shape: tuple = (-1,), min_size: int = 1,
                   positive: bool = False) -> np.ndarray:
    """A read-only float64 copy of ``values``, checked for ``shape`` (-1: any length),
    size, finiteness and, with ``positive``, sign."""
    try:
        array = np.array(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be an array of real numbers: {exc}") from None
    if array.ndim != len(shape) or any(want not in (-1, got) for want, got in zip(shape, array.shape)):
        raise ValueError(f"{name} must have shape {shape} ({len(shape)}-D; -1: any length), "
                         f"got an array of shape {array.shape}")
    if array.size < min_size:
        raise ValueError(f"{name} must hold at least {min_size} values, got {array.size}")
    bad = ~np.isfinite(array)
    if bad.any():
        first = int(np.flatnonzero(bad.ravel())[0])
        raise ValueError(
            f"{name} must be finite everywhere, got {array.ravel()[first]} at index {first} "
            f"({int(bad.sum())} non-finite values)"
        )
    if positive and not np.all(array > 0):
        raise ValueError(f"{name} must be > 0 everywhere, got minimum {array.min()}")
    array.setflags(write=False)
    return array
