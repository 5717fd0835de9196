"""``montecarlo.run``: one scene, one engine, one Dataset."""

from __future__ import annotations

import logging

import numba
import numpy as np
import xarray as xr

from landscape import Landscape
from _mesocompaction.checks import check_choice, check_memory, check_real
from _mesocompaction.seeding import child_key

from . import _kernels, exact
from _mesocompaction.progress import progress_bar
from .results import build_dataset, combine_realizations, merge_blocks
from .scene import Scene

__all__ = ["run", "ENGINES", "ENGINE_CHOICES", "choose_engine", "resting_acceptance", "EXACT_BUDGET", "REJECTION_FREE_BELOW"]

log = logging.getLogger(__name__)

#: Walker-steps per kernel call: about 0.1 s of work, so progress moves and an
#: interrupt is answered between calls. Splitting never changes the result.
_CHUNK_WALKER_STEPS = 2 * 10**7
_MAX_CALLS = 1000


def _segments(scene: Scene):
    """Per stage: (stage, taps[], record[]) and the step count of each sample.

    A segment is a run of taps within one stage ending either at a sample
    (record = its index) or at the stage's end (record = -1).
    """
    sample_taps = scene.sample_taps
    index = {t: j for j, t in enumerate(sample_taps)}
    plan, sample_steps = [], [0] * len(sample_taps)
    tap, step = 0, 0
    for number, stage in enumerate(scene.protocol.stages()):
        # The initial state is recorded by an empty first segment of the first stage.
        taps, record = ([0], [index[0]]) if number == 0 and 0 in index else ([], [])
        end = tap + stage.taps
        cuts = [t for t in sample_taps if tap < t <= end]
        for t in cuts + ([] if end in index else [end]):
            taps.append(t - tap)
            record.append(index.get(t, -1))
            step += taps[-1] * stage.steps_per_tap
            tap = t
            if record[-1] >= 0:
                sample_steps[record[-1]] = step
        plan.append((stage, taps, record))
    return plan, sample_steps


def _chunked(taps, record, max_taps):
    """Split long segments into pieces of at most ``max_taps`` (recording only at the end)."""
    out_taps, out_record = [], []
    for n, r in zip(taps, record):
        while n > max_taps:
            out_taps.append(max_taps)
            out_record.append(-1)
            n -= max_taps
        out_taps.append(n)
        out_record.append(r)
    return out_taps, out_record


def _initial_state(scene: Scene, key):
    state = np.empty((scene.walkers, 4), dtype=np.uint64)
    _kernels.seed_walkers(key, 0, state)
    positions = np.empty(scene.walkers, dtype=np.int64)
    if isinstance(scene.start, str):  # "uniform": each walker's first draw
        _kernels.draw_uniform_sites(state, scene.n_sites, positions)
    else:
        positions[:] = scene.start
    return positions, state


class _MetropolisStepper:
    """Step-by-step Metropolis: one draw per step, acceptance table per stage."""

    def __init__(self, ls, walkers):
        self.thresh = np.empty(2 * ls.n_sites, dtype=np.uint64)

    def stage(self, ls, temperature, periodic):
        _kernels.metropolis_thresholds(ls.energy, temperature, periodic, self.thresh)
        return _CHUNK_WALKER_STEPS  # walker-steps per call: every step costs a draw

    def advance(self, walkers, periodic, taps, record, stage, ls, inv_scale, acc):
        _kernels.metropolis_advance(*walkers, self.thresh, periodic, taps, record, stage.steps_per_tap,
                                    stage.quench, ls.energy, inv_scale, *acc)


class _RejectionFreeStepper:
    """Rejection-free sampling of the same chain: a geometric holding time per visit."""

    def __init__(self, ls, walkers):
        self.log_stay = np.empty(ls.n_sites)
        self.right_thresh = np.empty(ls.n_sites, dtype=np.uint64)
        self.wait = np.empty(walkers)
        self.basins = _basin_weights(ls)

    def stage(self, ls, temperature, periodic):
        _kernels.rejection_free_tables(ls.energy, temperature, periodic, self.log_stay, self.right_thresh)
        self.wait[:] = -1.0  # holding times are redrawn at the new temperature (memoryless: exact)
        # walker-steps per call: the work is one draw per move, about acceptance x steps
        acceptance = self.basins @ -np.expm1(self.log_stay)
        return int(min(_CHUNK_WALKER_STEPS / max(acceptance, 1e-9), 2.0**62))

    def advance(self, walkers, periodic, taps, record, stage, ls, inv_scale, acc):
        positions, winding, state = walkers
        _kernels.rejection_free_advance(positions, winding, state, self.wait, self.log_stay, self.right_thresh,
                                        periodic, taps, record, stage.steps_per_tap, stage.quench, ls.energy,
                                        inv_scale, *acc)


#: Observables computed from the walkers' recorded (unwrapped) positions.
_POSITION_OBSERVABLES = ("positions", "msd", "mad", "two_time", "occupation")


def _position_observables(scene, start, unwrapped) -> dict:
    """Observables built from the unwrapped positions at the samples (rows)."""
    n = scene.n_sites
    data = {}
    if "positions" in scene.observables:
        data["positions"] = (("tap", "walker"), unwrapped % n)
    displacement = (unwrapped - start).astype(np.float64)
    if "msd" in scene.observables:
        data["msd"] = (("tap",), np.mean(displacement**2, axis=1))
    if "mad" in scene.observables:
        data["mad"] = (("tap",), np.mean(np.abs(displacement), axis=1))
    if "two_time" in scene.observables:
        s = unwrapped.shape[0]
        msd2, overlap = np.empty((s, s)), np.empty((s, s))
        for j in range(s):
            d = (unwrapped - unwrapped[j]).astype(np.float64)
            msd2[j] = np.mean(d**2, axis=1)
            overlap[j] = np.mean(unwrapped % n == unwrapped[j] % n, axis=1)
        data["two_time_msd"] = (("tap_w", "tap"), msd2)
        data["two_time_overlap"] = (("tap_w", "tap"), overlap)
    if "occupation" in scene.observables:
        data["occupation"] = (("tap", "site"), np.stack([np.bincount(row % n, minlength=n) for row in unwrapped]))
    return data


def _energy_observables(scene, ls, mean, var) -> dict:
    """Energy and density statistics from the walkers' mean and variance of energy in
    units of ``ls.energy_scale`` (so nothing overflows on the way; an energy variance
    beyond the float range is reported as inf, the density's stays finite)."""
    s = ls.energy_scale
    data = {}
    if "energy" in scene.observables:
        with np.errstate(over="ignore"):
            data["energy"] = (("tap",), mean * s)
            data["energy_var"] = (("tap",), var * s * s)
    if "density" in scene.observables:
        data["density"] = (("tap",), ls.density(mean * s))
        data["density_var"] = (("tap",), var / ((ls.v_mean - ls.v_min) / s) ** 2)
    return data


def _run_sampler(stepper_class, name):
    def run_engine(scene: Scene, ls, key, progress: bool):
        periodic = ls.boundary == "periodic"
        n_samples = len(scene.sample_taps)
        n_blocks = -(-scene.walkers // _kernels.BLOCK)
        mean_acc = np.zeros((n_blocks, n_samples))
        m2_acc = np.zeros((n_blocks, n_samples))
        keep_positions = any(o in scene.observables for o in _POSITION_OBSERVABLES)
        positions_out = np.empty((n_samples if keep_positions else 0, scene.walkers), dtype=np.int64)
        scale = ls.energy_scale
        positions, state = _initial_state(scene, key)
        start = positions.copy()
        winding = np.zeros(scene.walkers, dtype=np.int64)
        stepper = stepper_class(ls, scene.walkers)
        plan, sample_steps = _segments(scene)
        total = scene.walkers * sum(sum(taps) * stage.steps_per_tap for stage, taps, _ in plan)
        with progress_bar(total, name, progress) as bar:
            for stage, taps, record in plan:
                per_call = stepper.stage(ls, stage.temperature, periodic)
                # about 0.1 s of work per call, and never more than _MAX_CALLS calls per stage
                max_taps = max(1, per_call // (scene.walkers * stage.steps_per_tap), -(-stage.taps // _MAX_CALLS))
                for n, r in zip(*_chunked(taps, record, max_taps)):
                    stepper.advance((positions, winding, state), periodic, np.array([n], dtype=np.int64),
                                    np.array([r], dtype=np.int64), stage, ls, 1.0 / scale,
                                    (mean_acc, m2_acc, positions_out))
                    bar.update(n * stage.steps_per_tap * scene.walkers)
        counts = np.full(n_blocks, _kernels.BLOCK)
        counts[-1] = scene.walkers - _kernels.BLOCK * (n_blocks - 1)
        data = _energy_observables(scene, ls, *merge_blocks(mean_acc, m2_acc, counts))
        if keep_positions:
            data.update(_position_observables(scene, start, positions_out))
        return data, sample_steps, {}

    return run_engine


def _run_rg(scene: Scene, ls, key, progress: bool, log_t0: float):
    """Each walker at the bottom of its Gamma-valley, Gamma = T ln(t / t0) (see ``rg``)."""
    from . import rg

    stages = scene.protocol.stages()
    if len(stages) != 1:
        raise ValueError(f"engine 'rg' needs one temperature (a Tapping protocol), got {len(stages)} stages")
    stage = stages[0]
    decimation = rg.decimate(ls)
    positions, state = _initial_state(scene, key)
    start = positions.copy()
    winding = np.zeros(scene.walkers, dtype=np.int64)
    _kernels.descend_walkers(positions, winding, state, ls.energy, ls.boundary == "periodic")
    basins = positions + winding * ls.n_sites
    sample_steps = [t * stage.steps_per_tap for t in scene.sample_taps]
    gammas = rg.scale(stage.temperature, sample_steps, log_t0)
    unwrapped = rg.valley_bottoms(decimation, basins, gammas)
    if scene.sample_taps[0] == 0:
        unwrapped[0] = start  # tap 0 is the initial state itself
    scaled = ls.energy[unwrapped % ls.n_sites] / ls.energy_scale
    data = _energy_observables(scene, ls, scaled.mean(axis=1), scaled.var(axis=1))
    if any(o in scene.observables for o in _POSITION_OBSERVABLES):
        data.update(_position_observables(scene, start, unwrapped))
    return data, sample_steps, {"rg_log_t0": log_t0}


#: Observables the exact engine returns (ensemble means of the distribution).
EXACT_OBSERVABLES = ("energy", "density", "occupation")


def _start_distribution(scene: Scene, n: int) -> np.ndarray:
    """The walkers' start as a distribution over sites (uniform, one site, or the
    empirical distribution of the given start sites)."""
    if isinstance(scene.start, str):
        return np.full(n, 1.0 / n)
    if isinstance(scene.start, int):
        p = np.zeros(n)
        p[scene.start] = 1.0
        return p
    return np.bincount(scene.start, minlength=n) / scene.walkers


def _check_exact(scene: Scene) -> None:
    extra = [o for o in scene.observables if o not in EXACT_OBSERVABLES]
    if extra:
        raise ValueError(f"engine 'exact' returns ensemble means only ({', '.join(EXACT_OBSERVABLES)}); "
                         f"observables {extra} need a sampling engine ('metropolis' or 'rejection_free')")
    work = exact.cost(scene)
    if any(stage.quench for stage in scene.protocol.stages()) and work > exact.QUENCH_BUDGET:
        raise ValueError(f"engine 'exact' propagates a quenched protocol tap by tap: this scene needs {work:.2g} "
                         f"site-updates, beyond {exact.QUENCH_BUDGET:.0e}; use 'rejection_free' or fewer taps")
    check_memory("engine 'exact' on this scene", exact.memory_estimate(scene, numba.get_num_threads()))


def _run_exact(scene: Scene, ls, key, progress: bool):
    """The master equation: the site distribution, propagated (see ``montecarlo.exact``)."""
    _check_exact(scene)
    n = ls.n_sites
    scaled = ls.energy / ls.energy_scale
    plan, sample_steps = _segments(scene)
    n_samples = len(scene.sample_taps)
    mean, var = np.empty(n_samples), np.empty(n_samples)
    occupation = np.empty((n_samples, n)) if "occupation" in scene.observables else None
    p = _start_distribution(scene, n)
    with progress_bar(exact.cost(scene), "exact", progress, unit="site-update") as bar:
        for stage, taps, record in plan:
            chain = exact.Propagator(ls, stage.temperature)
            stage_start, done = p, 0
            for n_taps, r in zip(taps, record):
                done += n_taps
                if stage.quench:  # tap by tap, from the previous segment, in ~0.1 s pieces
                    per_tap = (stage.steps_per_tap + 1) * n
                    piece = max(1, _CHUNK_WALKER_STEPS // per_tap)
                    for first in range(0, n_taps, piece):
                        p = chain.quenched_taps(p, min(piece, n_taps - first), stage.steps_per_tap)
                        bar.update(min(piece, n_taps - first) * per_tap)
                else:  # from the stage's start: errors do not pile up over samples
                    p = chain.steps(stage_start, done * stage.steps_per_tap)
                    bar.update(exact.propagation_cost(ls))
                if r >= 0:
                    total = p.sum()
                    mean[r] = p @ scaled / total
                    var[r] = p @ (scaled - mean[r]) ** 2 / total
                    if occupation is not None:
                        occupation[r] = scene.walkers * p / total
    data = _energy_observables(scene, ls, mean, var)
    if occupation is not None:
        data["occupation"] = (("tap", "site"), occupation)
    return data, sample_steps, {"exact_method": exact.METHOD}


#: Engines by name. Each takes (scene, landscape, walker key, progress, **options) and
#: returns (data, sample_steps, attrs).
ENGINES = {
    "metropolis": _run_sampler(_MetropolisStepper, "metropolis"),
    "rejection_free": _run_sampler(_RejectionFreeStepper, "rejection_free"),
    "exact": _run_exact,
    "rg": _run_rg,
}


#: Acceptance at rest (``resting_acceptance``) below which "auto" samples with holding
#: times: the measured crossover of the two samplers' wall times on a Sinai landscape
#: (``benchmarks/throughput.py``).
REJECTION_FREE_BELOW = 0.2
#: Largest exact propagation (site-updates) "auto" chooses: about 10 s of contour solves
#: (4e7 site-updates/s measured on 2^20 sites), 2 s of quenched taps.
EXACT_BUDGET = 4 * 10**8


def _basin_weights(ls) -> np.ndarray:
    """The share of sites whose zero-temperature descent ends at each site (the local
    minima's basins; a local maximum counts half to each side)."""
    n = ls.n_sites
    via_left, via_right = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
    _kernels.descent_targets(ls.energy, ls.boundary == "periodic", via_left, via_right)
    return (np.bincount(via_left, minlength=n) + np.bincount(via_right, minlength=n)) / (2.0 * n)


def resting_acceptance(scene: Scene, ls) -> float:
    """The acceptance of a walker at rest: the chance that a proposal is accepted at the
    local minima where the descent from a uniform start ends (each weighted by its basin),
    averaged over all the protocol's steps. Walkers spend most steps near such minima, so
    this is the acceptance that decides what rejections cost (about ``exp(-step / T)``
    on a Sinai landscape, while the plain site average stays near 1/2 at any T)."""
    n, periodic = ls.n_sites, ls.boundary == "periodic"
    basin = _basin_weights(ls)
    left, right = np.empty(n), np.empty(n)
    weighted, steps = 0.0, 0
    for stage in scene.protocol.stages():
        _kernels.move_probabilities(ls.energy, stage.temperature, periodic, left, right)
        k = stage.taps * stage.steps_per_tap
        weighted += k * (basin @ (left + right))
        steps += k
    return weighted / steps


def choose_engine(scene: Scene) -> tuple[str, str]:
    """The engine "auto" runs for ``scene``, and why (see ``run``)."""
    means_only = all(o in EXACT_OBSERVABLES for o in scene.observables)
    work = exact.cost(scene)
    if means_only and work <= EXACT_BUDGET:
        return "exact", (f"only ensemble means asked and the master equation costs {work:.2g} site-updates "
                         f"(<= {EXACT_BUDGET:.0e}): no sampling noise")
    why_not = (f"observables {[o for o in scene.observables if o not in EXACT_OBSERVABLES]} need sampling"
               if not means_only else f"the master equation would cost {work:.2g} site-updates (> {EXACT_BUDGET:.0e})")
    ls = scene.landscape if isinstance(scene.landscape, Landscape) else scene.landscape.build(_realization_seed(scene.seed, 0))
    acceptance = resting_acceptance(scene, ls)
    if acceptance < REJECTION_FREE_BELOW:
        return "rejection_free", (f"{why_not}; acceptance at rest {acceptance:.3g} < {REJECTION_FREE_BELOW}: "
                                  f"holding times skip the rejected proposals")
    return "metropolis", f"{why_not}; acceptance at rest {acceptance:.3g} >= {REJECTION_FREE_BELOW}"


#: What ``engine=`` accepts: "auto" or an engine's name.
ENGINE_CHOICES = ("auto",) + tuple(ENGINES)


def run(scene: Scene, *, engine: str = "metropolis", progress: bool | None = None,
        log_t0: float | None = None) -> xr.Dataset:
    """Run ``scene`` with ``engine`` and return the observables as an ``xarray.Dataset``.

    Parameters
    ----------
    scene : Scene
    engine : str
        "auto" or one of ``ENGINES``, which all obey the chain of ``DESIGN.md``:

        - "metropolis" samples the chain step by step;
        - "rejection_free" samples the same chain exactly by drawing, at each
          visit, the geometric number of steps before the walker moves and the
          direction of the move: far faster when acceptance is low (cold
          scenes), slower when most proposals are accepted;
        - "exact" propagates the site distribution (the master equation, see
          ``montecarlo.exact``): energy, density and occupation with no sampling
          noise, at a cost independent of the number of steps (tap by tap with
          a quench);
        - "rg" puts every walker at the bottom of its renormalised valley at
          Gamma = T ln(t / t0) (asymptotic, Gamma >> step, T; cost independent of
          t; see ``montecarlo.rg``);
        - "auto" runs the cheapest engine that is exact for the request:
          "exact" when only energy, density or occupation are asked and the
          propagation costs at most ``EXACT_BUDGET`` site-updates, else
          "rejection_free" when the acceptance at rest (``resting_acceptance``)
          is below ``REJECTION_FREE_BELOW``, else "metropolis". Never "rg" (it is
          asymptotic). The choice and the reason are in the attrs
          ``engine`` and ``engine_reason``.
    progress : bool or None
        Show a progress bar (tqdm, if installed); None shows one for about a
        second of work or more (2e8 walker-steps, or site-updates for "exact").
    log_t0 : float, optional
        ln t0 for engine "rg" (default ``rg.DEFAULT_LOG_T0`` = 4.0, calibrated
        against Metropolis at T = step = 1).

    Returns
    -------
    xarray.Dataset
        Coordinate ``tap`` (the sampled taps, 0 = initial state) and ``step``;
        ``energy``/``energy_var``, ``density``/``density_var`` over ``tap``, and
        ``positions`` over ``(tap, walker)``, as requested. Attrs record the
        engine, seed entropy and the scene as JSON.

    Examples
    --------
    >>> import landscape, montecarlo
    >>> scene = montecarlo.Scene(landscape=landscape.sinai(1000, seed=1), walkers=1000,
    ...                          protocol=montecarlo.Tapping(temperature=1.0, taps=100), seed=3)
    >>> ds = montecarlo.run(scene)
    >>> ds.density.dims, ds.attrs["engine"]
    (('tap',), 'metropolis')
    >>> montecarlo.run(scene, engine="auto").attrs["engine"]
    'exact'
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a montecarlo.Scene, got {type(scene).__name__}")
    check_choice("engine", engine, ENGINE_CHOICES)
    options = {}
    if engine == "rg":
        from .rg import DEFAULT_LOG_T0

        options["log_t0"] = DEFAULT_LOG_T0 if log_t0 is None else check_real("log_t0", log_t0)
    elif log_t0 is not None:
        raise ValueError(f"log_t0 is an option of engine 'rg' only, not of {engine!r}")
    reason = None
    if engine == "auto":
        engine, reason = choose_engine(scene)
        log.info("engine 'auto' chose %r: %s", engine, reason)
    if progress is None:
        steps = sum(s.taps * s.steps_per_tap for s in scene.protocol.stages())
        progress = (exact.cost(scene) if engine == "exact" else scene.walkers * steps) >= 2 * 10**8
    log.debug("running %s with engine %s", scene, engine)
    if isinstance(scene.landscape, Landscape):
        ds = _run_on(scene, scene.landscape, child_key(scene.seed), engine, bool(progress), options)
    else:
        datasets = []
        with progress_bar(scene.realizations, "realizations", bool(progress) and scene.realizations > 1,
                          unit="landscape") as bar:
            for r in range(scene.realizations):
                ls = scene.landscape.build(_realization_seed(scene.seed, r))
                datasets.append(_run_on(scene, ls, child_key(scene.seed, 1, r), engine, bool(progress), options))
                bar.update()
        ds = combine_realizations(datasets)
    if reason is not None:
        ds.attrs.update(engine_requested="auto", engine_reason=reason)
    return ds


def _realization_seed(seed: np.random.SeedSequence, r: int) -> np.random.SeedSequence:
    """Landscape r's seed: a child of the scene's seed named (0, r)."""
    return np.random.SeedSequence(seed.entropy, spawn_key=tuple(seed.spawn_key) + (0, r))


def _run_on(scene, ls, key, engine, progress, options=None):
    data, sample_steps, attrs = ENGINES[engine](scene, ls, key, progress, **(options or {}))
    return build_dataset(scene, ls, engine=engine, sample_steps=sample_steps, data=data, extra_attrs=attrs)
