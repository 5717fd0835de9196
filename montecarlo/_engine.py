"""The interface every engine implements, and what engines share: the walkers' start,
and the observables built from energies and positions."""

from __future__ import annotations

import warnings

import numpy as np

from ._random import seed_walkers

#: Observables computed from the walkers' recorded (unwrapped) positions.
POSITION_OBSERVABLES = ("positions", "msd", "mad", "two_time", "occupation")
#: Observables of the renormalised valleys the walkers occupy, also from their recorded
#: positions (``rg.valley_observables``).
VALLEY_OBSERVABLES = ("valley_overlap", "valleys")


class Engine:
    """One way of solving the chain of a scene. ``montecarlo.run`` knows engines only
    through this interface.

    Attributes
    ----------
    name : str
        What ``run(engine=...)`` calls it.
    observables : tuple of str
        The observables it can give.
    asymptotic : bool
        Whether it solves the chain only in a limit (the RG, at long times) rather
        than exactly (by sampling or propagation); "auto" never picks one.
    """

    name = ""
    observables: tuple[str, ...] = ()
    asymptotic = False

    def refusal(self, scene) -> str | None:
        """Why this engine cannot run ``scene`` (and which engine can), or None."""
        extra = [o for o in scene.observables if o not in self.observables]
        if extra:
            return f"engine {self.name!r} does not give the observables {extra}"
        return None

    def seconds(self, scene, landscape) -> float:
        """Estimated wall time [s] on 2 threads, from rates measured on a 2-core machine."""
        raise NotImplementedError

    def memory(self, scene) -> int:
        """Bytes the run allocates beyond the landscape: its peak, per landscape."""
        raise NotImplementedError

    def run(self, scene, landscape, key, progress: bool, **options):
        """Solve ``scene`` on ``landscape`` with the walkers' stream ``key``; returns
        (data, sample_steps, attrs) for ``results.build_dataset``."""
        raise NotImplementedError


def initial_state(scene, key):
    """The walkers' start sites and stream states (a uniform start uses each walker's
    first draw)."""
    state = np.empty((scene.walkers, 4), dtype=np.uint64)
    positions = np.empty(scene.walkers, dtype=np.int64)
    uniform = isinstance(scene.start, str)  # "uniform"
    seed_walkers(key, 0, state, scene.n_sites, positions if uniform else positions[:0])
    if not uniform:
        positions[:] = scene.start
    return positions, state


def keeps_positions(scene) -> bool:
    return any(o in scene.observables for o in POSITION_OBSERVABLES + VALLEY_OBSERVABLES)


def position_memory(scene) -> int:
    """Peak bytes of ``position_observables`` beyond the recorded positions: the sites
    (a copy on a ring), then the largest of what each observable builds in turn (a
    displacement and its square, the same per row of a two-time table with a mask, or
    the per-sample counts of the occupation and their stack); or, if larger, what the
    valley observables build after them beside the decimation (``decimation_memory``,
    held by the engine): the extrema's masks and indices and one scale's valleys, and
    per walker and sample the depth and the barrier, or two valley labels and their
    comparison."""
    w, s, n = scene.walkers, len(scene.sample_taps), scene.n_sites
    obs = scene.observables
    sites = 8 * w * s if scene.landscape.boundary == "periodic" else 0
    parts = [0]
    if "msd" in obs or "mad" in obs:
        parts.append(2 * 8 * w * s)
    if "two_time" in obs:
        parts.append(2 * 8 * w * s + w * s + 2 * 8 * s * s)
    if "occupation" in obs:
        parts.append(2 * 8 * s * n)
    positions = sites + max(parts) if any(o in obs for o in POSITION_OBSERVABLES) else 0
    if not any(o in obs for o in VALLEY_OBSERVABLES):
        return positions
    # per extremum (half the sites of a Sinai landscape): 18 bytes of masks and indices,
    # 34 at the first scale (every extremum alive), 12 of the previous scale's valleys,
    # and on a ring 8 more for the barriers' neighbours; per walker the depth and barrier at
    # every sample, or the earlier sample's labels, a later one's (on a ring with their
    # windings: three more temporaries) and their comparison
    ring = scene.landscape.boundary == "periodic"
    extrema = (18 + 34 + 12 + (8 if ring else 0)) * n // 2
    per_walker = 2 * 8 * w * s * ("valleys" in obs) + ((5 if ring else 2) * 8 + 1) * w * ("valley_overlap" in obs)
    return max(positions, extrema + per_walker + 8 * s * s)


def decimation_memory(scene) -> tuple[int, int]:
    """Bytes of the RG's decimation of the scene's landscape: its peak while it runs (35
    per site between walls, where one pass suffices; 61 on a ring, with its heap) and what
    its result keeps (the extrema, half the sites of a Sinai landscape, and five arrays
    per decimation: 14 per site between walls, 24 on a ring, whose arrays are views of
    ones sized for every extremum)."""
    ring = scene.landscape.boundary == "periodic"
    return (61 if ring else 35) * scene.n_sites, (24 if ring else 14) * scene.n_sites


def sites_of(unwrapped, n: int, periodic: bool):
    """The sites of unwrapped positions. Only a ring wraps; between reflecting walls a
    position must already be a site, and one outside is an error, never hidden by
    wrapping it back."""
    if periodic:
        return unwrapped % n
    outside = (unwrapped < 0) | (unwrapped >= n)
    if outside.any():
        raise RuntimeError(f"a walker crossed a reflecting wall: position {unwrapped[outside][0]} is outside "
                           f"0..{n - 1} (a bug: please report it)")
    return unwrapped


def position_observables(scene, start, unwrapped, periodic: bool) -> dict:
    """Observables built from the unwrapped positions at the samples (rows)."""
    if not any(o in scene.observables for o in POSITION_OBSERVABLES):
        return {}  # positions kept for the valley observables only: no sites to fold
    n = scene.n_sites
    sites = sites_of(unwrapped, n, periodic)
    data = {}
    if "positions" in scene.observables:
        data["positions"] = (("tap", "walker"), sites)
    if "msd" in scene.observables or "mad" in scene.observables:
        displacement = np.subtract(unwrapped, start, dtype=np.float64)  # exact below 2**53 sites
        if "msd" in scene.observables:
            data["msd"] = (("tap",), np.mean(displacement**2, axis=1))
        if "mad" in scene.observables:
            data["mad"] = (("tap",), np.mean(np.abs(displacement), axis=1))
        del displacement
    if "two_time" in scene.observables:
        s = unwrapped.shape[0]
        msd2, overlap = np.empty((s, s)), np.empty((s, s))
        for j in range(s):
            d = np.subtract(unwrapped, unwrapped[j], dtype=np.float64)
            msd2[j] = np.mean(d**2, axis=1)
            overlap[j] = np.mean(sites == sites[j], axis=1)
        data["two_time_msd"] = (("tap_w", "tap"), msd2)
        data["two_time_overlap"] = (("tap_w", "tap"), overlap)
    if "occupation" in scene.observables:
        data["occupation"] = (("tap", "site"), np.stack([np.bincount(row, minlength=n) for row in sites]))
    return data


def energy_observables(scene, ls, mean, var) -> dict:
    """Energy and density statistics from the walkers' mean and variance of energy in
    units of ``ls.energy_scale`` (so nothing overflows on the way; an energy variance
    beyond the float range is reported as inf, the density's stays finite)."""
    s = ls.energy_scale
    data = {}
    if "energy" in scene.observables:
        with np.errstate(over="ignore"):
            data["energy"] = (("tap",), mean * s)
            energy_var = var * s * s
        data["energy_var"] = (("tap",), energy_var)
        if np.isinf(energy_var).any():
            warnings.warn(f"energy_var exceeds the float range at {int(np.isinf(energy_var).sum())} samples and is "
                          "inf there (the energies span about 1e154 or more); density_var, in units of the "
                          "landscape's span, stays finite", RuntimeWarning, stacklevel=5)
    if "density" in scene.observables:
        data["density"] = (("tap",), ls.density(mean * s))
        data["density_var"] = (("tap",), var / ((ls.v_mean - ls.v_min) / s) ** 2)
    return data
