"""Fit the compaction model itself, a scene run by an engine, to measured curves."""

from __future__ import annotations

import itertools
import logging
from dataclasses import dataclass, replace

import numpy as np
import xarray as xr
from scipy.optimize import least_squares

from landscape import Recipe
from _mesocompaction.checks import check_choice, check_integer, check_real
from _mesocompaction.progress import progress_bar
from _mesocompaction.provenance import provenance

from ..engines import plan, run
from ..protocols import Tapping
from ..scene import Scene
from ._laws import AIC_FORMULA, BIC_FORMULA, BOUND_RTOL, _checked_names, _checked_sigma, information_criteria

__all__ = ["model", "TEMPERATURE_MAPS", "UNDETERMINED_STDERR", "MODEL_PARAMETERS"]

logger = logging.getLogger("montecarlo.fit")

#: How the temperature of each curve follows from the parameters (``curve`` the curve
#: dimension's coordinate, e.g. the tap amplitude): "shared", one ``temperature`` for all;
#: "each", one ``temperature[<curve value>]`` per curve; "power",
#: ``T = temperature_ref * (curve / curve_ref) ** temperature_exponent`` with ``curve_ref`` the
#: geometric mean of the curve coordinate (monotone in the amplitude).
TEMPERATURE_MAPS = ("shared", "each", "power")

#: The parameters ``free`` and ``fixed`` may name, besides the temperatures of the map:
#: scene parameters and the two ends of the density map ``rho = rho_loose + (rho_dense -
#: rho_loose) * nu``.
MODEL_PARAMETERS = {
    "steps_per_tap": "Monte Carlo steps per tap (integer, profiled over a log grid)",
    "quench": "zero-temperature relaxation after every tap (both values tried)",
    "step": "the landscape recipe's step size [epsilon]",
    "n_sites": "the landscape recipe's number of sites (integer, profiled over a log grid)",
    "rho_loose": "measured value at nu = 0, the loosest state [units of data]",
    "rho_dense": "measured value at nu = 1, the densest state [units of data]",
}

#: A parameter, or a combination, whose standard error in its natural coordinate exceeds this
#: is not determined by the data. Natural coordinates: the logarithm of positive parameters
#: (so 1 is a factor e), the ends of the density map in units of the data's range, the
#: temperature exponent times the largest ``|ln(curve / curve_ref)|`` (the change of ln T it
#: makes across the curves).
UNDETERMINED_STDERR = 1.0

#: Finite-difference steps in natural coordinates: small where the engine is exact
#: (noise-free to ~1e-13), wide for the samplers, whose curves move in jumps as walkers'
#: decisions flip (common random numbers: the scene's seed in every evaluation).
_EXACT_STEP = 1e-4
_SAMPLED_STEP = 0.05
#: Integer parameters: the neighbours used for the derivative are about this far in ln.
_INTEGER_STEP = 0.25
#: Iterations of one least-squares fit: a degenerate direction would otherwise be walked
#: along for hundreds (each costs one run per curve and parameter).
_MAX_ITERATIONS = 40
#: The starting grid (see ``_grid_start``): points per parameter, up to this many parameters.
_GRID_POINTS = 5
_GRID_POINTS_1D = 9
_GRID_DIMENSIONS = 3
_ENDS = ("rho_loose", "rho_dense")
_LOG_SCALED = {"step", "temperature_ref", "steps_per_tap", "n_sites"}
_DISCRETE = ("steps_per_tap", "n_sites", "quench")


@dataclass
class _Problem:
    """Everything fixed during the fit: data, scene, what is free and how curves are made."""

    y: np.ndarray                 # (curves, taps)
    sigma: np.ndarray | None      # (curves, taps) or None (unweighted)
    taps: np.ndarray              # the data's taps (int)
    curve_dim: str | None
    curve_values: np.ndarray | None
    curve_ref: float | None
    scene: Scene
    engine: str
    temperature_map: str
    continuous: list              # free continuous scene parameters, in order
    lower: np.ndarray             # their bounds and start, natural coordinates
    upper: np.ndarray
    start: np.ndarray
    discrete: dict                # name -> candidate values
    given: dict                   # every scene parameter's value when not free
    ends_fixed: dict              # end name -> value

    @property
    def sampled(self) -> bool:
        return self.engine in ("metropolis", "rejection_free")

    @staticmethod
    def natural(name: str, value: float) -> float:
        """The natural coordinate of a continuous parameter: ln, but the exponent as it is."""
        return float(value) if name == "temperature_exponent" else float(np.log(value))

    @staticmethod
    def plain(name: str, u: float) -> float:
        return float(u) if name == "temperature_exponent" else float(np.exp(u))

    def temperatures(self, values: dict) -> np.ndarray:
        k = 1 if self.curve_values is None else self.curve_values.size
        if self.temperature_map == "shared":
            return np.full(k, values["temperature"])
        if self.temperature_map == "each":
            return np.array([values[_each_name(v)] for v in self.curve_values])
        return values["temperature_ref"] * (self.curve_values / self.curve_ref) ** values["temperature_exponent"]

    def scene_at(self, values: dict, temperature: float) -> Scene:
        """The scene of one parameter point and temperature, sampled at the data's taps."""
        landscape = self.scene.landscape
        if isinstance(landscape, Recipe) and ("step" in values or "n_sites" in values):
            params = dict(landscape.params)
            for name in ("step", "n_sites"):
                if name in values:
                    params[name] = int(values[name]) if name == "n_sites" else values[name]
            landscape = Recipe(generator=landscape.generator, params=params)
        protocol = Tapping(temperature=float(temperature), taps=int(self.taps.max()),
                           steps_per_tap=int(values["steps_per_tap"]), quench=bool(values["quench"]))
        return self.scene.replace(landscape=landscape, protocol=protocol, samples=tuple(int(t) for t in self.taps),
                                  observables=("density",))

    def curves(self, values: dict):
        """The model's nu at the data's taps, (curves, taps), and its sampling variance."""
        nus, variances = [], []
        for temperature in self.temperatures(values):
            one = self.scene_at(values, temperature)
            ds = run(one, engine=self.engine, progress=False).sel(tap=self.taps)
            if "realization" in ds.dims:
                r = ds.sizes["realization"]
                nu = ds["density_quenched"].values
                var = ds["density_quenched_sem"].values ** 2 if r > 1 else np.zeros_like(nu)
                if self.sampled:
                    var = var + ds["density_var"].mean("realization").values / (one.walkers * r)
            else:
                nu = ds["density"].values
                var = ds["density_var"].values / one.walkers if self.sampled else np.zeros_like(nu)
            nus.append(nu)
            variances.append(var)
        return np.array(nus), np.array(variances)


def _each_name(value) -> str:
    return f"temperature[{float(value):g}]"


def model(data: xr.DataArray, scene: Scene, free: dict, *, sigma=None, dim: str = "tap",
          temperature_map: str = "shared", fixed: dict | None = None, p0: dict | None = None,
          engine: str = "auto", candidates: int = 7, progress: bool | None = None) -> xr.Dataset:
    """Fit the landscape model (``scene`` run by an engine) to one or several measured curves.

    The measured quantity is the model's density ``nu`` through an affine map,
    ``rho = rho_loose + (rho_dense - rho_loose) * nu`` (``nu = 0`` the loosest state, the
    walkers spread uniformly; ``nu = 1`` all walkers at the landscape's minimum), whose
    ends are fitted unless given in ``fixed``. Several curves (another dimension of
    ``data``, e.g. the tap amplitude) are fitted at once with every parameter shared,
    their temperatures following ``temperature_map``: a global fit. The scene's protocol
    becomes ``Tapping(temperature, taps=max tap, steps_per_tap, quench)`` sampled at the
    data's taps.

    Continuous parameters (temperatures, ``step``) are fitted by least squares with the map's
    ends solved exactly at every evaluation; integer ones (``steps_per_tap``, ``n_sites``)
    and ``quench`` are profiled: the continuous fit is repeated for each of up to
    ``candidates`` log-spaced values in their bounds, and the best is kept (the profile is
    in the result). Without ``p0`` the search starts from the best point of a coarse grid
    over the bounds (9 points for one parameter, 5 per parameter for up to 3) and the scene's
    values; the power map starts from a power law through per-curve temperatures. The exact engine ("auto" picks it where it applies) has no noise, so
    the objective is smooth; with a sampling engine every evaluation uses the scene's seed
    (common random numbers) and the sampling variance of the model's curve is added to
    ``sigma**2`` in the weights.

    **Identifiability.** The standard errors come from the Jacobian of the weighted
    residuals at the best fit in natural coordinates (logarithms of positive parameters,
    the map's ends in units of the data's range, ``ln(rho_dense - rho_loose)`` for its
    scale). A parameter whose standard error there exceeds :data:`UNDETERMINED_STDERR` is
    not determined: its ``value`` and ``stderr`` are NaN (``best_fit`` keeps the point the
    fitted curves use), ``converged`` is False, and the combinations the data do determine
    are reported (``combination_*``), e.g. ``temperature^1 * (rho_dense -
    rho_loose)^1`` in the logarithmic regime, where ``nu`` grows as
    ``(4/3) T / (v_mean - v_min) ln(t s / t0)`` and only the product of temperature and
    the map's scale sets the slope.

    Parameters
    ----------
    data : xarray.DataArray
        Measured values [any units, ``attrs["units"]``] along ``dim`` (taps: integers >= 0)
        and at most one other dimension, the curves.
    scene : Scene
        Landscape (a ``landscape.Recipe`` to fit ``step`` or ``n_sites``), walkers, start,
        seed and realizations of the model; its protocol (a ``Tapping``) gives the values
        of ``temperature``, ``steps_per_tap`` and ``quench`` that are not free.
    free : dict
        ``{name: (low, high)}``: the parameters to fit and their bounds, among the
        temperatures of ``temperature_map`` and :data:`MODEL_PARAMETERS`; ``quench`` takes
        ``(False, True)``. ``rho_loose`` and ``rho_dense`` are free (unbounded) unless
        ``fixed``.
    sigma : float, xarray.DataArray or None
        Standard error of each measured value [units of data], > 0. Given, the covariance
        is absolute and ``chi_square`` is ``sum(((y - f) / s)^2)`` with ``s^2 = sigma^2``
        plus the model's sampling variance; left out, every value has weight 1 and the
        covariance is scaled by the residual variance.
    dim : str
        The taps dimension of ``data``.
    temperature_map : str
        One of :data:`TEMPERATURE_MAPS`.
    fixed : dict, optional
        Values held fixed: ``rho_loose`` and/or ``rho_dense``, or any scene parameter.
    p0 : dict, optional
        Starting values of continuous free parameters.
    engine : str
        "auto" (exact where it applies) or an engine name; chosen once, on the starting
        point, and used for every evaluation.
    candidates : int
        Values tried per integer parameter, >= 2.
    progress : bool or None
        A progress bar over the profiled candidates; None shows it when there are several.

    Returns
    -------
    xarray.Dataset
        The layout of the law fits: ``value``, ``stderr``, ``covariance`` (``parameter``,
        ``parameter_2``), ``fitted`` (the dims of ``data``), ``chi_square``,
        ``reduced_chi_square``, ``degrees_of_freedom``, ``r_squared``, ``converged``,
        ``reason``, plus ``aic``, ``bic``, ``best_fit`` and ``identifiable`` (over
        ``parameter``), ``model_stderr`` (sampling error of the fitted curve),
        ``model_temperature`` per curve, the determined ``combination_*`` where some parameter is
        undetermined, and ``profile_chi_square`` over ``candidate`` where integer
        parameters or the quench were profiled.

    Examples
    --------
    >>> import landscape, montecarlo
    >>> from montecarlo import fit
    >>> scene = montecarlo.Scene(landscape=landscape.sinai(200, seed=1), walkers=1000,
    ...     protocol=montecarlo.Tapping(temperature=0.7, taps=10_000), seed=1)
    >>> truth = montecarlo.run(scene.replace(samples=12), engine="exact")
    >>> rho = 0.58 + 0.06 * truth.density                        # a packing fraction
    >>> result = fit.model(rho, scene, free={"temperature": (0.1, 5.0)}, sigma=1e-4)
    >>> bool(result.converged), round(float(result.value.sel(parameter="temperature")), 3)
    (True, 0.7)
    """
    problem = _setup(data, scene, free, sigma, dim, temperature_map, fixed, p0, engine, candidates)
    combos = [dict(zip(problem.discrete, c)) for c in itertools.product(*problem.discrete.values())]
    if progress is None:
        progress = len(combos) > 1
    best, profile = None, []
    if p0:
        start = problem.start
    elif problem.temperature_map == "power" and "temperature_ref" in problem.continuous:
        start = _power_start(problem, combos[0])
    else:
        start = _grid_start(problem, combos[0])
    with progress_bar(len(combos), "model fit", bool(progress), unit="candidate") as bar:
        for combo in combos:
            trial = _fit_continuous(problem, combo, start)
            profile.append(trial["chi_square"])
            if best is None or trial["chi_square"] < best["chi_square"]:
                best = trial
                start = trial["u"]
            bar.update()
    return _result(data, problem, best, combos, np.array(profile), dim)


def _grid_start(problem: _Problem, combo: dict) -> np.ndarray:
    """The best of a coarse grid over the continuous parameters' bounds, and the scene's values.

    The model's curves are not monotone in the temperature (a hotter walker compacts faster
    but rests looser), so one local search from one point can end in the wrong valley.
    """
    n = len(problem.continuous)
    if n == 0 or n > _GRID_DIMENSIONS:
        return problem.start
    k = _GRID_POINTS_1D if n == 1 else _GRID_POINTS
    axes = [lo + (np.arange(k) + 0.5) / k * (hi - lo) for lo, hi in zip(problem.lower, problem.upper)]
    points = [problem.start] + [np.array(p) for p in itertools.product(*axes)]
    cost = [float((_evaluate(problem, _values(problem, u, combo))["residual"] ** 2).sum()) for u in points]
    return points[int(np.argmin(cost))]


def _power_start(problem: _Problem, combo: dict) -> np.ndarray:
    """A start for the power map near the right valley: one temperature for all curves
    (with the map's ends), then each curve's own temperature with those ends held, then
    the power law through them (least squares in ln T against ln amplitude)."""
    j = problem.continuous.index("temperature_ref")
    bounds = dict(lower=problem.lower[j:j + 1], upper=problem.upper[j:j + 1], start=problem.start[j:j + 1])
    shared = replace(problem, temperature_map="shared", continuous=["temperature"], **bounds)
    lo, hi = _fit_continuous(shared, combo, _grid_start(shared, combo))["ends"]
    temperatures = []
    for k in range(problem.y.shape[0]):
        one = replace(shared, y=problem.y[k:k + 1], curve_values=problem.curve_values[k:k + 1],
                      sigma=None if problem.sigma is None else problem.sigma[k:k + 1],
                      ends_fixed={"rho_loose": lo, "rho_dense": hi})
        temperatures.append(_fit_continuous(one, combo, _grid_start(one, combo))["values"]["temperature"])
    slope, intercept = np.polyfit(np.log(problem.curve_values / problem.curve_ref), np.log(temperatures), 1)
    start = problem.start.copy()
    start[j] = intercept
    if "temperature_exponent" in problem.continuous:
        start[problem.continuous.index("temperature_exponent")] = slope
    return np.clip(start, problem.lower, problem.upper)


def _setup(data, scene, free, sigma, dim, temperature_map, fixed, p0, engine, candidates) -> _Problem:
    """Validate everything before any run."""
    if not isinstance(data, xr.DataArray):
        raise TypeError(f"data must be an xarray.DataArray, got {type(data).__name__}")
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a montecarlo.Scene, got {type(scene).__name__}")
    if not isinstance(scene.protocol, Tapping):
        raise ValueError(f"scene.protocol must be a Tapping (the fit sets its temperature and taps), "
                         f"got {type(scene.protocol).__name__}")
    check_choice("temperature_map", temperature_map, TEMPERATURE_MAPS)
    candidates = check_integer("candidates", candidates, minimum=2)
    if dim not in data.dims or dim not in data.coords:
        raise ValueError(f"dim must be a dimension of data with a coordinate (the taps), got {dim!r} "
                         f"for dims {data.dims}")
    others = [d for d in data.dims if d != dim]
    if len(others) > 1:
        raise ValueError(f"data must have at most one dimension besides {dim!r} (the curves), got {others}")
    taps = np.asarray(data[dim].values, dtype=float)
    if not (np.all(np.isfinite(taps)) and np.all(taps >= 0) and np.all(taps == np.round(taps))):
        raise ValueError(f"data[{dim!r}] must hold taps, integers >= 0, got {taps[:5].tolist()}...")
    if np.unique(taps).size != taps.size:
        raise ValueError(f"data[{dim!r}] must not repeat a tap")
    curve_dim = others[0] if others else None
    y = data.transpose(*others, dim).values.astype(float).reshape(-1, taps.size)
    if not np.all(np.isfinite(y)):
        raise ValueError(f"data must be finite everywhere, got {int((~np.isfinite(y)).sum())} non-finite values")
    sigma_rows = None if sigma is None else _checked_sigma(sigma, data, dim)  # (curves, taps)
    curve_values = None
    if curve_dim is not None:
        curve_values = np.asarray(data[curve_dim].values, dtype=float) if curve_dim in data.coords else None
        if curve_values is None or not np.all(np.isfinite(curve_values)):
            if temperature_map != "shared":
                raise ValueError(f"data[{curve_dim!r}] must be a numeric coordinate (e.g. the tap amplitude) "
                                 f"for temperature_map={temperature_map!r}")
            curve_values = np.arange(y.shape[0], dtype=float)
    elif temperature_map != "shared":
        raise ValueError(f"temperature_map={temperature_map!r} needs several curves (a dimension of data "
                         f"besides {dim!r}); data has only {dim!r}")
    curve_ref = None
    if temperature_map == "power":
        if not np.all(curve_values > 0):
            raise ValueError(f"data[{curve_dim!r}] must be > 0 for temperature_map='power', got {curve_values}")
        curve_ref = float(np.exp(np.log(curve_values).mean()))
    temperature_names = {"shared": ["temperature"], "power": ["temperature_ref", "temperature_exponent"],
                         "each": [_each_name(v) for v in (curve_values if curve_values is not None else [])]}
    names = temperature_names[temperature_map] + list(MODEL_PARAMETERS)
    protocol = scene.protocol
    given = {"temperature": protocol.temperature, "steps_per_tap": protocol.steps_per_tap,
             "quench": protocol.quench, "temperature_exponent": 1.0}
    given["temperature_ref"] = protocol.temperature
    for name in temperature_names["each"]:
        given[name] = protocol.temperature
    if isinstance(scene.landscape, Recipe):
        for name in ("step", "n_sites"):
            if name in scene.landscape.params:
                given[name] = scene.landscape.params[name]
    free = _checked_names("free", free, names, "parameters among")
    fixed = _checked_names("fixed", fixed, names, "parameters among")
    p0 = _checked_names("p0", p0, names, "parameters among")
    both = sorted(set(free) & set(fixed))
    if both:
        raise ValueError(f"{both[0]!r} must be either free or fixed, not both")
    for name in ("step", "n_sites"):
        if (name in free or name in fixed) and name not in given:
            raise ValueError(f"free[{name!r}] needs scene.landscape to be a landscape.Recipe with a {name!r} "
                             f"parameter, got {type(scene.landscape).__name__}")
    ends_fixed = {}
    for name, value in fixed.items():
        if name == "quench":
            given[name] = bool(value)
        elif name in ("steps_per_tap", "n_sites"):
            given[name] = check_integer(f"fixed[{name!r}]", value, minimum=1)
        elif name in _ENDS:
            ends_fixed[name] = check_real(f"fixed[{name!r}]", value)
        else:
            given[name] = check_real(f"fixed[{name!r}]", value, positive=name != "temperature_exponent")
    if not free:
        raise ValueError("free must name at least one parameter to fit, got none")
    continuous, lower, upper, start, discrete = [], [], [], [], {}
    for name, pair in free.items():
        if name in _ENDS:
            raise ValueError(f"free[{name!r}]: the ends of the density map are always fitted (unbounded) "
                             f"unless given in fixed")
        if name == "quench":
            if sorted(bool(v) for v in pair) != [False, True] or len(pair) != 2:
                raise ValueError(f"free['quench'] must be (False, True), got {pair!r}")
            discrete[name] = [False, True]
            continue
        if not (isinstance(pair, (tuple, list)) and len(pair) == 2):
            raise ValueError(f"free[{name!r}] must be a (low, high) pair, got {pair!r}")
        if name in ("steps_per_tap", "n_sites"):
            lo = check_integer(f"free[{name!r}][0]", pair[0], minimum=1 if name == "steps_per_tap" else 2)
            hi = check_integer(f"free[{name!r}][1]", pair[1], minimum=lo + 1)
            discrete[name] = sorted({int(round(v)) for v in np.geomspace(lo, hi, candidates)})
            continue
        positive = name != "temperature_exponent"
        lo = check_real(f"free[{name!r}][0]", pair[0], positive=positive)
        hi = check_real(f"free[{name!r}][1]", pair[1], positive=positive)
        if not lo < hi:
            raise ValueError(f"free[{name!r}] must have low < high, got {pair!r}")
        continuous.append(name)
        nat = _Problem.natural
        lower.append(nat(name, lo))
        upper.append(nat(name, hi))
        guess = p0.get(name, given.get(name))
        if name in p0:
            guess = check_real(f"p0[{name!r}]", guess)
            if not lo <= guess <= hi:
                raise ValueError(f"p0[{name!r}] must lie within its bounds ({lo}, {hi}), got {guess}")
        if guess is None or not lo < guess < hi:
            guess = (lo + hi) / 2 if not positive else float(np.sqrt(lo * hi))
        start.append(nat(name, guess))
    for name in p0:
        if name not in continuous:
            raise ValueError(f"p0[{name!r}] is only for continuous free parameters {continuous}")
    problem = _Problem(y=y, sigma=sigma_rows, taps=taps.astype(np.int64), curve_dim=curve_dim,
                       curve_values=curve_values, curve_ref=curve_ref, scene=scene, engine=engine,
                       temperature_map=temperature_map, continuous=continuous, lower=np.array(lower),
                       upper=np.array(upper), start=np.array(start), discrete=discrete, given=given,
                       ends_fixed=ends_fixed)
    problem.engine = _chosen_engine(problem, engine)
    return problem


def _chosen_engine(problem: _Problem, engine: str) -> str:
    """The engine for every evaluation: what ``plan`` picks on the most expensive candidate."""
    values = _values(problem, problem.start, {k: v[-1] for k, v in problem.discrete.items()})
    return plan(problem.scene_at(values, problem.temperatures(values).min()), engine=engine).engine


def _values(problem: _Problem, u, combo: dict) -> dict:
    values = dict(problem.given)
    values.update(combo)
    for name, x in zip(problem.continuous, u):
        values[name] = problem.plain(name, x)
    return values


def _solve_ends(problem: _Problem, nu, weight):
    """The map's ends minimising the weighted squared residuals, the fixed ones as given."""
    y = problem.y
    fixed = problem.ends_fixed
    if len(fixed) == 2:
        return fixed["rho_loose"], fixed["rho_dense"]
    if "rho_loose" in fixed:  # y - lo = (hi - lo) * nu
        lo = fixed["rho_loose"]
        den = (weight * nu * nu).sum()
        return lo, lo + ((weight * nu * (y - lo)).sum() / den if den > 0 else 0.0)
    if "rho_dense" in fixed:  # y - hi = (lo - hi) * (1 - nu)
        hi = fixed["rho_dense"]
        g = 1.0 - nu
        den = (weight * g * g).sum()
        return hi + ((weight * g * (y - hi)).sum() / den if den > 0 else 0.0), hi
    a = np.stack([(1.0 - nu).ravel(), nu.ravel()], axis=1) * np.sqrt(weight).ravel()[:, None]
    solution = np.linalg.lstsq(a, (y * np.sqrt(weight)).ravel(), rcond=None)[0]
    return float(solution[0]), float(solution[1])


def _weights(problem: _Problem, var, scale):
    if problem.sigma is None:
        return np.ones_like(problem.y)
    return 1.0 / (problem.sigma**2 + scale**2 * var)


def _evaluate(problem: _Problem, values: dict):
    """Curves, ends, weights and residuals of one parameter point."""
    nu, var = problem.curves(values)
    weight = _weights(problem, var, 0.0)
    lo, hi = _solve_ends(problem, nu, weight)
    if problem.sampled and problem.sigma is not None:  # the model's noise in the weights, at its scale
        weight = _weights(problem, var, hi - lo)
        lo, hi = _solve_ends(problem, nu, weight)
    fitted = lo + (hi - lo) * nu
    return {"nu": nu, "var": var, "ends": (lo, hi), "weight": weight, "fitted": fitted,
            "residual": np.sqrt(weight) * (problem.y - fitted)}


def _fit_continuous(problem: _Problem, combo: dict, start) -> dict:
    """The least-squares fit of the continuous parameters at one profiled candidate."""
    if not problem.continuous:
        u, status, message = np.array([]), 1, "no continuous parameter"
    else:
        h = _SAMPLED_STEP if problem.sampled else _EXACT_STEP
        # scipy's trust region starts with a radius |x0|: it is searched in x = u - lower + 1,
        # never near 0 (at ln T = 1e-15 the radius would be 1e-15 and the search would stall).
        shift = 1.0 - problem.lower
        upper = problem.upper + shift

        def residual(x):
            return _evaluate(problem, _values(problem, x - shift, combo))["residual"].ravel()

        def jacobian(x):  # forward differences of our own step (scipy's is relative to x)
            base = residual(x)
            columns = []
            for j in range(x.size):
                moved = x.copy()
                moved[j] += h if moved[j] + h <= upper[j] else -h
                columns.append((residual(moved) - base) / (moved[j] - x[j]))
            return np.stack(columns, axis=1)

        x0 = np.clip(start, problem.lower, problem.upper) + shift
        out = least_squares(residual, x0, jac=jacobian, bounds=(np.ones_like(x0), upper), method="trf",
                            x_scale="jac", max_nfev=_MAX_ITERATIONS)
        u, status, message = out.x - shift, out.status, out.message
        logger.debug("model fit at %s: %d evaluations, %s", combo, out.nfev, out.message)
    values = _values(problem, u, combo)
    point = _evaluate(problem, values)
    point.update(u=u, combo=combo, values=values, status=status, message=message,
                 chi_square=float((point["residual"] ** 2).sum()))
    return point


def _analysis_columns(problem: _Problem, best: dict):
    """Names, scales (to natural units) and the weighted Jacobian of the fit's free coordinates.

    Coordinates: the continuous parameters (natural), ln steps_per_tap if profiled, and the
    free ends (``rho_loose`` raw and ``ln(rho_dense - rho_loose)`` when both are free).
    """
    lo, hi = best["ends"]
    sqrt_w = np.sqrt(best["weight"])
    data_range = float(np.ptp(problem.y)) or 1.0

    def scene_curve(values):
        return lo + (hi - lo) * problem.curves(values)[0]

    names, scales, columns = [], [], []
    h = _SAMPLED_STEP if problem.sampled else _EXACT_STEP
    for j, name in enumerate(problem.continuous):
        up, down = best["u"].copy(), best["u"].copy()
        up[j] += h
        down[j] -= h
        diff = scene_curve(_values(problem, up, best["combo"])) - scene_curve(_values(problem, down, best["combo"]))
        names.append(name)
        # the exponent's natural unit: what changes ln T by 1 across the amplitudes
        scales.append(1.0 / np.abs(np.log(problem.curve_values / problem.curve_ref)).max()
                      if name == "temperature_exponent" else 1.0)
        columns.append(diff / (2 * h))
    if "steps_per_tap" in problem.discrete:
        s = int(best["values"]["steps_per_tap"])
        s_lo = max(1, min(s - 1, int(round(s * np.exp(-_INTEGER_STEP)))))
        s_hi = max(s + 1, int(round(s * np.exp(_INTEGER_STEP))))
        curves = [scene_curve({**best["values"], "steps_per_tap": v}) for v in (s_lo, s_hi)]
        names.append("steps_per_tap")
        scales.append(1.0)
        columns.append((curves[1] - curves[0]) / np.log(s_hi / s_lo))
    nu = best["nu"]
    free_ends = [e for e in _ENDS if e not in problem.ends_fixed]
    if free_ends == list(_ENDS) and hi <= lo:  # a map that falls with nu: no logarithm of its scale
        names += ["rho_loose", "rho_dense"]
        scales += [data_range, data_range]
        columns += [1.0 - nu, nu]
    elif free_ends == list(_ENDS):
        names += ["rho_loose", "ln_scale"]
        scales += [data_range, 1.0]
        columns += [np.ones_like(nu), (hi - lo) * nu]
    elif free_ends == ["rho_loose"]:
        names.append("rho_loose")
        scales.append(data_range)
        columns.append(1.0 - nu)
    elif free_ends == ["rho_dense"]:
        names.append("rho_dense")
        scales.append(data_range)
        columns.append(nu)
    jacobian = np.stack([(c * sqrt_w).ravel() for c in columns], axis=1)
    return names, np.array(scales), jacobian


def _identifiability(jacobian, scales, variance_scale):
    """Covariance of the analysis coordinates and which are undetermined (see ``model``).

    Returns the covariance (pseudo-inverse over the determined directions), the marginal
    standard errors in natural units (inf along null directions), and the determined
    directions (columns, natural units) with their standard errors.
    """
    jz = jacobian * scales[None, :]
    _, s, vt = np.linalg.svd(jz, full_matrices=False)
    v = vt.T
    null = s <= 1e-9 * s.max() if s.size and s.max() > 0 else np.ones_like(s, dtype=bool)
    with np.errstate(divide="ignore"):
        direction_se = np.where(null, np.inf, np.sqrt(variance_scale) / np.where(null, 1.0, s))
    contribution = np.where(np.abs(v) < 1e-8, 0.0, v**2 * direction_se[None, :] ** 2)
    marginal = np.sqrt(contribution.sum(axis=1))
    finite = ~null
    cov_z = (v[:, finite] * direction_se[finite] ** 2) @ v[:, finite].T
    cov = cov_z * np.outer(scales, scales)
    determined = direction_se <= UNDETERMINED_STDERR
    return cov, marginal, v[:, determined]


def _rref(rows: np.ndarray, tol: float = 1e-8) -> np.ndarray:
    """Reduced row echelon form of ``rows`` (each row a combination), zero rows dropped."""
    a = rows.astype(float).copy()
    pivot_row = 0
    for col in range(a.shape[1]):
        if pivot_row >= a.shape[0]:
            break
        k = pivot_row + int(np.argmax(np.abs(a[pivot_row:, col])))
        if abs(a[k, col]) < tol:
            continue
        a[[pivot_row, k]] = a[[k, pivot_row]]
        a[pivot_row] /= a[pivot_row, col]
        for r in range(a.shape[0]):
            if r != pivot_row:
                a[r] -= a[r, col] * a[pivot_row]
        pivot_row += 1
    return a[:pivot_row]


_ANALYSIS_LABEL = {"rho_loose": "rho_loose", "rho_dense": "rho_dense", "ln_scale": "(rho_dense - rho_loose)",
                   "temperature_exponent": "temperature_exponent"}


def _combinations(names, undetermined, marginal, directions, scales, cov, point):
    """The combinations of undetermined coordinates that the data determine: rows of the
    reduced echelon form of the determined directions, with the coordinates ordered from
    the best to the least determined, so that each row reads "this parameter times a
    power of the least determined ones" (e.g. ``temperature * steps_per_tap^0.3``)."""
    order = [int(i) for i in np.argsort(np.where(undetermined, marginal, -1.0), kind="stable")]
    if directions.shape[1] == 0:
        return []
    rows = _rref(directions.T[:, order])
    out = []
    for row in rows:
        coefficient = np.zeros(len(names))
        coefficient[order] = row
        coefficient = np.where(np.abs(coefficient) < 1e-6, 0.0, coefficient) / scales  # per analysis unit
        if not np.any(undetermined & (coefficient != 0)):
            continue
        pivot = np.flatnonzero(coefficient)[0]
        coefficient /= coefficient[pivot]
        used = np.flatnonzero(coefficient)
        logs = all(names[i] not in ("rho_loose", "rho_dense", "temperature_exponent") for i in used)
        value = float(coefficient @ point)
        stderr = float(np.sqrt(max(coefficient @ cov @ coefficient, 0.0)))
        if stderr > UNDETERMINED_STDERR * scales[pivot]:  # a combination the data do not fix either
            continue
        if logs:  # a product of powers
            terms = [f"{_ANALYSIS_LABEL.get(names[i], names[i])}^{coefficient[i]:.3g}" for i in used]
            out.append((" * ".join(terms), float(np.exp(value)), float(np.exp(value) * stderr)))
        else:  # a linear form in the analysis coordinates
            terms = []
            for i in used:
                label = _ANALYSIS_LABEL.get(names[i], names[i])
                if names[i] not in ("rho_loose", "rho_dense", "temperature_exponent"):
                    label = f"ln({label})" if names[i] == "ln_scale" else f"ln {label}"
                c = coefficient[i]
                sign = "-" if c < 0 else "+"
                terms.append(f"{sign} {label}" if np.isclose(abs(c), 1.0) else f"{sign} {abs(c):.3g} {label}")
            out.append((" ".join(terms).removeprefix("+ "), value, stderr))
    return out


def _result(data, problem: _Problem, best: dict, combos, profile, dim) -> xr.Dataset:
    names, scales, jacobian = _analysis_columns(problem, best)
    n_points = problem.y.size
    free_count = len(problem.continuous) + len(problem.discrete) + (2 - len(problem.ends_fixed))
    dof = n_points - free_count
    weighted = problem.sigma is not None
    chi_square = best["chi_square"]
    variance_scale = 1.0 if weighted else (chi_square / dof if dof > 0 else np.nan)
    cov_a, marginal, directions = _identifiability(jacobian, scales, variance_scale)
    undetermined = ~(marginal <= UNDETERMINED_STDERR)
    lo, hi = best["ends"]
    point = np.array([_analysis_value(n, best, problem) for n in names])

    # reported parameters: the free scene parameters, then both ends
    reported = list(problem.continuous) + list(problem.discrete) + list(_ENDS)
    value = np.array([float(best["values"][n]) for n in reported[:-2]] + [lo, hi])
    transform = np.zeros((len(reported), len(names)))  # d parameter / d analysis coordinate
    for i, name in enumerate(reported):
        if name in names:
            j = names.index(name)
            transform[i, j] = value[i] if name in _LOG_SCALED or name.startswith("temperature") and \
                name != "temperature_exponent" else 1.0
    if "ln_scale" in names:
        transform[reported.index("rho_dense"), names.index("rho_loose")] = 1.0
        transform[reported.index("rho_dense"), names.index("ln_scale")] = hi - lo
    covariance = transform @ cov_a @ transform.T
    bad = (transform[:, undetermined] != 0).any(axis=1)  # a parameter that moves along an undetermined coordinate
    for name in ("n_sites", "quench"):  # profiled, not in the local analysis
        if name in problem.discrete:
            covariance[reported.index(name), :] = np.nan
            covariance[:, reported.index(name)] = np.nan
    covariance[bad, :] = np.nan
    covariance[:, bad] = np.nan
    reported_value = np.where(bad, np.nan, value)
    is_fixed = np.array([n in problem.ends_fixed for n in reported])
    identifiable = ~bad

    reasons = []
    if best["status"] <= 0:
        reasons.append(f"optimizer failed: {best['message']}")
    for j, name in enumerate(problem.continuous):
        for side, bound in (("lower", problem.lower[j]), ("upper", problem.upper[j])):
            if abs(best["u"][j] - bound) <= BOUND_RTOL * max(abs(bound), 1.0):
                reasons.append(f"{name} at its {side} bound {problem.plain(name, bound):g}")
    for name, values in problem.discrete.items():
        if name != "quench" and len(values) > 1 and best["combo"][name] in (values[0], values[-1]):
            side = "lower" if best["combo"][name] == values[0] else "upper"
            reasons.append(f"{name} at its {side} bound {best['combo'][name]}")
    combinations = []
    if bad.any():
        combinations = _combinations(names, undetermined, marginal, directions, scales, cov_a, point)
        determined = "; ".join(f"{f} = {v:.4g} +- {e:.2g}" for f, v, e in combinations) or "nothing"
        reasons.append(f"{', '.join(n for n, b in zip(reported, bad) if b)} undetermined (they trade off); "
                       f"the data determine {determined}")
    reason = "; ".join(reasons)
    if reason:
        logger.warning("model fit not converged: %s", reason)
    aic, bic = information_criteria(chi_square, n_points, free_count, weighted)
    total = ((problem.y - problem.y.mean()) ** 2).sum()
    r_squared = 1.0 - ((problem.y - best["fitted"]) ** 2).sum() / total if total > 0 else np.nan

    others = [d for d in data.dims if d != dim]
    curve_shape = tuple(data.sizes[d] for d in others)
    data_units = data.attrs.get("units", "unknown")
    units = [_units(n, data_units) for n in reported]
    labels = {"units": "1", "long_name": "fit parameter"}
    coords = {d: data[d] for d in data.dims if d in data.coords}
    coords.update({
        "parameter": ("parameter", reported, labels), "parameter_2": ("parameter_2", reported, labels),
        "parameter_units": ("parameter", units, {"units": "1", "long_name": "units of each parameter"}),
        "parameter_fixed": ("parameter", is_fixed, {"units": "1", "long_name": "parameter held fixed"}),
    })
    chi_units = "1" if weighted else f"({data_units})^2"
    per = {"units": "1"}
    fitted_dims = tuple(others) + (dim,)
    variables = {
        "value": ("parameter", reported_value, {"units": "see parameter_units",
                                                "long_name": "fitted parameter value (NaN: undetermined)"}),
        "stderr": ("parameter", np.sqrt(np.abs(np.diag(covariance))) * np.where(is_fixed, 0.0, 1.0),
                   {"units": "see parameter_units", "long_name": "standard error of the parameter"}),
        "covariance": (("parameter", "parameter_2"), covariance,
                       {"units": "product of the two parameters' units", "long_name": "covariance of the parameters"}),
        "best_fit": ("parameter", value, {"units": "see parameter_units",
                                          "long_name": "parameters of the fitted curves"}),
        "identifiable": ("parameter", identifiable, {**per, "long_name": "determined by the data"}),
        "fitted": (fitted_dims, best["fitted"].reshape(curve_shape + (problem.taps.size,)),
                   {"units": data_units, "long_name": "fitted model"}),
        "model_stderr": (fitted_dims, ((hi - lo) * np.sqrt(best["var"])).reshape(curve_shape + (problem.taps.size,)),
                         {"units": data_units, "long_name": "sampling error of the fitted model"}),
        "chi_square": ((), chi_square, {"units": chi_units, "long_name": "chi-square: weighted sum of squared residuals"}),
        "reduced_chi_square": ((), chi_square / dof if dof > 0 else np.nan,
                               {"units": chi_units, "long_name": "chi-square per degree of freedom"}),
        "degrees_of_freedom": ((), dof, {**per, "long_name": "points minus free parameters"}),
        "r_squared": ((), r_squared, {**per, "long_name": "coefficient of determination R^2 (unweighted)"}),
        "converged": ((), not reason, {**per, "long_name": "fit converged, every parameter determined"}),
        "reason": ((), reason, {**per, "long_name": "why the fit did not converge (empty if it did)"}),
        "aic": ((), aic, {**per, "long_name": "Akaike information criterion", "formula": AIC_FORMULA[weighted]}),
        "bic": ((), bic, {**per, "long_name": "Bayesian information criterion", "formula": BIC_FORMULA[weighted]}),
    }
    temperatures = problem.temperatures(best["values"])
    if others:
        variables["model_temperature"] = (others[0], temperatures, {"units": "epsilon", "long_name": "model temperature"})
    else:
        variables["model_temperature"] = ((), float(temperatures[0]), {"units": "epsilon", "long_name": "model temperature"})
    if combinations:
        coords["combination"] = ("combination", [f for f, _, _ in combinations],
                                 {"units": "1", "long_name": "combination of parameters the data determine"})
        variables["combination_value"] = ("combination", [v for _, v, _ in combinations],
                                          {"units": "see combination", "long_name": "value of the combination"})
        variables["combination_stderr"] = ("combination", [e for _, _, e in combinations],
                                           {"units": "see combination", "long_name": "standard error of the combination"})
    if len(combos) > 1:
        variables["profile_chi_square"] = ("candidate", profile, {"units": chi_units,
                                           "long_name": "chi-square at each profiled candidate"})
        for name in problem.discrete:
            coords[f"candidate_{name}"] = ("candidate", [c[name] for c in combos],
                                           {"units": "1", "long_name": f"candidate {name}"})
    attrs = provenance(
        "fit of the landscape model", "montecarlo.fit.model", engine=problem.engine,
        temperature_map=problem.temperature_map, density_map="rho = rho_loose + (rho_dense - rho_loose) * nu",
        absolute_sigma=int(weighted), scene=problem.scene.to_json(), undetermined_stderr=UNDETERMINED_STDERR,
        optimizer="scipy.optimize.least_squares (trf), map ends solved exactly",
    )
    if problem.curve_ref is not None:
        attrs["curve_ref"] = problem.curve_ref
    return xr.Dataset(variables, coords=coords, attrs=attrs)


def _analysis_value(name, best, problem):
    lo, hi = best["ends"]
    if name == "rho_loose":
        return lo
    if name == "rho_dense":
        return hi
    if name == "ln_scale":
        return float(np.log(hi - lo)) if hi > lo else np.nan
    if name == "steps_per_tap":
        return float(np.log(best["values"]["steps_per_tap"]))
    return problem.natural(name, best["values"][name])


def _units(name, data_units):
    if name in _ENDS:
        return data_units
    if name.startswith("temperature") and name != "temperature_exponent" or name == "step":
        return "epsilon"
    return "1"
