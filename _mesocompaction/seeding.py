"""One seed argument everywhere: ``int | numpy.random.SeedSequence | None``.

Streams derive from identity, never from call order: a consumer asks for the
stream of a named child (a walker, a realization, a scan point) through
``SeedSequence.spawn_key``-style keys, so adding children leaves the others
unchanged.
"""

from __future__ import annotations

import hashlib
import json
import numbers

import numpy as np

__all__ = ["STREAMS", "as_seed_sequence", "seed_entropy", "child_key", "child_seed", "walker_key", "point_seed"]

#: What each child stream of a scene's seed is for: the first word of its spawn-key path.
#: Realization r builds its landscape from ("landscape", r) and seeds its walkers from
#: ("walkers", r); the walkers of a scene with one fixed landscape use the seed itself.
#: A scan point's seed is the scene's seed extended by four words hashed from the point's
#: values (``point_seed``), so it needs no id here.
STREAMS = {"landscape": 0, "walkers": 1}


def as_seed_sequence(seed, *, name: str = "seed") -> np.random.SeedSequence:
    """Normalise ``seed`` (``int >= 0``, ``SeedSequence`` or ``None``) to a ``SeedSequence``.

    ``None`` draws fresh entropy from the operating system.

    >>> as_seed_sequence(42).entropy
    42
    """
    if isinstance(seed, np.random.SeedSequence):
        return seed
    if seed is None:
        return np.random.SeedSequence()
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
        raise TypeError(
            f"{name} must be an int, a numpy.random.SeedSequence or None, got {seed!r} "
            f"({type(seed).__name__})"
        )
    if seed < 0:
        raise ValueError(f"{name} must be >= 0, got {seed}")
    return np.random.SeedSequence(int(seed))


def seed_entropy(seq: np.random.SeedSequence) -> str:
    """The entropy of ``seq`` and its spawn key as a string (NetCDF-safe provenance)."""
    if seq.spawn_key:
        return f"{seq.entropy}:{'/'.join(str(k) for k in seq.spawn_key)}"
    return str(seq.entropy)


def child_seed(seq: np.random.SeedSequence, stream: str, *index: int) -> np.random.SeedSequence:
    """The child of ``seq`` for ``stream`` (a name in ``STREAMS``) and ``index``.

    >>> child_seed(np.random.SeedSequence(3), "landscape", 2).spawn_key
    (0, 2)
    """
    path = (STREAMS[stream],) + tuple(int(i) for i in index)
    return np.random.SeedSequence(seq.entropy, spawn_key=tuple(seq.spawn_key) + path)


def walker_key(seq: np.random.SeedSequence, realization: int | None = None) -> np.ndarray:
    """The key words of the walkers' streams: of the scene itself, or of a realization."""
    return child_key(seq) if realization is None else child_key(seq, STREAMS["walkers"], realization)


def child_key(seq: np.random.SeedSequence, *path: int) -> np.ndarray:
    """Two ``uint64`` words identifying the child ``path`` of ``seq``.

    The words are hashed from the seed's entropy, its spawn key and ``path``
    by ``SeedSequence`` itself, so they depend only on identity.
    """
    child = np.random.SeedSequence(seq.entropy, spawn_key=tuple(seq.spawn_key) + tuple(int(p) for p in path))
    return child.generate_state(2, dtype=np.uint64)


def point_seed(seq: np.random.SeedSequence, values: dict) -> np.random.SeedSequence:
    """The seed of a scan point: ``seq`` extended by four 32-bit words hashed from the
    point's (canonical) values, so adding or reordering points never changes the others.

    >>> len(point_seed(np.random.SeedSequence(1), {"temperature": 1.0}).spawn_key)
    4
    """
    digest = hashlib.sha256(json.dumps(values, sort_keys=True).encode()).digest()
    words = tuple(int.from_bytes(digest[i : i + 4], "little") for i in range(0, 16, 4))
    return np.random.SeedSequence(seq.entropy, spawn_key=tuple(seq.spawn_key) + words)
