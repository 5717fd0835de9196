"""The DEM engine: velocity Verlet with Verlet lists, measurements, protocol runs.

``Simulation`` advances a packing step by step; :func:`run` drives a protocol,
samples the measurements into an xarray trace, shows progress, writes
checkpoints; :func:`resume` continues a checkpointed run bit-for-bit.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import tempfile
import time as _time
import zipfile
import zlib
from dataclasses import asdict, dataclass

import numba
import numpy as np
import xarray as xr

from _mesocompaction.checks import check_integer, check_real
from _mesocompaction.files import atomic_path
from _mesocompaction.progress import progress_bar
from _mesocompaction.provenance import provenance

from . import _kernels
from .material import Material
from .packing import Packing, volume_fraction
from .protocols import STAGES, Stage, StressControl, _check_count, protocol_from_dict

log = logging.getLogger(__name__)


#: Default Verlet skin, as a fraction of r_min (0.5: measured fastest trade-off
#: between list length and rebuilds for the dense seed material, N = 2197).
SKIN_FRACTION = 0.5

#: Blow-up guard: a non-affine speed above ``r_min sqrt(k_n / m_min)`` times
#: this factor (a kinetic energy that would compress a contact by many radii)
#: stops the run.
BLOWUP_SPEED_FACTOR = 10.0

#: Version 2: stages (``stages``, ``stage_index``, ``stage_done``), ``seed_entropy``
#: and the protocol's ``"kind"`` key.
CHECKPOINT_VERSION = 2

#: Volumetric strain per step of :func:`prepare`'s default rate [1].
PREPARE_STEP_STRAIN = 2e-5

#: Below this many spheres the kernels run on one thread: the work per step is
#: too small to pay for the parallel regions (and on a busy machine waiting
#: threads make it much slower). Results do not depend on the thread count.
PARALLEL_MIN_N = 1000

#: Above :data:`PARALLEL_MIN_N` the kernels still run on one thread while the
#: Verlet list holds fewer than this many pairs per sphere (a gas) and the work
#: per step, spheres plus list pairs, is below :data:`PARALLEL_MIN_WORK`. Each
#: step has two parallel regions (kick and drift, then the pair forces); their
#: cost is fixed per step, and a gas has too little work per sphere to pay for
#: it: N = 2197, phi = 0.30, 0.82 pairs per sphere ran at 0.55x on 2 threads,
#: the dense hold (phi = 0.70, 4.8 pairs per sphere) at 1.18x
#: (benchmarks/dem_throughput.md).
PARALLEL_MIN_PAIRS = 2.0

#: Work per step (spheres + Verlet-list pairs) from which a gas runs parallel
#: all the same: the fixed cost of the regions is then a small share.
PARALLEL_MIN_WORK = 40_000


def parallel_worthwhile(n_spheres: int, list_pairs: int) -> bool:
    """Whether the kernels of a step of ``n_spheres`` spheres with ``list_pairs``
    Verlet-list pairs run on the caller's numba threads (else on one)."""
    if n_spheres < PARALLEL_MIN_N:
        return False
    return (list_pairs >= PARALLEL_MIN_PAIRS * n_spheres
            or n_spheres + list_pairs >= PARALLEL_MIN_WORK)


#: Measured choice (see :class:`_ThreadChoice`): where the static rule allows
#: threads, ``advance`` runs its steps in slices of :data:`THREAD_SLICE` steps
#: and times them on one thread and on the caller's threads; the faster goes on.
#: On a machine shared with other work a parallel region waits for a thread
#: that the system has taken away (measured: an empty region of 2 µs took 7 ms
#: at a load of 5 on 2 cores), and the steps run many times slower than on one
#: thread. Results do not depend on the choice.
ADAPTIVE_THREADS = True

#: Steps per slice of the measured choice; a trial of the other choice runs
#: :data:`THREAD_PROBE` steps only (a collapsed parallel slice can be 50x slower),
#: and no slice of fewer steps is timed.
THREAD_SLICE = 250
THREAD_PROBE = 25

#: Steps run untimed after a change between one thread and several: the first
#: steps wake the pool's threads (on a virtual machine a core left idle can take
#: milliseconds to come back) and move the spheres' data between the cores'
#: caches, which would make every trial of the other choice look slow.
THREAD_WARM = 10

#: A Verlet-list rebuild costs about this many steps (benchmarks/dem_throughput.py,
#: N = 2197, phi = 0.70: 3.86 ms against 0.178 ms a step without rebuild on 1
#: thread, 22 steps; 1.99 ms against 0.109 ms on 2, 18), so a timed slice counts
#: ``steps + THREAD_REBUILD_STEPS * rebuilds`` units of work.
THREAD_REBUILD_STEPS = 20


class _ThreadChoice:
    """One thread or the caller's, chosen by the measured wall time per step.

    Each is first tried on short slices (:data:`THREAD_PROBE` steps): one
    thread once, then the caller's threads :attr:`KEEP` times in a row (the
    first steps after a stretch on one thread wait for the other cores to wake:
    on a virtual machine that can take tens of milliseconds, so the threads are
    tried last, and woken once); then the faster runs, and the other is tried again after
    ``wait`` slices (16, doubled each time it loses again, at most 512), so a
    change of the machine's load is followed. Each is judged by the least of its
    last :attr:`KEEP` timings: the system's interruptions only add time, so one
    interrupted slice does not flip the choice, and a lasting change of the load
    flips it after :attr:`KEEP` slices. After each change of choice the first
    :data:`THREAD_WARM` steps run untimed.
    """

    FIRST_WAIT = 16
    MAX_WAIT = 512
    KEEP = 3

    def __init__(self):
        self.per_step = {False: [], True: []}
        self.choice = True
        self.wait = self.FIRST_WAIT
        self.count = 0
        self.last = None
        self.planned = None

    def next(self) -> tuple[bool, int, bool]:
        """Whether the next slice runs parallel, its most steps, and whether it is timed."""
        if self.planned is None:
            self.planned = self._plan()
        parallel, steps = self.planned
        if parallel != self.last:
            self.last = parallel
            return parallel, THREAD_WARM, False
        self.planned = None
        return parallel, steps, True

    def _plan(self) -> tuple[bool, int]:
        if not self.per_step[False]:
            return False, THREAD_PROBE
        if len(self.per_step[True]) < self.KEEP:
            return True, THREAD_PROBE
        self.count += 1
        if self.count >= self.wait:
            self.count = 0
            return not self.choice, THREAD_PROBE
        return self.choice, THREAD_SLICE

    def record(self, parallel: bool, seconds_per_step: float) -> None:
        """Note the wall time per unit of work of a slice run ``parallel`` or not."""
        times = self.per_step[parallel]
        times.append(seconds_per_step)
        del times[:-self.KEEP]
        if not self.per_step[False] or len(self.per_step[True]) < self.KEEP:
            return  # the first trials are not over
        best = min(self.per_step[True]) < min(self.per_step[False])
        if best != self.choice:
            self.choice = best
            self.wait = self.FIRST_WAIT
            self.count = 0
        elif parallel != self.choice:
            self.wait = min(2 * self.wait, self.MAX_WAIT)


@contextlib.contextmanager
def _kernel_threads(parallel: bool):
    """One numba thread inside the block unless ``parallel``.

    ``numba.set_num_threads`` is a setting of the calling thread, not of the
    kernels, so the caller's count is put back on leaving, also on an exception.
    """
    if parallel:
        yield
        return
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(threads)


class BlowUpError(RuntimeError):
    """A run produced NaN or exploding energy; ``packing`` is the last good state.

    Attributes
    ----------
    packing : Packing or None
        Last good state (at the last sample point); None when the state before
        the failing steps was no valid Packing (not finite, coincident centres).
    trace : xarray.Dataset or None
        The samples up to that state.
    """

    def __init__(self, message, packing, trace=None):
        super().__init__(message)
        self.packing = packing
        self.trace = trace


class Simulation:
    """A packing being integrated; the low-level stepping interface.

    Parameters
    ----------
    packing : Packing
        Initial state.
    dt : float or None
        Time step [s]; default ``material.default_time_step()`` (shortest contact
        time / 50). A step above ``material.stability_bound()`` is refused.
    skin : float or None
        Verlet skin [m], default 0.5 r_min.
    allow_unstable : bool
        Accept a step above the stability bound (only to test the blow-up guard).

    With friction (``material.mu > 0``) the spheres also rotate: ``omega``
    (N, 3) [1/s], ``torque`` [N m], ``inertia`` [kg m^2], and each Verlet-list
    slot keeps its contact's tangential spring displacement in ``xi``
    (``nbr``'s layout, (N, width, 3) [m]); :attr:`friction_work` sums the work
    the tangential forces dissipated. A :class:`Packing` holds none of these: a
    Simulation made from one starts without spin and history (its forces are
    recomputed); checkpoints (:func:`run`, :func:`resume`) keep them.

    Simple shear (``advance(..., shear_rate=...)``) runs with Lees-Edwards
    images in z: :attr:`image_shift` is the x shift of the image one box up,
    :attr:`shear_strain` the accumulated strain; ``le`` holds the unwrapped
    shift and its value at the last list rebuild. Checkpoints keep them; a
    :class:`Packing` does not (a Simulation made from one starts at shift 0,
    so take snapshots of a sheared state from checkpoints).

    Examples
    --------
    >>> from dem_link import random_packing
    >>> sim = Simulation(random_packing(n_spheres=64, phi=0.3, seed=0))
    >>> sim.advance(10)
    >>> sim.step
    10
    """

    def __init__(self, packing: Packing, *, dt: float | None = None,
                 skin: float | None = None, allow_unstable: bool = False):
        if not isinstance(packing, Packing):
            raise TypeError(f"packing must be a Packing, got {type(packing).__name__}")
        mat = packing.material
        self.material = mat
        bound = mat.stability_bound()
        if dt is None:
            dt = mat.default_time_step()
        dt = check_real("dt", dt, positive=True)
        if dt > bound and not allow_unstable:
            raise ValueError(
                f"dt={dt:.4g} s is above the stability bound {bound:.4g} s of velocity "
                f"Verlet for this material (2/omega_max, see Material.stability_bound); "
                f"the default is {mat.default_time_step():.4g} s")
        self.dt = dt
        r_min = float(packing.radii.min())
        skin = SKIN_FRACTION * r_min if skin is None else check_real("skin", skin, positive=True)
        self.skin = skin
        self.rc_max = 2.0 * float(packing.radii.max()) + skin
        if packing.box.min() < 2.0 * self.rc_max:
            raise ValueError(
                f"box={packing.box.min():.4g} m is smaller than twice the neighbour "
                f"cutoff 2 (2 r_max + skin) = {2 * self.rc_max:.4g} m; use more spheres")
        n = packing.n_spheres
        self.radius = np.ascontiguousarray(packing.radii, dtype=np.float64)
        self.mass = mat.mass(self.radius)
        self.inv_mass = 1.0 / self.mass
        self.pos = np.array(packing.positions, dtype=np.float64)
        self.vel = np.array(packing.velocities, dtype=np.float64)
        self.box = np.array(packing.box, dtype=np.float64)
        self.step = packing.step
        self.time0 = packing.time - packing.step * dt
        self.seed_entropy = packing.seed_entropy
        self.vpred = np.zeros((n, 3))
        self.bounds = _kernels.chunk_bounds(n)
        nch = len(self.bounds) - 1
        self.fbuf = np.zeros((nch, n, 3))
        #: rotation (friction only; the packing holds none: a new Simulation starts
        #: without spin and without contact history)
        self.frictional = mat.frictional
        self.inertia = mat.moment_of_inertia(self.radius)
        self.inv_inertia = 1.0 / self.inertia
        self.omega = np.zeros((n, 3))
        self.torque = np.zeros((n, 3))
        self.wpred = np.zeros((n, 3))
        # the frictionless kernels never touch the history and torque buffers
        self.xi = np.zeros((n, 16, 3) if self.frictional else (0, 0, 3))
        self.tbuf = np.zeros((nch, n, 3) if self.frictional else (0, 0, 3))
        #: tangential work dissipated so far, per chunk [J] (see friction_work)
        self.work_t = np.zeros(nch)
        self.scratch = np.zeros(3 + 2 * (len(self.bounds) - 1))
        m_min = float(self.mass.min())
        self.v2_max = (BLOWUP_SPEED_FACTOR * r_min * math.sqrt(mat.k_n / m_min)) ** 2
        self.nbr = np.zeros((n, 16), np.int32)
        self.nn = np.zeros(n, np.int32)
        self.ref_s = np.zeros((n, 3))
        self.ref_box = self.box.copy()
        #: Lees-Edwards state: the unwrapped image shift U [m] and U at the last rebuild
        self.le = np.zeros(2)
        self.n_rebuilds = 0
        #: steps run on more than one thread (the rest on one), and their chooser
        self.parallel_steps = 0
        self._threads = _ThreadChoice()
        self.rebuild()
        # with friction the packing's forces belong to a history this Simulation lacks
        if packing.forces is None or self.frictional:
            self.force = np.zeros((n, 3))
            self.compute_forces(rates=(0.0, 0.0, 0.0))
        else:
            self.force = np.array(packing.forces, dtype=np.float64)

    # -- state ---------------------------------------------------------------
    @property
    def n_spheres(self) -> int:
        """Number of spheres."""
        return self.pos.shape[0]

    @property
    def time(self) -> float:
        """Simulated time [s] (step * dt since the packing's creation)."""
        return self.time0 + self.step * self.dt

    @property
    def image_shift(self) -> float:
        """x shift [m] of the Lees-Edwards image one box up in z, in [0, L_x)."""
        return float(np.mod(self.le[0], self.box[0]))

    @property
    def shear_strain(self) -> float:
        """Simple shear strain gamma [1] applied so far: the unwrapped image shift / L_z."""
        return float(self.le[0] / self.box[2])

    def _offset(self) -> float:
        """The image shift as the kernels take it, in [-L_x/2, L_x/2] (see run_steps)."""
        u = self.le[0]
        return float(u - self.box[0] * np.rint(u / self.box[0]))

    @property
    def volume(self) -> float:
        return float(np.prod(self.box))

    @property
    def phi(self) -> float:
        """Volume fraction [1]."""
        return volume_fraction(self.radius, self.box)

    @property
    def packing(self) -> Packing:
        """Snapshot of the current state."""
        return Packing(radii=self.radius, positions=self.pos, velocities=self.vel,
                       box=self.box, material=self.material, step=self.step,
                       time=max(self.time, 0.0), forces=self.force,
                       seed_entropy=self.seed_entropy)

    def _packing_or_none(self) -> Packing | None:
        """:attr:`packing`, or None where the state is not a valid Packing (not
        finite, coincident centres): a BlowUpError must still be raised then."""
        try:
            return self.packing
        except ValueError:
            return None

    _ARRAYS = ("pos", "vel", "force", "box", "nbr", "nn", "ref_s", "ref_box")

    #: The state of friction: also saved without it, but needed only with it
    #: (checkpoints from before friction lack these arrays).
    _FRICTION_ARRAYS = ("omega", "torque", "xi", "work_t")

    #: The Lees-Edwards state (checkpoints from before simple shear lack it: zero).
    _SHEAR_ARRAYS = ("le",)

    @property
    def friction_work(self) -> float:
        """Work [J] dissipated by the tangential forces since this Simulation
        started (dashpot, Coulomb slip, and the spring energy of opened contacts)."""
        return float(self.work_t.sum())

    def get_state(self) -> dict:
        """Everything needed to continue bit-for-bit (copies)."""
        d = {k: getattr(self, k).copy()
             for k in self._ARRAYS + self._FRICTION_ARRAYS + self._SHEAR_ARRAYS}
        d["step"] = self.step
        d["n_rebuilds"] = self.n_rebuilds
        return d

    def set_state(self, d: dict) -> None:
        for k in self._ARRAYS + self._FRICTION_ARRAYS + self._SHEAR_ARRAYS:
            if k in d or k in self._ARRAYS:
                setattr(self, k, np.array(d[k], dtype=getattr(self, k).dtype))
        self.step = int(d["step"])
        self.n_rebuilds = int(d["n_rebuilds"])

    # -- kernels ---------------------------------------------------------------
    def rebuild(self) -> None:
        """Rebuild the Verlet list at the current positions."""
        if self.frictional:
            old_nbr, old_nn = self.nbr.copy(), self.nn.copy()
        self.nbr = _kernels.build_neighbours(self.pos, self.radius, self.box, self.skin,
                                             self.rc_max, self.nbr, self.nn, self._offset())
        if self.frictional:
            self.xi = _kernels.carry_history(old_nbr, old_nn, self.xi, self.nbr, self.nn)
        self.ref_s[:] = self.pos / self.box
        self.ref_box[:] = self.box
        self.le[1] = self.le[0]
        self.n_rebuilds += 1

    def compute_forces(self, *, rates=(0.0, 0.0, 0.0), shear_rate=0.0, velocities=None,
                       angular_velocities=None) -> np.ndarray:
        """Set (and return) the force [N] at the current positions.

        The dashpot and the drag use ``velocities`` (default the current ones)
        and the affine flow of ``rates`` and ``shear_rate`` (see :meth:`advance`).
        With friction the torques (:attr:`torque`) are set too, from the current
        history (not advanced: no step is taken) and ``angular_velocities``
        (default the current ones).
        """
        vel = self.vel if velocities is None else np.ascontiguousarray(velocities, dtype=float)
        rates = np.asarray(rates, dtype=np.float64)
        gdot = check_real("shear_rate", shear_rate)
        off = self._offset()
        mat = self.material
        if self.frictional:
            omega = (self.omega if angular_velocities is None
                     else np.ascontiguousarray(angular_velocities, dtype=float))
            _kernels.pair_forces_friction(
                self.pos, vel, vel, omega, omega, self.radius, self.box, rates, off, gdot, mat.k_n,
                mat.gamma_n, mat.k_t, mat.gamma_t, mat.mu, 0.0, self.nbr, self.nn,
                self.xi.copy(), self.bounds, self.fbuf, self.tbuf, np.zeros_like(self.work_t))
            _kernels.merge_forces(self.tbuf, omega, 0.0, self.torque)
        else:
            _kernels.pair_forces(self.pos, vel, self.radius, self.box, rates, off, gdot, mat.k_n,
                                 mat.gamma_n, self.nbr, self.nn, self.bounds, self.fbuf)
        _kernels.merge_forces(self.fbuf, vel, mat.gamma_b, self.force)
        return self.force

    def advance(self, n_steps: int, rates=(0.0, 0.0, 0.0), shear_rate: float = 0.0) -> None:
        """Advance ``n_steps`` steps under the diagonal strain rate ``rates`` [1/s]
        and the simple shear ``du_x/dz = shear_rate`` [1/s] (Lees-Edwards images
        in z; velocities stay the non-affine part).

        Raises
        ------
        BlowUpError
            On non-finite or exploding velocities or positions (state left as it
            was before the call).
        RuntimeError
            When the box shrinks below twice the neighbour cutoff.
        ValueError
            When a rate scales the box out of float range in one step.
        """
        # the kernel counts steps in int64
        n_steps = check_integer("n_steps", n_steps, minimum=0, maximum=np.iinfo(np.int64).max)
        if n_steps == 0:
            return
        rates = np.array([check_real(f"rates[{i}]", r) for i, r in enumerate(rates)])
        gdot = check_real("shear_rate", shear_rate)
        with np.errstate(over="ignore"):
            grow = np.exp(rates * self.dt)
        for i, g in enumerate(grow):
            # 1/s rates of float range make the box infinite or zero in one step
            if not (0.0 < g < math.inf):
                raise ValueError(
                    f"rates[{i}]={rates[i]:.4g} 1/s times dt={self.dt:.4g} s scales the box "
                    f"by exp({rates[i] * self.dt:.4g}) per step, outside float range; "
                    f"use a smaller rate")
        saved = self.get_state()
        mat = self.material
        parallel = (numba.get_num_threads() > 1
                    and parallel_worthwhile(self.n_spheres, int(self.nn.sum(dtype=np.int64))))
        adaptive = parallel and ADAPTIVE_THREADS
        done = 0
        left = n_steps
        while left > 0:
            # slices continue bit for bit: the grouping of steps into kernel calls
            # changes no bit (see _kernels.run_steps)
            if adaptive:
                par, most, timed = self._threads.next()
                m = min(left, most)
            else:
                par, m, timed = parallel, left, False
            t0 = _time.perf_counter()
            with _kernel_threads(par):
                nbr, xi, status, did, nreb = _kernels.run_steps(
                    self.pos, self.vel, self.force, self.vpred, self.radius, self.inv_mass,
                    self.box, rates, grow, gdot, self.le, mat.k_n, mat.gamma_n, mat.gamma_b, self.dt, m,
                    self.nbr, self.nn, self.ref_s, self.ref_box, self.skin, self.rc_max,
                    self.bounds, self.fbuf, self.v2_max, self.scratch, self.frictional,
                    self.omega, self.torque, self.wpred, self.inv_inertia, mat.k_t,
                    mat.gamma_t, mat.mu, self.xi, self.tbuf, self.work_t)
            wall = _time.perf_counter() - t0
            self.nbr = nbr
            self.xi = xi
            self.n_rebuilds += nreb
            done += did
            if par:
                self.parallel_steps += did
            if status != _kernels.STATUS_OK:
                break
            if timed and m >= THREAD_PROBE:
                self._threads.record(par, wall / (m + THREAD_REBUILD_STEPS * nreb))
            left -= m
        if status == _kernels.STATUS_OK and not (np.einsum("ij,ij->i", self.vel, self.vel).max()
                                                 <= self.v2_max):
            # the kernel does not check the closing half kick of the last step
            status, done = _kernels.STATUS_BLOWUP, done - 1
        if status != _kernels.STATUS_OK:
            self.fbuf[:] = 0.0
            self.tbuf[:] = 0.0
            bad_step = self.step + done + 1
            self.set_state(saved)
            if status == _kernels.STATUS_BLOWUP:
                raise BlowUpError(
                    f"blow-up at step {bad_step}: non-finite or exploding velocities "
                    f"or positions (speed above {math.sqrt(self.v2_max):.3g} m/s); "
                    f"state kept at step {self.step}", self._packing_or_none())
            raise RuntimeError(
                f"at step {bad_step} the box ({self.box.min():.4g} m) became smaller than "
                f"twice the neighbour cutoff {2 * self.rc_max:.4g} m; use more spheres")
        self.step += done

    # -- measurements ----------------------------------------------------------
    def _contact_sums(self, rates, shear_rate):
        """The measure kernel's sums: ``(counts, sig_c, sig_k, fab, (ncont, eel, ekin, dmax, etan, erot))``."""
        counts = np.zeros(self.n_spheres, np.int64)
        sig_c, sig_k, fab = np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 3))
        mat = self.material
        scalars = _kernels.measure(
            self.pos, self.vel, self.radius, self.mass, self.box,
            np.asarray(rates, dtype=np.float64), self._offset(), check_real("shear_rate", shear_rate),
            mat.k_n, mat.gamma_n, self.nbr, self.nn,
            counts, sig_c, sig_k, fab, self.frictional, self.omega, self.inertia, mat.k_t,
            mat.gamma_t, mat.mu, self.xi)
        return counts, sig_c, sig_k, fab, scalars

    def static_stress(self, rates=(0.0, 0.0, 0.0), shear_rate=0.0) -> np.ndarray:
        """The static (contact) stress tensor [Pa], compression positive (``measure``'s
        ``stress_static`` alone: a stress control's feedback)."""
        return self._contact_sums(rates, shear_rate)[1] / self.volume

    def measure(self, rates=(0.0, 0.0, 0.0), shear_rate=0.0) -> dict:
        """Measurements of the current state (see :data:`TRACE_VARIABLES` for units).

        Stresses are positive in compression: ``stress_static = sum_c l_c (x) f_c / V``
        (``f_c`` the force on the sphere at the tip of the branch vector
        ``l_c``), ``stress_kinetic = sum_i m_i v_i (x) v_i / V`` of the non-affine
        velocities. The shear stress of simple shear at ``shear_rate > 0``
        (``du_x/dz``) is then ``-stress[x, z]`` (a positive resistance gives
        a negative ``stress[x, z]``).
        """
        n = self.n_spheres
        mat = self.material
        off = self._offset()
        counts, sig_c, sig_k, fab, (ncont, eel, ekin, dmax, etan, erot) = self._contact_sums(rates, shear_rate)
        fab2 = np.zeros((3, 3))
        n2 = _kernels.fabric_min_contacts(self.pos, self.radius, self.box, off, self.nbr, self.nn,
                                          counts, FABRIC_MIN_CONTACTS, fab2)
        vol = self.volume
        sig_c /= vol
        sig_k /= vol
        p_s = np.trace(sig_c) / 3.0
        p_k = np.trace(sig_k) / 3.0
        nonr = counts >= 4
        n4 = int(nonr.sum())
        mean_r = float(self.radius.mean())
        return {
            "phi": self.phi,
            "box": self.box.copy(),
            "pressure": p_s + p_k,
            "pressure_static": p_s,
            "pressure_kinetic": p_k,
            "p_star": p_s * 2.0 * mean_r / mat.k_n,
            "stress_static": sig_c,
            "stress_kinetic": sig_k,
            "coordination": float(counts[nonr].sum() / n4) if n4 else 0.0,
            "coordination_all": 2.0 * ncont / n,
            "rattler_fraction": 1.0 - n4 / n,
            "n_contacts": ncont,
            "fabric": fab / ncont if ncont else np.zeros((3, 3)),
            "fabric_nonrattler": fab2 / n2 if n2 else np.zeros((3, 3)),
            "shear_strain": self.shear_strain,
            "kinetic_energy": ekin,
            "elastic_energy": eel,
            "tangential_energy": etan,
            "rotational_energy": erot,
            "max_overlap": dmax / mean_r,
        }


#: ``fabric_nonrattler`` leaves out every contact of a sphere with fewer contacts
#: than this (a sphere touching one other carries no load in equilibrium).
FABRIC_MIN_CONTACTS = 2

# name: (units, long_name, extra dims)
TRACE_VARIABLES = {
    "time": ("s", "simulated time", ()),
    "cycle": ("1", "cycle number M (0 outside cyclic protocols)", ()),
    "stage": ("1", "protocol stage: " + ", ".join(f"{k}={v}" for k, v in STAGES.items()), ()),
    "phi": ("1", "volume fraction", ()),
    "box": ("m", "box lengths", ("axis",)),
    "strain": ("1", "logarithmic strain ln(L/L0) since the start of the run", ("axis",)),
    "eps_v": ("1", "volumetric strain ln(V/V0)", ()),
    "eps_d": ("1", "deviatoric strain", ()),
    "pressure": ("Pa", "pressure (static + kinetic)", ()),
    "pressure_static": ("Pa", "static (contact) pressure", ()),
    "pressure_kinetic": ("Pa", "kinetic pressure", ()),
    "p_star": ("1", "dimensionless static pressure 2 <r> p_static / k_n", ()),
    "stress_static": ("Pa", "static (contact) stress tensor, compression positive",
                      ("row", "col")),
    "stress_kinetic": ("Pa", "kinetic stress tensor", ("row", "col")),
    "coordination": ("1", "coordination number C* over non-rattlers (>= 4 contacts)", ()),
    "coordination_all": ("1", "mean contacts per particle over all particles", ()),
    "rattler_fraction": ("1", "fraction of rattlers (fewer than 4 contacts)", ()),
    "n_contacts": ("1", "number of contacts", ()),
    "fabric": ("1", "fabric tensor <n n> over contacts", ("row", "col")),
    "fabric_nonrattler": ("1", "fabric tensor <n n> over the contacts between two spheres "
                          "with >= 2 contacts each", ("row", "col")),
    "shear_strain": ("1", "simple shear strain gamma (Lees-Edwards image shift / L_z)", ()),
    "kinetic_energy": ("J", "kinetic energy of the non-affine motion", ()),
    "elastic_energy": ("J", "elastic energy sum k delta^2 / 2", ()),
    "max_overlap": ("1", "largest overlap / mean radius", ()),
}


@dataclass(frozen=True)
class RunResult:
    """Result of :func:`run`: the sampled trace, the final state, completeness.

    Attributes
    ----------
    trace : xarray.Dataset
        Measurements over the ``step`` dimension.
    packing : Packing
        State at the end (or where ``max_steps`` stopped).
    complete : bool
        False when stopped early by ``max_steps``.
    steps : int
        Time steps done by this call (a :func:`resume` counts only its own).
    wall_time : float
        Wall-clock time [s] of this call's stepping, sampling, dumps and checkpoints.
    n_rebuilds : int
        Verlet-list rebuilds in this call.
    """

    trace: xr.Dataset
    packing: Packing
    complete: bool
    steps: int = 0
    wall_time: float = 0.0
    n_rebuilds: int = 0

    @property
    def steps_per_second(self) -> float:
        """Time steps per second of wall time [1/s] (NaN when no time was taken)."""
        return self.steps / self.wall_time if self.wall_time > 0 else math.nan


def _eps_d(strain):
    ex, ey, ez = strain[..., 0], strain[..., 1], strain[..., 2]
    return np.sqrt(((ex - ey) ** 2 + (ey - ez) ** 2 + (ez - ex) ** 2) / 2.0)


class _Runner:
    """Protocol driver shared by :func:`run` and :func:`resume`."""

    def __init__(self, sim, protocol, config, stages, stage_index=0, stage_done=0,
                 samples=None, box0=None, control_rate=0.0):
        self.sim = sim
        self.protocol = protocol
        self.config = config
        self.stages = stages
        self.stage_index = stage_index
        self.stage_done = stage_done
        self.samples = samples if samples is not None else {k: [] for k in
                                                             TRACE_VARIABLES}
        self.samples.setdefault("step", [])
        self.box0 = sim.box.copy() if box0 is None else np.asarray(box0)
        #: the rate [1/s] a stress-controlled stage adds, set at its last control point
        self.control_rate = control_rate

    def rates(self, stage) -> tuple:
        """The diagonal rates [1/s] the current step runs at: the stage's and its control's."""
        if stage.control is None:
            return stage.rates
        return tuple(a + b for a, b in zip(stage.rates, stage.control.rates(self.control_rate)))

    def control(self, stage) -> int:
        """Steps [1] to the next control point of ``stage``, after updating the controlled rate if at one."""
        c = stage.control
        if c is None:
            return stage.n_steps - self.stage_done
        if self.stage_done % c.every == 0:
            sim = self.sim
            scale = 2.0 * float(sim.radius.mean()) / sim.material.k_n
            self.control_rate = c.rate(scale * sim.static_stress(self.rates(stage), stage.shear_rate))
        return c.every - self.stage_done % c.every

    def record(self, stage):
        sim = self.sim
        m = sim.measure(rates=self.rates(stage), shear_rate=stage.shear_rate)
        strain = np.log(sim.box / self.box0)
        m.update(time=sim.time, cycle=stage.cycle, stage=stage.kind, strain=strain,
                 eps_v=float(strain.sum()), eps_d=float(_eps_d(strain)))
        for k in TRACE_VARIABLES:
            self.samples[k].append(m[k])
        self.samples["step"].append(sim.step)

    def total_steps(self):
        return sum(s.n_steps for s in self.stages)

    def done_steps(self):
        return sum(s.n_steps for s in self.stages[:self.stage_index]) + self.stage_done

    def go(self, *, progress, checkpoint, checkpoint_every_s, max_steps, dump=None):
        sim = self.sim
        every = self.config["sample_every"]
        started, steps0, rebuilds0 = _time.perf_counter(), sim.step, sim.n_rebuilds
        if not self.samples["step"]:
            self.record(self.stages[0])
        if dump is not None and sim.step % dump.every == 0:
            dump.write(sim.packing)
        budget = math.inf if max_steps is None else max_steps
        last_ckpt = _time.monotonic()
        last_good = (sim.get_state(), self.stage_index, self.stage_done, self.control_rate,
                     {k: len(v) for k, v in self.samples.items()})
        with progress_bar(self.total_steps(), "dem", progress, initial=self.done_steps()) as bar:
            while self.stage_index < len(self.stages) and budget > 0:
                stage = self.stages[self.stage_index]
                to_sample = every - (self.stage_done % every)
                to_dump = math.inf if dump is None else dump.every - sim.step % dump.every
                to_control = self.control(stage)
                n = int(min(to_sample, to_dump, to_control, stage.n_steps - self.stage_done, budget))
                try:
                    sim.advance(n, self.rates(stage), stage.shear_rate)
                except BlowUpError as exc:
                    state, si, sd, self.control_rate, lens = last_good
                    sim.set_state(state)
                    self.stage_index, self.stage_done = si, sd
                    for k, ln in lens.items():
                        del self.samples[k][ln:]
                    if checkpoint is not None:
                        self.save(checkpoint)
                    raise BlowUpError(f"{exc}; run stopped at the last sample point "
                                      f"(step {sim.step})", sim.packing,
                                      self.trace()) from None
                self.stage_done += n
                budget -= n
                bar.update(n)
                if dump is not None and sim.step % dump.every == 0:
                    dump.write(sim.packing)
                at_end = self.stage_done == stage.n_steps
                if self.stage_done % every == 0 or at_end:
                    self.record(stage)
                    last_good = (sim.get_state(), self.stage_index, self.stage_done, self.control_rate,
                                 {k: len(v) for k, v in self.samples.items()})
                if at_end:
                    self.stage_index += 1
                    self.stage_done = 0
                if (checkpoint is not None and checkpoint_every_s is not None
                        and _time.monotonic() - last_ckpt > checkpoint_every_s):
                    self.save(checkpoint)
                    last_ckpt = _time.monotonic()
        complete = self.stage_index >= len(self.stages)
        if checkpoint is not None:
            self.save(checkpoint)
        if not complete:
            log.info("run stopped after %d of %d steps", self.done_steps(), self.total_steps())
        return RunResult(trace=self.trace(), packing=sim.packing, complete=complete, steps=sim.step - steps0,
                         wall_time=_time.perf_counter() - started, n_rebuilds=sim.n_rebuilds - rebuilds0)

    # -- results -------------------------------------------------------------
    def trace(self) -> xr.Dataset:
        s = self.samples
        data = {}
        for k, (units, long_name, extra) in TRACE_VARIABLES.items():
            arr = np.array(s[k])
            if k in ("cycle", "stage", "n_contacts"):
                arr = arr.astype(np.int64)
            data[k] = (("step",) + extra, arr.reshape((len(s["step"]),) + arr.shape[1:]),
                       {"units": units, "long_name": long_name})
        coords = {
            "step": ("step", np.array(s["step"], dtype=np.int64),
                     {"units": "1", "long_name": "time step number"}),
            "axis": ("axis", np.array(["x", "y", "z"]), {"units": "1", "long_name": "axis"}),
            "row": ("row", np.array(["x", "y", "z"]),
                    {"units": "1", "long_name": "tensor row"}),
            "col": ("col", np.array(["x", "y", "z"]),
                    {"units": "1", "long_name": "tensor column"}),
        }
        ds = xr.Dataset(data, coords=coords)
        ds.attrs.update(self.attrs())
        return ds

    def attrs(self) -> dict:
        sim = self.sim
        return provenance(
            "DEM trace", "dem_link.run", seed_entropy=sim.seed_entropy,
            n_spheres=sim.n_spheres, dt=sim.dt,
            parameters=json.dumps({
                "material": sim.material.to_dict(),
                "protocol": self.protocol.to_dict(),
                "dt": sim.dt, "skin": sim.skin, "n_spheres": sim.n_spheres, **self.config}))

    # -- checkpoints ---------------------------------------------------------
    def save(self, path) -> None:
        sim = self.sim
        st = sim.get_state()
        arrays = {f"state_{k}": v for k, v in st.items() if isinstance(v, np.ndarray)}
        for k, v in self.samples.items():
            arrays[f"sample_{k}"] = np.array(v)
        meta = {"version": CHECKPOINT_VERSION, "step": sim.step,
                "n_rebuilds": sim.n_rebuilds, "stage_index": self.stage_index,
                "stage_done": self.stage_done, "dt": sim.dt, "skin": sim.skin,
                "time0": sim.time0, "seed_entropy": sim.seed_entropy,
                "material": sim.material.to_dict(), "protocol": self.protocol.to_dict(),
                "config": self.config, "control_rate": self.control_rate,
                "stages": [[list(s.rates), s.n_steps, s.cycle, s.kind, s.shear_rate,
                            None if s.control is None else asdict(s.control)]
                           for s in self.stages]}
        # through an open file: np.savez would add ".npz" to a name that lacks it
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, meta=np.array(json.dumps(meta)), radius=sim.radius, box0=self.box0, **arrays)


def _check_writable(path) -> str:
    """``path`` as a str, once a file could be written next to it.

    Otherwise an unwritable path is found at the first save, possibly at the
    end of a long run, whose result would be lost.
    """
    path = os.fspath(path)
    if os.path.isdir(path):
        raise ValueError(f"checkpoint {path} is a directory; name a file (.npz) in it")
    folder = os.path.dirname(os.path.abspath(path))
    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix=os.path.basename(path) + ".",
                                         suffix=".probe"):
            pass
    except OSError as exc:
        raise ValueError(f"checkpoint {path} cannot be written ({exc.strerror or exc}); "
                         f"choose a path in an existing, writable folder") from exc
    return path


#: Trace variables added after checkpoint version 2, and their values for the
#: samples of an older checkpoint.
_LATER_SAMPLES = {"shear_strain": 0.0, "fabric_nonrattler": np.full((3, 3), np.nan)}

#: Keys of a checkpoint's ``meta`` that :func:`resume` reads.
_CHECKPOINT_META = ("step", "n_rebuilds", "stage_index", "stage_done", "dt", "skin",
                    "time0", "seed_entropy", "material", "protocol", "config", "stages")


def _read_checkpoint(path: str):
    """``(meta, state, samples, radius, box0)`` of the checkpoint file ``path``.

    A damaged file (not a zip, truncated, a member missing) raises one
    ValueError naming it, instead of the zip, pickle or key error underneath.
    """
    damaged = f"checkpoint {path} is damaged ({{}}); delete it to start again with run()"
    # not a zip: np.load would try it as a pickle and advise loading it unsafely
    if os.path.isfile(path) and not zipfile.is_zipfile(path):
        raise ValueError(damaged.format("not a complete .npz archive"))
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            if meta.get("version") == CHECKPOINT_VERSION:
                state = {k[6:]: z[k] for k in z.files if k.startswith("state_")}
                samples = {k[7:]: list(z[k]) for k in z.files if k.startswith("sample_")}
                radius = z["radius"]
                box0 = z["box0"]
    except FileNotFoundError:
        raise
    except (OSError, EOFError, KeyError, ValueError, zipfile.BadZipFile, zlib.error) as exc:
        raise ValueError(damaged.format(f"{type(exc).__name__}: {exc}")) from exc
    if meta.get("version") != CHECKPOINT_VERSION:
        raise ValueError(f"checkpoint version must be {CHECKPOINT_VERSION}, got "
                         f"{meta.get('version')!r} in {path}")
    needed = Simulation._ARRAYS + (Simulation._FRICTION_ARRAYS
                                   if meta.get("material", {}).get("mu", 0.0) > 0 else ())
    if "step" in samples:
        # checkpoints from before simple shear: no shear so far, the fabric unknown
        n = len(samples["step"])
        for k, fill in _LATER_SAMPLES.items():
            samples.setdefault(k, [np.array(fill)] * n)
    missing = ([k for k in _CHECKPOINT_META if k not in meta]
               + [f"state_{k}" for k in needed if k not in state]
               + [f"sample_{k}" for k in ("step", *TRACE_VARIABLES) if k not in samples])
    if missing:
        raise ValueError(damaged.format(f"missing {', '.join(missing)}"))
    return meta, state, samples, radius, box0


def run(packing: Packing, protocol, *, dt: float | None = None, sample_every: int = 100,
        skin: float | None = None, progress: bool = False, checkpoint=None,
        checkpoint_every_s: float | None = 60.0, max_steps: int | None = None,
        dump=None, allow_unstable: bool = False) -> RunResult:
    """Run ``protocol`` on ``packing`` and return the sampled trace.

    Parameters
    ----------
    packing : Packing
        Initial state (not modified).
    protocol : a protocol of :data:`dem_link.protocols.PROTOCOLS`
        The deformation to apply.
    dt : float or None
        Time step [s], default shortest contact time / 50.
    sample_every : int
        Measure every this many steps [steps] of each stage (and at the start and
        the end of every stage).
    skin : float or None
        Verlet skin [m], default 0.5 r_min.
    progress : bool
        Show a progress bar with the time remaining (tqdm; silently none without it).
    checkpoint : path or None
        Write the full run state there (``.npz``) every ``checkpoint_every_s``
        seconds of wall time and at the end; :func:`resume` continues it. A
        path where no file can be written is refused before the run starts.
    checkpoint_every_s : float or None
        Wall-time interval between checkpoints [s]; None: only at the end.
    max_steps : int or None
        Stop after this many steps (checkpointed, ``complete=False``).
    dump : dem_link.DumpWriter or None
        Write a snapshot (LAMMPS dump, for OVITO or ParaView) at every step that is a
        multiple of its ``every``, the start included.
    allow_unstable : bool
        Accept a step above the stability bound (only to test the blow-up guard).

    Returns
    -------
    RunResult
        ``trace`` (Dataset over ``step``), final ``packing``, ``complete``, and the
        cost: ``steps``, ``wall_time``, ``steps_per_second``, ``n_rebuilds``.

    Examples
    --------
    >>> from dem_link import random_packing, DiagonalStrain
    >>> p = random_packing(n_spheres=64, phi=0.3, seed=0)
    >>> res = run(p, DiagonalStrain(rates=(0, 0, 0), duration=1e-7), sample_every=10)
    >>> int(res.trace.sizes["step"]) > 1
    True
    """
    if not hasattr(protocol, "stages") or not hasattr(protocol, "to_dict"):
        raise TypeError(f"protocol must be a protocol object, got {type(protocol).__name__}")
    sample_every = check_integer("sample_every", sample_every, minimum=1)
    if max_steps is not None:
        max_steps = check_integer("max_steps", max_steps, minimum=0)
    if checkpoint_every_s is not None:
        checkpoint_every_s = check_real("checkpoint_every_s", checkpoint_every_s, positive=True)
    if checkpoint is not None:
        checkpoint = _check_writable(checkpoint)
    _check_dump(dump)
    sim = Simulation(packing, dt=dt, skin=skin, allow_unstable=allow_unstable)
    stages = protocol.stages(sim.phi, sim.dt)
    runner = _Runner(sim, protocol, {"sample_every": sample_every}, stages)
    return runner.go(progress=progress, checkpoint=checkpoint,
                     checkpoint_every_s=checkpoint_every_s, max_steps=max_steps, dump=dump)


def _check_dump(dump) -> None:
    if dump is not None and not (callable(getattr(dump, "write", None)) and hasattr(dump, "every")):
        raise TypeError(f"dump must be a dem_link.DumpWriter or None, got {type(dump).__name__}")


def resume(checkpoint, *, progress: bool = False, checkpoint_every_s: float | None = 60.0,
           max_steps: int | None = None, dump=None) -> RunResult:
    """Continue a run from its checkpoint file; equal to an uninterrupted run.

    The checkpoint is updated as the run goes on. A finished run returns its
    result at once.

    Parameters
    ----------
    checkpoint : path
        A checkpoint written by :func:`run` or :func:`resume` (``.npz``).
    progress, checkpoint_every_s, max_steps, dump
        As for :func:`run` (a dump goes on from the checkpoint's step).

    Returns
    -------
    RunResult
        The whole run's trace (from its first sample), final packing, completeness.

    Raises
    ------
    ValueError
        When the checkpoint is damaged, of another version, or cannot be written.
    """
    checkpoint = _check_writable(checkpoint)
    _check_dump(dump)
    meta, state, samples, radius, box0 = _read_checkpoint(checkpoint)
    state["step"] = meta["step"]
    state["n_rebuilds"] = meta["n_rebuilds"]
    mat = Material(**meta["material"])
    packing = Packing(radii=radius, positions=state["pos"], velocities=state["vel"],
                      box=state["box"], material=mat, forces=state["force"],
                      seed_entropy=meta["seed_entropy"])
    sim = Simulation(packing, dt=meta["dt"], skin=meta["skin"], allow_unstable=True)
    sim.set_state(state)
    sim.time0 = meta["time0"]
    # checkpoints from before simple shear have no shear rate, those from before
    # stress control no control (Stage's defaults)
    stages = [Stage(tuple(r), *rest[:4], *[StressControl(**c) for c in rest[4:] if c is not None])
              for r, *rest in meta["stages"]]
    runner = _Runner(sim, protocol_from_dict(meta["protocol"]), meta["config"], stages,
                     meta["stage_index"], meta["stage_done"], samples, box0, meta.get("control_rate", 0.0))
    return runner.go(progress=progress, checkpoint=checkpoint,
                     checkpoint_every_s=checkpoint_every_s, max_steps=max_steps, dump=dump)


def prepare(packing: Packing, *, phi: float, strain_rate: float | None = None,
            relax_steps: int = 20000, dt: float | None = None) -> Packing:
    """Compress (or expand) isotropically to ``phi`` quickly, then relax at fixed box.

    A fast preparation below jamming, not a quasi-static protocol: the
    default volumetric strain rate is ``2e-5 / dt`` [1/s] (a strain of 2e-5
    per step); ``relax_steps`` steps at fixed box follow.

    Parameters
    ----------
    packing : Packing
        Initial state (not modified).
    phi : float
        Target volume fraction [1], 0 < phi <= 1.
    strain_rate : float or None
        Volumetric strain rate [1/s], default ``2e-5 / dt``.
    relax_steps : int
        Steps at fixed box after the compression [steps].
    dt : float or None
        Time step [s], default shortest contact time / 50.

    Returns
    -------
    Packing
        The state at ``phi`` after the relaxation.

    Raises
    ------
    ValueError
        When ``strain_rate`` is so high that not one step would be done (the
        default rate doing at least one), or so low that the steps overflow int64.

    Examples
    --------
    >>> from dem_link import random_packing
    >>> p = prepare(random_packing(n_spheres=100, phi=0.3, seed=0), phi=0.5, relax_steps=10)
    >>> round(p.phi, 3)
    0.5
    """
    phi = check_real("phi", phi, positive=True, maximum=1.0)
    relax_steps = check_integer("relax_steps", relax_steps, minimum=0)
    sim = Simulation(packing, dt=dt)
    rate = (PREPARE_STEP_STRAIN / sim.dt if strain_rate is None
            else check_real("strain_rate", strain_rate, positive=True))
    phi0 = sim.phi
    ev = math.log(phi0 / phi)  # ln V_target/V_now
    steps = abs(ev) / (rate * sim.dt)
    _check_count("strain_rate", rate, steps)
    n = int(round(steps))
    if n == 0 and round(abs(ev) / PREPARE_STEP_STRAIN) > 0:
        # no step at this rate, where the default rate would step: phi not reached
        # (a strain below half a default step counts as being at phi already)
        raise ValueError(
            f"strain_rate={rate:.4g} 1/s is too high to go from phi={phi0:.6g} to "
            f"phi={phi:.6g}: the strain |ln(phi/phi0)| = {abs(ev):.3g} is less than half a "
            f"step (rate * dt = {rate * sim.dt:.3g}), so the packing would stay at "
            f"phi={phi0:.6g}; use strain_rate <= {abs(ev) / sim.dt:.3g} 1/s "
            f"(default {PREPARE_STEP_STRAIN:g} / dt)")
    if n > 0:
        r = ev / (n * sim.dt) / 3.0
        sim.advance(n, (r, r, r))
    sim.advance(relax_steps)
    return sim.packing
