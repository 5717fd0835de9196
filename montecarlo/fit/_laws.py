"""The law fits: one engine, :func:`fit_law`, and the laws of the literature (see :mod:`montecarlo.fit`)."""


from __future__ import annotations

import itertools
import logging
import numbers
import warnings
from dataclasses import dataclass
from typing import Callable

import numpy as np
import xarray as xr
from scipy.optimize import OptimizeWarning, curve_fit

from _mesocompaction.checks import check_real
from _mesocompaction.provenance import provenance

__all__ = ["Law", "LAWS", "BOUND_RTOL", "HUGE_RELATIVE_STDERR", "AIC_FORMULA", "BIC_FORMULA", "fit_law",
           "information_criteria", "knight", "kww", "loglinear"]

logger = logging.getLogger("montecarlo.fit")

#: A free parameter is at a bound when ``|value - bound| <= BOUND_RTOL * max(|bound|, |start|)``
#: (``start`` its starting value): relative to the bound, or to the starting value where
#: that is larger, since a bound at 0 has no scale of its own. The optimiser keeps its
#: iterates strictly inside the bounds, so a pinned parameter ends within about 1e-8 (relative).
BOUND_RTOL = 1e-6

#: A free parameter whose standard error exceeds this many times its magnitude, or the
#: width of its bounds, is not determined by the data. Large enough that a well-measured parameter whose true value
#: is 0 is flagged only when its estimate falls within 1e-3 standard errors of 0 (about
#: one fit in a thousand).
HUGE_RELATIVE_STDERR = 1e3


#: The information criteria as written in result attrs, unweighted (False) and weighted (True).
AIC_FORMULA = {False: "n ln(RSS/n) + 2k", True: "chi2 + 2k"}
BIC_FORMULA = {False: "n ln(RSS/n) + k ln n", True: "chi2 + k ln n"}


@dataclass(frozen=True, kw_only=True)
class Law:
    """A law ``function(t, *parameters)`` of one coordinate ``t`` and how to start fitting it.

    ``t`` is the fitted coordinate: taps, cycles, a volume fraction. ``parameter_units``
    says, per parameter, ``"data"`` (the units of the data), ``"dim"`` (the units of
    the fitted coordinate) or ``"1"``. ``start(t, y, w)`` returns starting values for
    all parameters from the data (``w`` the weights ``1/sigma^2``); those of fixed
    parameters are ignored. ``bounds`` holds the default ``(lower, upper)`` per
    parameter. ``t_positive`` says whether the law needs ``t > 0`` (else ``t >= 0``).
    """

    name: str
    formula: str
    parameters: tuple[str, ...]
    long_names: tuple[str, ...]
    parameter_units: tuple[str, ...]
    function: Callable[..., np.ndarray]
    start: Callable[[np.ndarray, np.ndarray, np.ndarray], list[float]]
    bounds: tuple[tuple[float, float], ...]
    t_positive: bool = False


def _linear_on_grid(shapes: np.ndarray, y: np.ndarray, w: np.ndarray):
    """Weighted least squares of ``y ≈ c0 + c1 * shape`` for each row of ``shapes``.

    Returns the index of the best row and its ``(c0, c1)``: the linear
    parameters are solved exactly, so only the shape parameters need a grid.
    """
    total = w.sum()
    mean_y = (w * y).sum() / total
    mean_h = (shapes * w).sum(axis=1) / total
    dh = shapes - mean_h[:, None]
    s_hh = (w * dh**2).sum(axis=1)
    s_hy = (w * dh * (y - mean_y)).sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        explained = np.where(s_hh > 0, s_hy**2 / s_hh, -np.inf)
    best = int(np.argmax(explained))
    c1 = s_hy[best] / s_hh[best] if s_hh[best] > 0 else 0.0
    return best, mean_y - c1 * mean_h[best], c1


def _time_grid(t: np.ndarray, num: int = 21) -> np.ndarray:
    """Log-spaced time scales spanning the positive times of the data, a decade beyond each end."""
    positive = t[t > 0]
    return np.geomspace(positive.min() / 10.0, positive.max() * 10.0, num)


def _knight_function(t, rho_f, delta_rho_inf, b, tau):
    return rho_f - delta_rho_inf / (1.0 + b * np.log1p(t / tau))


def _knight_start(t, y, w):
    grid = list(itertools.product(_time_grid(t), np.geomspace(1e-2, 1e2, 21)))
    shapes = np.array([1.0 / (1.0 + b * np.log1p(t / tau)) for tau, b in grid])
    best, c0, c1 = _linear_on_grid(shapes, y, w)
    tau, b = grid[best]
    return [c0, -c1, b, tau]


def _kww_function(n, rho_inf, rho_0, tau, beta):
    return rho_inf - (rho_inf - rho_0) * np.exp(-((n / tau) ** beta))


def _kww_start(t, y, w):
    grid = list(itertools.product(_time_grid(t), np.geomspace(0.1, 3.0, 15)))
    shapes = np.array([np.exp(-((t / tau) ** beta)) for tau, beta in grid])
    best, c0, c1 = _linear_on_grid(shapes, y, w)
    tau, beta = grid[best]
    return [c0, c0 + c1, tau, beta]


def _loglinear_function(t, a, b):
    return a + b * np.log(t)


def _loglinear_start(t, y, w):
    _, c0, c1 = _linear_on_grid(np.log(t)[None, :], y, w)
    return [c0, c1]


_OPEN = (-np.inf, np.inf)
_POSITIVE = (0.0, np.inf)

#: The laws by name.
LAWS = {
    "knight": Law(
        name="knight",
        formula="rho(t) = rho_f - delta_rho_inf / [1 + B ln(1 + t/tau)]",
        parameters=("rho_f", "delta_rho_inf", "B", "tau"),
        long_names=(
            "final (t -> infinity) density", "total density change (rho_f - rho(0))",
            "logarithmic rate B", "time scale tau",
        ),
        parameter_units=("data", "data", "1", "dim"),
        function=_knight_function,
        start=_knight_start,
        bounds=(_OPEN, _OPEN, _POSITIVE, _POSITIVE),
    ),
    "kww": Law(
        name="kww",
        formula="rho(n) = rho_inf - (rho_inf - rho_0) exp[-(n/tau)^beta]",
        parameters=("rho_inf", "rho_0", "tau", "beta"),
        long_names=("asymptotic density", "initial density", "relaxation time tau", "stretching exponent beta"),
        parameter_units=("data", "data", "dim", "1"),
        function=_kww_function,
        start=_kww_start,
        bounds=(_OPEN, _OPEN, _POSITIVE, _POSITIVE),
    ),
    "loglinear": Law(
        name="loglinear",
        formula="rho(t) = a + b ln(t / t0), t0 = 1 in the units of t",
        parameters=("a", "b"),
        long_names=("density at t = t0 = 1", "density gained per e-fold of t"),
        parameter_units=("data", "data"),
        function=_loglinear_function,
        start=_loglinear_start,
        bounds=(_OPEN, _OPEN),
        t_positive=True,
    ),
}


def knight(data: xr.DataArray, dim: str = "tap", sigma=None, p0=None, bounds=None, fixed=None) -> xr.Dataset:
    """Fit Knight's law ``rho(t) = rho_f - delta_rho_inf / [1 + B ln(1 + t/tau)]`` along ``dim``.

    Parameters ``rho_f`` and ``delta_rho_inf`` [units of data], ``B`` [1] and
    ``tau`` [units of ``dim``]; ``rho(0) = rho_f - delta_rho_inf``. Needs
    ``t >= 0``. See :func:`fit_law` for the arguments and the result.

    >>> import numpy as np, xarray as xr
    >>> taps = np.unique(np.geomspace(1, 1e5, 30).round())
    >>> rho = 0.635 - 0.05 / (1 + 0.8 * np.log1p(taps / 5.0))
    >>> data = xr.DataArray(rho, dims="tap", coords={"tap": taps})
    >>> np.round(knight(data).value.values, 4).tolist()
    [0.635, 0.05, 0.8, 5.0]
    """
    return fit_law(data, LAWS["knight"], dim=dim, sigma=sigma, p0=p0, bounds=bounds, fixed=fixed)


def kww(data: xr.DataArray, dim: str = "tap", sigma=None, p0=None, bounds=None, fixed=None) -> xr.Dataset:
    """Fit the stretched exponential ``rho(n) = rho_inf - (rho_inf - rho_0) exp[-(n/tau)^beta]`` along ``dim``.

    Parameters ``rho_inf`` and ``rho_0`` [units of data], ``tau`` [units of
    ``dim``] and ``beta`` [1]. Needs ``n >= 0``. See :func:`fit_law`.

    >>> import numpy as np, xarray as xr
    >>> taps = np.unique(np.geomspace(1, 1e5, 30).round())
    >>> rho = 0.63 - (0.63 - 0.59) * np.exp(-(taps / 300.0) ** 0.6)
    >>> data = xr.DataArray(rho, dims="tap", coords={"tap": taps})
    >>> np.round(kww(data).value.values, 4).tolist()
    [0.63, 0.59, 300.0, 0.6]
    """
    return fit_law(data, LAWS["kww"], dim=dim, sigma=sigma, p0=p0, bounds=bounds, fixed=fixed)


def loglinear(data: xr.DataArray, dim: str = "tap", sigma=None, p0=None, bounds=None, fixed=None) -> xr.Dataset:
    """Fit ``rho(t) = a + b ln(t)`` (``t0 = 1`` in the units of ``dim``) along ``dim``.

    Parameters ``a`` and ``b`` [units of data]. Needs ``t > 0``. See :func:`fit_law`.
    """
    return fit_law(data, LAWS["loglinear"], dim=dim, sigma=sigma, p0=p0, bounds=bounds, fixed=fixed)


def fit_law(data: xr.DataArray, law: Law, *, dim: str = "tap", sigma=None, p0=None, bounds=None,
            fixed=None) -> xr.Dataset:
    """Fit ``law`` to ``data`` along ``dim``, separately at every point of the other dims.

    Parameters
    ----------
    data : xarray.DataArray
        Finite values with a numeric coordinate along ``dim`` [any units, taken
        from ``data.attrs["units"]``].
    law : Law
        One of :data:`LAWS` or a law of your own.
    dim : str
        The dimension to fit along, any name (``"tap"``, ``"cycle"``, ``"phi"``);
        at least one more distinct coordinate value than the law has free parameters.
    sigma : float, xarray.DataArray or None
        Standard deviation of each data value [units of data], > 0; a DataArray
        is broadcast against ``data``. Given, the covariance is absolute
        (``absolute_sigma=True``) and ``chi_square`` is ``sum(((y - f) / sigma)^2)``;
        left out, every value has weight 1, the covariance is scaled by the
        residual variance and ``chi_square`` is the residual sum of squares.
    p0 : dict, optional
        Starting values by parameter name; the others start from the data
        (a grid over the shape parameters, the linear ones solved exactly).
    bounds : dict, optional
        ``(lower, upper)`` by parameter name, replacing the law's defaults.
    fixed : dict, optional
        Values by parameter name [the parameter's units] held fixed, within the
        parameter's bounds: they keep their value, with stderr and covariance 0,
        and do not count against the degrees of freedom. At least one parameter
        must stay free.

    Returns
    -------
    xarray.Dataset
        ``value``, ``stderr`` (other dims, ``parameter``), ``covariance`` (other
        dims, ``parameter``, ``parameter_2``), ``fitted`` (the dims of ``data``),
        ``chi_square``, ``reduced_chi_square``, ``r_squared``, ``converged``,
        ``reason`` (other dims) and ``degrees_of_freedom`` (points along ``dim``
        minus free parameters); the units of each parameter are in the
        ``parameter_units`` coordinate and ``parameter_fixed`` marks the fixed
        ones. ``converged`` is False, with ``reason`` saying why, where the
        optimiser failed (all numbers NaN), left parameters undetermined (a
        singular covariance: values, curve and chi-square kept, errors NaN), or
        where a free parameter sits at a bound (``|value - bound| <= BOUND_RTOL *
        max(|bound|, |start|)``) or has a standard error above
        ``HUGE_RELATIVE_STDERR * |value|`` or wider than its bounds (the fit is
        kept, finite); ``reason`` is
        ``""`` where converged. ``r_squared`` is NaN where the data along ``dim`` are
        constant (R^2 is then undefined); ``chi_square`` is finite wherever a fit
        was kept.
    """
    t, y, sigma_rows, start, lower, upper, held = _checked_inputs(data, law, dim, sigma, p0, bounds, fixed)
    weighted = sigma_rows is not None
    w = 1.0 / sigma_rows**2 if weighted else np.ones_like(y)
    n_points, n_times = y.shape
    n_par = len(law.parameters)
    free = np.isnan(held)
    names = np.array(law.parameters)[free]
    lower, upper = lower[free], upper[free]

    def model(times, *free_values):
        full = held.copy()
        full[free] = free_values
        return law.function(times, *full)

    value = np.full((n_points, n_par), np.nan)
    covariance = np.full((n_points, n_par, n_par), np.nan)
    fitted = np.full((n_points, n_times), np.nan)
    converged = np.zeros(n_points, dtype=bool)
    reason = np.full(n_points, "", dtype=object)
    needs_start = any(start[k] is None for k in np.flatnonzero(free))
    for i in range(n_points):
        from_data = law.start(t, y[i], w[i]) if needs_start else start
        guess = np.array([from_data[k] if given is None else given for k, given in enumerate(start)])[free]
        guess = np.clip(guess, lower, upper)  # a data-derived start outside user bounds moves onto them
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error", OptimizeWarning)
                popt, pcov = curve_fit(
                    model, t, y[i], p0=guess, sigma=sigma_rows[i] if weighted else None,
                    absolute_sigma=weighted, bounds=(lower, upper), method="trf", x_scale="jac",
                )
        except (RuntimeError, ValueError, OptimizeWarning, np.linalg.LinAlgError) as exc:
            reason[i] = f"optimizer failed: {exc}"
            logger.warning("%s fit failed at point %d: %s", law.name, i, exc)
            continue
        curve = model(t, *popt)
        if not (np.all(np.isfinite(popt)) and np.all(np.isfinite(curve))):
            reason[i] = "optimizer returned non-finite parameters or curve"
            logger.warning("%s fit at point %d returned non-finite values", law.name, i)
            continue
        value[i] = held
        value[i, free] = popt
        fitted[i] = curve
        if not _identifiable(pcov):  # the best curve stands; its parameters' errors do not
            reason[i] = "parameters undetermined (singular covariance: the data fix only combinations of them)"
            logger.warning("%s fit at point %d left parameters undetermined (singular covariance)", law.name, i)
            continue
        covariance[i] = 0.0  # fixed parameters have no variance
        covariance[i][np.ix_(free, free)] = pcov
        reason[i] = _doubts(names, popt, np.sqrt(np.diag(pcov)), guess, lower, upper)
        converged[i] = not reason[i]
        if reason[i]:
            logger.warning("%s fit at point %d not converged: %s", law.name, i, reason[i])
    dof = n_times - int(free.sum())
    residual = y - fitted
    chi_square = (w * residual**2).sum(axis=1)
    total = ((y - y.mean(axis=1, keepdims=True)) ** 2).sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        r_squared = 1.0 - (residual**2).sum(axis=1) / total
    if not converged.all():
        logger.warning("%s: %d of %d fits failed (converged = False)", law.name, (~converged).sum(), n_points)
    aic, bic = information_criteria(chi_square, n_times, int(free.sum()), weighted)
    return _result(data, law, dim, weighted, value, covariance, fitted, chi_square, dof, r_squared,
                   converged, reason, ~free, aic, bic)


def information_criteria(chi_square, n_points: int, n_free: int, weighted: bool):
    """Akaike's and the Bayesian information criterion of least-squares fits, ``(aic, bic)``.

    With known standard errors (``weighted``) ``chi_square`` is -2 ln L up to a constant:
    ``AIC = chi2 + 2k`` and ``BIC = chi2 + k ln n``. Unweighted, the residual variance is
    estimated (Gaussian likelihood at its maximum): ``AIC = n ln(RSS/n) + 2k`` and
    ``BIC = n ln(RSS/n) + k ln n``, RSS the ``chi_square``. Only differences between fits
    of the same data mean anything; lower is better.

    >>> information_criteria(10.0, n_points=20, n_free=2, weighted=True)
    (14.0, 15.99...)
    """
    chi_square = np.asarray(chi_square, dtype=float)
    with np.errstate(divide="ignore"):
        fit_term = chi_square if weighted else n_points * np.log(chi_square / n_points)
    aic = fit_term + 2.0 * n_free
    bic = fit_term + n_free * np.log(n_points)
    if aic.ndim == 0:
        return float(aic), float(bic)
    return aic, bic


def _doubts(names, value, stderr, start, lower, upper) -> str:
    """Why a finished fit is not to be trusted ("" if it is): free parameters at a bound or undetermined."""
    doubts = []
    for name, x, se, x0, lo, hi in zip(names, value, stderr, start, lower, upper):
        for side, bound in (("lower", lo), ("upper", hi)):
            if np.isfinite(bound) and abs(x - bound) <= BOUND_RTOL * max(abs(bound), abs(x0)):
                doubts.append(f"{name} at its {side} bound {bound}")
        if se > HUGE_RELATIVE_STDERR * abs(x):
            doubts.append(f"{name} undetermined (stderr {se:.3g} > {HUGE_RELATIVE_STDERR:g} |value|, value {x:.3g})")
        elif np.isfinite(hi - lo) and se > hi - lo:  # the data allow anything the bounds allow
            doubts.append(f"{name} undetermined (stderr {se:.3g} wider than its bounds {lo:g}..{hi:g}, "
                          f"value {x:.3g})")
    return "; ".join(doubts)


def _identifiable(covariance: np.ndarray) -> bool:
    """True when the covariance is finite and positive definite.

    ``curve_fit`` inverts a rank-deficient Jacobian by pseudo-inverse, giving
    zero variance to undetermined parameters; a correlation matrix with an
    eigenvalue below 1e-10 (correlations within 1e-10 of ±1) marks that case.
    """
    if not np.all(np.isfinite(covariance)):
        return False
    scale = np.sqrt(np.diag(covariance))
    if not np.all(scale > 0):
        return False
    return bool(np.linalg.eigvalsh(covariance / np.outer(scale, scale)).min() > 1e-10)


def _checked_inputs(data, law, dim, sigma, p0, bounds, fixed):
    """Validate everything before any fit: times, data and sigma as (points, times), start, bounds.

    The last return value holds the fixed parameters' values, NaN for the free ones.
    """
    if not isinstance(data, xr.DataArray):
        raise TypeError(f"data must be an xarray.DataArray, got {type(data).__name__}")
    if not isinstance(law, Law):
        raise TypeError(f"law must be a montecarlo.fit.Law, got {type(law).__name__}")
    if dim not in data.dims:
        raise ValueError(f"dim must be one of the data's dimensions {data.dims}, got {dim!r}")
    if dim not in data.coords:
        raise ValueError(f"data must have a coordinate along dim {dim!r} (the times to fit against)")
    if not np.issubdtype(data.dtype, np.number) or np.issubdtype(data.dtype, np.complexfloating):
        raise TypeError(f"data must hold real numbers, got dtype {data.dtype}")
    times = data[dim].values
    if not np.issubdtype(times.dtype, np.number) or np.issubdtype(times.dtype, np.complexfloating):
        raise TypeError(f"data[{dim!r}] must hold real numbers, got dtype {times.dtype}")
    t = times.astype(np.float64)
    if not np.all(np.isfinite(t)):
        raise ValueError(f"data[{dim!r}] must be finite, got {t[~np.isfinite(t)][0]}")
    if law.t_positive and not np.all(t > 0):
        raise ValueError(f"data[{dim!r}] must be > 0 for the {law.name} law, got {t.min()}")
    if not np.all(t >= 0):
        raise ValueError(f"data[{dim!r}] must be >= 0 for the {law.name} law, got {t.min()}")
    n_par = len(law.parameters)
    fixed = _checked_names("fixed", fixed, law.parameters, f"parameters of the {law.name} law")
    n_free = n_par - len(fixed)
    if n_free == 0:
        raise ValueError(
            f"fixed must leave at least one parameter of the {law.name} law free, got all of {law.parameters}"
        )
    if np.unique(t).size < n_free + 1:
        raise ValueError(
            f"data must hold at least {n_free + 1} distinct values of {dim!r} to fit the {n_free} free parameters "
            f"of the {law.name} law, got {np.unique(t).size}"
        )
    if not law.t_positive and not np.any(t > 0):
        raise ValueError(f"data[{dim!r}] must have positive values to set the time scale, got {t.max()}")
    y = data.transpose(..., dim).values.astype(np.float64)
    bad = ~np.isfinite(y)
    if bad.any():
        raise ValueError(f"data must be finite everywhere, got {int(bad.sum())} non-finite values")
    y = y.reshape(-1, t.size)
    sigma_rows = None if sigma is None else _checked_sigma(sigma, data, dim)
    lower = np.array([lo for lo, _ in law.bounds])
    upper = np.array([hi for _, hi in law.bounds])
    for name, pair in _checked_names("bounds", bounds, law.parameters, f"parameters of the {law.name} law").items():
        if not (isinstance(pair, (tuple, list)) and len(pair) == 2):
            raise ValueError(f"bounds[{name!r}] must be a (lower, upper) pair, got {pair!r}")
        lo = check_real(f"bounds[{name!r}][0]", pair[0], allow_inf=True)
        hi = check_real(f"bounds[{name!r}][1]", pair[1], allow_inf=True)
        if not lo < hi:
            raise ValueError(f"bounds[{name!r}] must have lower < upper, got {pair!r}")
        k = law.parameters.index(name)
        lower[k], upper[k] = lo, hi
    held = np.full(n_par, np.nan)
    for name, given in fixed.items():
        k = law.parameters.index(name)
        held[k] = check_real(f"fixed[{name!r}]", given)
        if not lower[k] <= held[k] <= upper[k]:
            raise ValueError(f"fixed[{name!r}] must lie within its bounds ({lower[k]}, {upper[k]}), got {given}")
    start = [None] * n_par
    for name, guess in _checked_names("p0", p0, law.parameters, f"parameters of the {law.name} law").items():
        k = law.parameters.index(name)
        if name in fixed:
            raise ValueError(f"p0[{name!r}] must not be given for a fixed parameter, got {guess} "
                             f"with fixed[{name!r}] = {fixed[name]}")
        start[k] = check_real(f"p0[{name!r}]", guess)
        if not lower[k] <= start[k] <= upper[k]:
            raise ValueError(f"p0[{name!r}] must lie within its bounds ({lower[k]}, {upper[k]}), got {guess}")
    return t, y, sigma_rows, start, lower, upper, held


def _checked_names(field: str, mapping, names, what: str) -> dict:
    """``mapping`` (None: empty) checked to be a dict keyed by ``names``, described as ``what``."""
    if mapping is None:
        return {}
    if not isinstance(mapping, dict):
        raise TypeError(f"{field} must be a dict keyed by parameter name, got {type(mapping).__name__}")
    unknown = [name for name in mapping if name not in names]
    if unknown:
        raise ValueError(f"{field} must be keyed by {what} {names}, got {unknown}")
    return dict(mapping)


def _checked_sigma(sigma, data: xr.DataArray, dim: str) -> np.ndarray:
    """``sigma`` broadcast to the (points, times) layout of ``data``, checked finite and > 0."""
    if isinstance(sigma, xr.DataArray):
        extra = [d for d in sigma.dims if d not in data.dims]
        if extra:
            raise ValueError(f"sigma must only have dimensions of data {data.dims}, got extra {extra}")
        values = sigma.broadcast_like(data).transpose(*data.transpose(..., dim).dims).values
    elif isinstance(sigma, numbers.Real) and not isinstance(sigma, bool):
        values = np.full(data.shape, float(sigma))
    else:
        raise TypeError(f"sigma must be a positive number, an xarray.DataArray or None, got {type(sigma).__name__}")
    values = values.astype(np.float64).reshape(-1, data.sizes[dim])
    if not np.all(np.isfinite(values) & (values > 0)):
        raise ValueError(f"sigma must be finite and > 0 everywhere, got minimum {np.nanmin(values)}")
    return values


def _result(data, law, dim, weighted, value, covariance, fitted, chi_square, dof, r_squared, converged,
            reason, is_fixed, aic, bic):
    data_units = data.attrs.get("units", "unknown")
    dim_units = data[dim].attrs.get("units", "unknown")
    units = [{"data": data_units, "dim": dim_units}.get(u, u) for u in law.parameter_units]
    other = tuple(d for d in data.transpose(..., dim).dims if d != dim)
    shape = tuple(data.sizes[d] for d in other)
    n_par = len(law.parameters)
    labels = {"units": "1", "long_name": "fit parameter"}
    coords = dict(data.coords)
    coords["parameter"] = ("parameter", list(law.parameters), labels)
    coords["parameter_2"] = ("parameter_2", list(law.parameters), labels)
    coords["parameter_units"] = ("parameter", units, {"units": "1", "long_name": "units of each parameter"})
    coords["parameter_long_name"] = (
        "parameter", list(law.long_names), {"units": "1", "long_name": "meaning of each parameter"}
    )
    coords["parameter_fixed"] = (
        "parameter", is_fixed, {"units": "1", "long_name": "parameter held fixed (stderr and covariance 0)"}
    )
    per_point = {"units": "1"}
    chi_units = "1" if weighted else f"({data_units})^2"
    variables = {
        "value": (other + ("parameter",), value.reshape(shape + (n_par,)),
                  {"units": "see parameter_units", "long_name": "fitted parameter value"}),
        "stderr": (other + ("parameter",), np.sqrt(np.diagonal(covariance, axis1=1, axis2=2)).reshape(shape + (n_par,)),
                   {"units": "see parameter_units", "long_name": "standard error of the parameter"}),
        "covariance": (other + ("parameter", "parameter_2"), covariance.reshape(shape + (n_par, n_par)),
                       {"units": "product of the two parameters' units", "long_name": "covariance of the parameters"}),
        "fitted": (other + (dim,), fitted.reshape(shape + (data.sizes[dim],)),
                   {"units": data_units, "long_name": f"fitted {law.name} law"}),
        "chi_square": (other, chi_square.reshape(shape),
                       {"units": chi_units, "long_name": "chi-square: weighted sum of squared residuals"}),
        "reduced_chi_square": (other, (chi_square / dof).reshape(shape),
                               {"units": chi_units, "long_name": "chi-square per degree of freedom"}),
        "degrees_of_freedom": ((), dof, {**per_point, "long_name": "points minus free parameters"}),
        "r_squared": (other, r_squared.reshape(shape),
                      {**per_point, "long_name": "coefficient of determination R^2 (unweighted)"}),
        "converged": (other, converged.reshape(shape),
                      {**per_point, "long_name": "fit converged, no free parameter at a bound or undetermined"}),
        "reason": (other, reason.reshape(shape),
                   {**per_point, "long_name": "why the fit did not converge (empty if it did)"}),
        "aic": (other, aic.reshape(shape), {**per_point, "long_name": "Akaike information criterion",
                                            "formula": AIC_FORMULA[weighted]}),
        "bic": (other, bic.reshape(shape), {**per_point, "long_name": "Bayesian information criterion",
                                            "formula": BIC_FORMULA[weighted]}),
    }
    attrs = provenance(
        f"fit of the {law.name} law along {dim}", "montecarlo.fit.fit_law",
        law=law.name, formula=law.formula, dim=dim, absolute_sigma=int(weighted),
        optimizer="scipy.optimize.curve_fit (method trf)",
        bound_rtol=BOUND_RTOL, huge_relative_stderr=HUGE_RELATIVE_STDERR,
    )
    return xr.Dataset(variables, coords=coords, attrs=attrs)
