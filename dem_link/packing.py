"""Packings (the DEM state) and their seeded random non-overlapping start."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from _mesocompaction.checks import as_float_array, check_integer, check_real
from _mesocompaction.seeding import as_seed_sequence, seed_entropy

from . import _kernels
from .material import Material

#: Random sequential addition cannot place spheres much above this fraction.
PHI_PLACE_MAX = 0.5


def sphere_volume(radii) -> float:
    """Total volume [m^3] of spheres of ``radii`` [m] (overlaps not subtracted)."""
    return float(4.0 / 3.0 * math.pi * np.sum(np.asarray(radii) ** 3))


def volume_fraction(radii, box) -> float:
    """Volume fraction [1] of spheres of ``radii`` [m] in a box of sides ``box`` [m]."""
    return sphere_volume(radii) / float(np.prod(box))


def _check_distinct_centres(pos: np.ndarray) -> None:
    """Refuse two spheres at the same (wrapped) centre: their contact normal is
    0/0, and the NaN forces it gives would spread through the packing."""
    order = np.lexsort(pos.T[::-1])
    same = np.all(pos[order[1:]] == pos[order[:-1]], axis=1)
    if same.any():
        first = int(np.argmax(same))
        i, j = sorted((int(order[first]), int(order[first + 1])))
        raise ValueError(
            f"positions: spheres {i} and {j} coincide at {pos[i].tolist()} m "
            f"({int(same.sum())} coincident pair(s) in all); the contact between "
            f"coincident centres has no direction: move one of them")


@dataclass(frozen=True, kw_only=True, eq=False)
class Packing:
    """A snapshot of the DEM state (immutable; arrays are read-only copies).

    Parameters
    ----------
    radii : ndarray
        (N,) sphere radii [m], > 0.
    positions : ndarray
        (N, 3) centres [m], wrapped into the box.
    box : ndarray
        (3,) lengths of the periodic box [m].
    material : Material
        Contact law and density.
    velocities : ndarray or None
        (N, 3) non-affine velocities [m/s] (default 0).
    step : int
        Steps done since the packing was created.
    time : float
        Simulated time since creation [s].
    forces : ndarray or None
        (N, 3) force at this state as used by the integrator [N] (kept so that a
        continuation is bit-for-bit exact); recomputed when None.
    seed_entropy : str
        The seed that created the packing, as ``_mesocompaction.seeding.seed_entropy``
        writes it ("" if none).
    """

    radii: np.ndarray
    positions: np.ndarray
    box: np.ndarray
    material: Material = field(default_factory=Material)
    velocities: np.ndarray | None = None
    step: int = 0
    time: float = 0.0
    forces: np.ndarray | None = None
    seed_entropy: str = ""

    def __post_init__(self):
        set_ = object.__setattr__
        if not isinstance(self.material, Material):
            raise TypeError(f"material must be a Material, got {type(self.material).__name__}")
        radii = as_float_array("radii", self.radii, shape=(-1,), positive=True)
        n = radii.shape[0]
        if n < 2:
            raise ValueError(f"radii must hold at least 2 spheres, got {n}")
        box = as_float_array("box", self.box, shape=(3,), positive=True)
        pos = np.array(as_float_array("positions", self.positions, shape=(n, 3)))
        pos = pos - box * np.floor(pos / box)
        pos[pos >= box] = 0.0
        _check_distinct_centres(pos)
        pos.setflags(write=False)
        vel = (np.zeros((n, 3)) if self.velocities is None
               else as_float_array("velocities", self.velocities, shape=(n, 3)))
        if self.forces is not None:
            set_(self, "forces", as_float_array("forces", self.forces, shape=(n, 3)))
        vel.setflags(write=False)
        set_(self, "radii", radii)
        set_(self, "box", box)
        set_(self, "positions", pos)
        set_(self, "velocities", vel)
        set_(self, "step", check_integer("step", self.step, minimum=0))
        set_(self, "time", check_real("time", self.time, nonnegative=True))
        if not isinstance(self.seed_entropy, str):
            raise TypeError(f"seed_entropy must be a str (the seed's entropy), got {self.seed_entropy!r}")

    @property
    def n_spheres(self) -> int:
        """Number of spheres."""
        return self.radii.shape[0]

    @property
    def volume(self) -> float:
        """Box volume [m^3]."""
        return float(np.prod(self.box))

    @property
    def phi(self) -> float:
        """Volume fraction [1] (overlaps not subtracted)."""
        return volume_fraction(self.radii, self.box)

    def with_material(self, material: Material) -> "Packing":
        """The same configuration with another material (forces recomputed)."""
        return replace(self, material=material, forces=None)

    def at_rest(self) -> "Packing":
        """The same configuration with zero velocities (forces recomputed)."""
        return replace(self, velocities=None, forces=None)


def random_packing(*, n_spheres: int, phi: float, material: Material | None = None,
                   seed=None) -> Packing:
    """Spheres with radii uniform in [r_min, r_max], placed without overlap.

    The radii are drawn first; the cubic box is sized so that the volume
    fraction is exactly ``phi``; spheres are then placed largest first by
    random sequential addition (periodic images respected).

    Parameters
    ----------
    n_spheres : int
        Number of spheres, >= 2.
    phi : float
        Volume fraction [1], 0 < phi <= 0.5 (denser random placement is
        impossible in practice: compress instead).
    material : Material or None
        Default the seed's material.
    seed : int, numpy.random.SeedSequence or None
        Random seed; recorded as the packing's ``seed_entropy``.

    Returns
    -------
    Packing
        At rest, ``step`` 0.

    Examples
    --------
    >>> p = random_packing(n_spheres=100, phi=0.3, seed=1)
    >>> round(p.phi, 6), p.n_spheres, p.seed_entropy
    (0.3, 100, '1')
    """
    n = check_integer("n_spheres", n_spheres, minimum=2)
    phi = check_real("phi", phi, positive=True)
    if phi > PHI_PLACE_MAX:
        raise ValueError(f"phi must be <= {PHI_PLACE_MAX} to place spheres at random "
                         f"without overlap, got {phi!r}; start lower and compress")
    material = Material() if material is None else material
    if not isinstance(material, Material):
        raise TypeError(f"material must be a Material, got {type(material).__name__}")
    ss = as_seed_sequence(seed)
    rng = np.random.default_rng(ss)
    radii = rng.uniform(material.r_min, material.r_max, size=n)
    radii = np.sort(radii)[::-1].copy()
    vol = sphere_volume(radii) / phi
    length = vol ** (1.0 / 3.0)
    box = np.full(3, length)
    pos = np.zeros((n, 3))
    placed = 0
    tried = 0
    budget = 2000 * n
    while placed < n and tried < budget:
        cand = rng.random((max(1024, 4 * (n - placed)), 3))
        placed, used = _kernels.place_spheres(radii, box, cand, pos, placed)
        tried += used
    if placed < n:
        raise ValueError(f"phi={phi} is too high to place {n} spheres without overlap: "
                         f"placed {placed} after {tried} random tries; start lower and compress")
    order = rng.permutation(n)
    return Packing(radii=radii[order], positions=pos[order], box=box, material=material,
                   seed_entropy=seed_entropy(ss))
