"""Small validation helpers shared by the public dataclasses (private)."""

from __future__ import annotations

import math
import numbers

import numpy as np


def real(name: str, value, *, positive: bool = False, nonneg: bool = False,
         minimum: float | None = None, maximum: float | None = None,
         strict_max: bool = False) -> float:
    """Return ``value`` as a finite float or raise naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {value!r} "
                        f"({type(value).__name__})")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if positive and not v > 0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    if nonneg and not v >= 0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    if minimum is not None and v < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value!r}")
    if maximum is not None and (v >= maximum if strict_max else v > maximum):
        op = "<" if strict_max else "<="
        raise ValueError(f"{name} must be {op} {maximum}, got {value!r}")
    return v


def integer(name: str, value, *, minimum: int | None = None) -> int:
    """Return ``value`` as an int or raise naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an integer, got {value!r} "
                        f"({type(value).__name__})")
    v = int(value)
    if minimum is not None and v < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value!r}")
    return v


def array(name: str, value, shape: tuple, *, positive: bool = False) -> np.ndarray:
    """Return a read-only float64 copy of ``value`` with ``shape`` (-1: any)."""
    try:
        a = np.array(value, dtype=np.float64, copy=True)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be an array of real numbers: {exc}") from None
    if a.ndim != len(shape) or any(s != -1 and s != t for s, t in zip(shape, a.shape)):
        raise ValueError(f"{name} must have shape {shape} (-1: any), got {a.shape}")
    if not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a))[0]
        raise ValueError(f"{name} must be finite; entry {tuple(bad)} is {a[tuple(bad)]}")
    if positive and a.size and not np.all(a > 0):
        raise ValueError(f"{name} must be > 0; minimum is {a.min()}")
    a.setflags(write=False)
    return a
