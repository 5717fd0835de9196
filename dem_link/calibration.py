"""The link: a DEM jamming-point history calibrated by the landscape model.

A cycle of over-compression is a tap, the jamming point phi_J is the model's mapped
density, ``phi_J = rho_loose + (rho_dense - rho_loose) * nu``, and the over-compression
amplitude phi_max sets the temperature through a power law fitted across amplitudes,
``T = temperature_ref * (phi_max / phi_ref) ** temperature_exponent`` (monotone).
:func:`calibrate` fits it (``montecarlo.fit.model``), sets it against the stretched
exponential (KWW) fit of the same history by residuals, AIC and BIC, predicts each
amplitude from the others, and reads the depth and barrier of the valleys the calibrated
walkers occupy.
"""

from __future__ import annotations

import json

import numpy as np
import xarray as xr

import landscape
from _mesocompaction.provenance import provenance
from montecarlo import Scene, Tapping, fit, run
from montecarlo.fit import LAWS
from montecarlo.rg import DEFAULT_LOG_T0

__all__ = ["calibrate", "shear_comparison", "DEFAULT_SCENE", "DEFAULT_FREE", "KWW_FIXED", "history_series"]

#: The model a history is calibrated with unless another scene is given: a Sinai landscape
#: of 1000 sites between walls (step 1), walkers started uniformly, 10 Monte Carlo steps
#: per tap (cycle); "auto" runs it on the exact engine.
DEFAULT_SCENE = Scene(landscape=landscape.sinai(1000, seed=2024), walkers=1000,
                      protocol=Tapping(temperature=1.0, taps=1, steps_per_tap=10), seed=2024)
#: KWW parameters held in the comparison unless told otherwise: the seed's shape (mu = 1 cycle, beta = 0.3).
KWW_FIXED = {"tau": 1.0, "beta": 0.3}
#: The power map's two parameters, free within these bounds (the map's ends are always fitted).
DEFAULT_FREE = {"temperature_ref": (0.01, 100.0), "temperature_exponent": (-60.0, 60.0)}


def history_series(history) -> tuple[xr.DataArray, xr.DataArray | None]:
    """phi_J over (``phi_max``, ``tap``) (a cycle is a tap) and its standard error, or None.

    ``history`` is a jamming-point history Dataset or a DataArray of phi_J. With a
    ``packing`` dimension phi_J is averaged over the packings and its standard error is
    the variance over packings pooled over the cycles of each amplitude, over the number
    of packings; else ``phi_J_mean`` and ``phi_J_stderr`` are used as given, or ``phi_J``
    unweighted.
    """
    if isinstance(history, xr.Dataset):
        if "phi_J" in history and "packing" in history["phi_J"].dims:
            data, sigma = history["phi_J"], None
        elif "phi_J_mean" in history:
            data, sigma = history["phi_J_mean"], history.get("phi_J_stderr")
        elif "phi_J" in history:
            data, sigma = history["phi_J"], None
        else:
            raise ValueError(f"history must hold phi_J or phi_J_mean, got {sorted(history.data_vars)}")
    elif isinstance(history, xr.DataArray):
        data, sigma = history, None
    else:
        raise TypeError(f"history must be an xarray Dataset or DataArray, got {type(history).__name__}")
    if "packing" in data.dims:
        # A few packings give each point's spread with few degrees of freedom (2 for 3
        # packings: a tenth of the points would come out 3x too precise), so the variance
        # over packings is pooled over the cycles of each amplitude.
        n = data.sizes["packing"]
        sigma = np.sqrt(data.var("packing", ddof=1).mean("cycle") / n).broadcast_like(data.isel(packing=0)) \
            if n > 1 else None
        data = data.mean("packing")
    if set(data.dims) != {"phi_max", "cycle"}:
        raise ValueError(f"history's phi_J must be over (phi_max, cycle), got {data.dims}")
    if data.sizes["phi_max"] < 2:
        raise ValueError(f"history must hold at least 2 amplitudes phi_max to fit the map, got {data.sizes['phi_max']}")
    if not np.all(np.isfinite(data.values)):
        raise ValueError("history's phi_J must be finite (a cycle that never unjammed has NaN)")
    if sigma is not None and not np.all(np.isfinite(sigma.values) & (sigma.values > 0)):
        sigma = None  # a zero or missing spread: weigh every point alike
    keep = list(data.dims)
    data = data.drop_vars([c for c in data.coords if c not in keep]).rename(cycle="tap")
    data = data.transpose("phi_max", "tap").assign_attrs(units="1", long_name="jamming point phi_J")
    if sigma is not None:
        sigma = sigma.drop_vars([c for c in sigma.coords if c not in keep]).rename(cycle="tap")
        sigma = sigma.transpose("phi_max", "tap")
    return data, sigma


#: A shear-jamming strain below this is a packing jammed before the shear.
_JAMMED_AT_ONCE = 1e-3


def _steps_per_tap(best: xr.DataArray, scene: Scene) -> int:
    """The fitted steps per tap where it was profiled, else the scene's."""
    return int(best.sel(parameter="steps_per_tap")) if "steps_per_tap" in best.parameter else \
        scene.protocol.steps_per_tap


def _mapped_density(best: xr.DataArray, scene: Scene, protocol, samples, engine: str) -> np.ndarray:
    """The calibrated model's phi_J at ``samples`` under ``protocol``: the (quenched) density
    through the fitted map."""
    one = scene.replace(protocol=protocol, samples=[int(t) for t in samples], observables=("density",))
    ds = run(one, engine=engine, progress=False).sel(tap=[int(t) for t in samples])
    nu = ds["density_quenched" if "realization" in ds.dims else "density"].values
    lo, hi = float(best.sel(parameter="rho_loose")), float(best.sel(parameter="rho_dense"))
    return lo + (hi - lo) * nu


def _model_prediction(result: xr.Dataset, scene: Scene, amplitude: float, taps) -> np.ndarray:
    """The curve of a power-map model fit at another amplitude."""
    best = result.best_fit
    temperature = float(best.sel(parameter="temperature_ref")) * (
        amplitude / result.attrs["curve_ref"]) ** float(best.sel(parameter="temperature_exponent"))
    protocol = Tapping(temperature=temperature, taps=int(max(taps)), steps_per_tap=_steps_per_tap(best, scene),
                       quench=scene.protocol.quench)
    return _mapped_density(best, scene, protocol, taps, result.attrs["engine"])


def _kww_prediction(kww: xr.Dataset, amplitude: float, taps) -> np.ndarray:
    """KWW at another amplitude, each parameter a straight line in phi_max through the fits."""
    values = kww.value.transpose("phi_max", "parameter").values
    if not np.all(np.isfinite(values)):
        return np.full(len(taps), np.nan)
    amps = kww.phi_max.values
    params = [np.polyval(np.polyfit(amps, values[:, j], 1), amplitude) for j in range(values.shape[1])]
    return LAWS["kww"].function(np.asarray(taps, dtype=float), *params)


def _valleys(result: xr.Dataset, scene: Scene, taps) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean depth and barrier of the valleys the calibrated walkers occupy at the last cycle,
    and their scale Gamma = T ln(t s / t0), per amplitude: the exact engine's "valleys" (means
    over its site distribution; the first realization of a recipe)."""
    steps, last = _steps_per_tap(result.best_fit, scene), int(max(taps))
    rows = []
    for temperature in np.atleast_1d(result.model_temperature.values):
        one = scene.replace(protocol=Tapping(temperature=float(temperature), taps=last, steps_per_tap=steps,
                                             quench=scene.protocol.quench),
                            samples=[0, last], observables=("valleys",))
        ds = run(one, engine="exact", progress=False).sel(tap=last)
        if "realization" in ds.dims:
            ds = ds.isel(realization=0)
        rows.append([float(ds[name]) for name in ("valley_depth_mean", "valley_barrier_mean", "valley_scale")])
    depth, barrier, scale = np.array(rows).T
    return depth, barrier, scale


def calibrate(history, *, scene: Scene | None = None, free: dict | None = None, fixed: dict | None = None,
              kww_fixed: dict | None = None, engine: str = "auto", predict: bool = True) -> xr.Dataset:
    """Calibrate the landscape model on a jamming-point history and hold it against KWW.

    Parameters
    ----------
    history : xarray.Dataset or xarray.DataArray
        phi_J over (``phi_max``, ``cycle``), or a history with ``phi_J_mean`` and
        ``phi_J_stderr`` (several packings), e.g. :func:`dem_link.load_reference`; at
        least 2 amplitudes (3 to predict one from the others).
    scene : montecarlo.Scene, optional
        The model (landscape, walkers, steps per tap...); :data:`DEFAULT_SCENE` if left out.
    free : dict, optional
        Free parameters and bounds for ``montecarlo.fit.model`` (temperature map "power");
        :data:`DEFAULT_FREE` if left out. Add ``"steps_per_tap": (1, 1000)`` to profile it.
    fixed : dict, optional
        Held values, e.g. the map's ends ``rho_loose``, ``rho_dense``.
    kww_fixed : dict, optional
        KWW parameters held fixed; :data:`KWW_FIXED` (the seed's mu = 1, beta = 0.3) if left out,
        ``{}`` for all four free (on a few tens of noisy cycles the free fit is often
        singular or fails: it then counts with an infinite chi-square).
    engine : str
        The model's engine ("auto": exact where it applies).
    predict : bool
        Also predict every amplitude from the others (one more calibration per amplitude).

    Returns
    -------
    xarray.Dataset
        ``phi_J`` and ``phi_J_stderr`` (the data), ``model_fitted`` and ``kww_fitted``
        (``phi_max``, ``cycle``); the model's ``value``, ``stderr`` and ``identifiable``
        over ``parameter`` and ``model_temperature`` over ``phi_max``; KWW's ``kww_value``
        and ``kww_stderr`` over (``phi_max``, ``kww_parameter``); over ``fit`` = (model,
        kww): ``chi_square``, ``n_parameters``, ``aic``, ``bic``, ``rms_residual``,
        ``converged``, ``reason``; ``aic_margin`` and ``bic_margin`` (KWW's minus the
        model's: positive when the model wins); with ``predict``, ``predicted`` (``fit``,
        ``phi_max`` held out, ``cycle``) and ``prediction_rms`` (``fit``, ``phi_max``); and
        ``valley_depth``, ``valley_barrier``, ``valley_scale`` over ``phi_max`` at the last
        cycle [epsilon].

    Examples
    --------
    >>> import dem_link
    >>> cal = dem_link.calibrate(dem_link.load_reference(), predict=False)  # doctest: +SKIP
    >>> float(cal.aic_margin)  # doctest: +SKIP
    """
    scene = DEFAULT_SCENE if scene is None else scene
    free = dict(DEFAULT_FREE) if free is None else free
    data, sigma = history_series(history)
    if predict and data.sizes["phi_max"] < 3:
        raise ValueError(f"predict needs at least 3 amplitudes (2 to calibrate on), got {data.sizes['phi_max']}")
    options = dict(temperature_map="power", fixed=fixed, engine=engine, progress=False)
    result = fit.model(data, scene, free, sigma=sigma, **options)
    kww_fixed = dict(KWW_FIXED) if kww_fixed is None else kww_fixed
    kww = fit.kww(data, sigma=sigma, fixed=kww_fixed)
    weighted = sigma is not None
    n = data.size
    k_model = n - int(result.degrees_of_freedom)
    k_kww = int((~kww.parameter_fixed.values).sum()) * data.sizes["phi_max"]
    kww_chi = float(kww.chi_square.sum()) if np.all(np.isfinite(kww.chi_square)) else np.inf
    chi = np.array([float(result.chi_square), kww_chi])
    aic, bic = fit.information_criteria(chi, n, np.array([k_model, k_kww]), weighted)
    kww_fitted = kww.fitted.transpose("phi_max", "tap").values
    rms = np.array([np.sqrt(np.mean((data.values - f) ** 2)) for f in (result.fitted.values, kww_fitted)])
    kww_reason = "; ".join(f"phi_max={a:g}: {r}" for a, r in zip(data.phi_max.values, kww.reason.values) if r)
    cycle_attrs = {"units": "1", "long_name": "over-compression cycle (a tap of the model)"}
    coords = {"phi_max": ("phi_max", data.phi_max.values, {"units": "1", "long_name": "over-compression amplitude"}),
              "cycle": ("cycle", data.tap.values, cycle_attrs),
              "fit": ("fit", ["model", "kww"], {"units": "1", "long_name": "calibrated model or KWW law"}),
              "parameter": result.parameter, "kww_parameter": ("kww_parameter", kww.parameter.values,
                                                               {"units": "1", "long_name": "KWW parameter"})}
    pc = ("phi_max", "cycle")
    per = {"units": "1"}
    variables = {
        "phi_J": (pc, data.values, {"units": "1", "long_name": "jamming point (mean over packings)"}),
        "model_fitted": (pc, result.fitted.values, {"units": "1", "long_name": "calibrated model"}),
        "kww_fitted": (pc, kww_fitted, {"units": "1", "long_name": "stretched exponential (KWW) fit"}),
        "value": ("parameter", result.value.values, result.value.attrs),
        "stderr": ("parameter", result.stderr.values, result.stderr.attrs),
        "best_fit": ("parameter", result.best_fit.values, result.best_fit.attrs),
        "identifiable": ("parameter", result.identifiable.values, result.identifiable.attrs),
        "model_temperature": ("phi_max", result.model_temperature.values,
                              {"units": "epsilon", "long_name": "model temperature of the amplitude"}),
        "kww_value": (("phi_max", "kww_parameter"), kww.value.transpose("phi_max", "parameter").values,
                      {"units": "1", "long_name": "KWW parameter value (tau in cycles)"}),
        "kww_stderr": (("phi_max", "kww_parameter"), kww.stderr.transpose("phi_max", "parameter").values,
                       {"units": "1", "long_name": "KWW parameter standard error"}),
        "chi_square": ("fit", chi, {"units": "1" if weighted else "1^2", "long_name": "chi-square over all amplitudes"}),
        "n_parameters": ("fit", [k_model, k_kww], {**per, "long_name": "free parameters over all amplitudes"}),
        "aic": ("fit", aic, {**per, "long_name": "Akaike information criterion",
                             "formula": fit.AIC_FORMULA[weighted]}),
        "bic": ("fit", bic, {**per, "long_name": "Bayesian information criterion",
                             "formula": fit.BIC_FORMULA[weighted]}),
        "rms_residual": ("fit", rms, {"units": "1", "long_name": "root-mean-square residual"}),
        "converged": ("fit", [bool(result.converged), bool(kww.converged.all())], {**per, "long_name": "fit converged"}),
        "reason": ("fit", np.array([str(result.reason.values), kww_reason], dtype=object),
                   {**per, "long_name": "why the fit did not converge (empty if it did)"}),
        "aic_margin": ((), float(aic[1] - aic[0]), {**per, "long_name": "AIC of KWW minus AIC of the model"}),
        "bic_margin": ((), float(bic[1] - bic[0]), {**per, "long_name": "BIC of KWW minus BIC of the model"}),
    }
    if sigma is not None:
        variables["phi_J_stderr"] = (pc, sigma.values, {"units": "1", "long_name": "standard error of phi_J"})
    depth, barrier, scale = _valleys(result, scene, data.tap.values)
    variables["valley_depth"] = ("phi_max", depth, {"units": "epsilon", "long_name":
                                 "mean valley depth v_mean - V(bottom) at the last cycle"})
    variables["valley_barrier"] = ("phi_max", barrier, {"units": "epsilon", "long_name":
                                   "mean valley barrier at the last cycle"})
    variables["valley_scale"] = ("phi_max", scale, {"units": "epsilon", "long_name":
                                 "renormalisation scale Gamma = T ln(t s / t0) of the last cycle"})
    if predict:
        predicted = np.full((2,) + data.shape, np.nan)
        for i, amplitude in enumerate(data.phi_max.values):
            rest = data.drop_sel(phi_max=amplitude)
            rest_sigma = None if sigma is None else sigma.drop_sel(phi_max=amplitude)
            held = fit.model(rest, scene, free, sigma=rest_sigma, **options)
            predicted[0, i] = _model_prediction(held, scene, float(amplitude), data.tap.values)
            predicted[1, i] = _kww_prediction(fit.kww(rest, sigma=rest_sigma, fixed=kww_fixed), float(amplitude),
                                              data.tap.values)
        variables["predicted"] = (("fit",) + pc, predicted, {"units": "1", "long_name":
                                  "phi_J predicted from the other amplitudes"})
        variables["prediction_rms"] = (("fit", "phi_max"), np.sqrt(np.mean((predicted - data.values) ** 2, axis=2)),
                                       {"units": "1", "long_name": "rms error of the held-out prediction"})
    attrs = provenance("DEM jamming-point history calibrated by the landscape model", "dem_link.calibrate",
                       model_scene=scene.to_json(), engine=result.attrs["engine"], curve_ref=result.attrs["curve_ref"],
                       kww_fixed=json.dumps(kww_fixed),
                       temperature_map="T = temperature_ref * (phi_max / curve_ref) ** temperature_exponent",
                       density_map="phi_J = rho_loose + (rho_dense - rho_loose) * nu", log_t0=DEFAULT_LOG_T0)
    return xr.Dataset(variables, coords=coords, attrs=attrs)


def shear_comparison(calibration: xr.Dataset, history: xr.Dataset, *, phi_max: float | None = None,
                     temperature_factor: float = 2.0, taps_after: int = 100, scene: Scene | None = None) -> xr.Dataset:
    """The DEM's shear-jamming series set against the calibrated model's response to a jump up in T.

    Shear lowers the jamming point: a packing at phi below the isotropic phi_J jams once
    sheared by ``eps_sj(phi)``, so phi_J(eps) is the inverse of the series. The model's
    counterpart is heating: after the history's cycles at the temperature calibrated for
    ``phi_max`` (default: the amplitude nearest 0.73), the temperature jumps by
    ``temperature_factor`` for ``taps_after`` taps. Both are reported as a drop of phi_J:
    its sign and how fast it comes (the strain, or the taps, to half of the drop seen).

    Parameters
    ----------
    calibration : xarray.Dataset
        From :func:`calibrate`.
    history : xarray.Dataset
        With ``shear_phi`` and ``shear_eps_sj_mean`` (e.g. :func:`dem_link.load_reference`).
    phi_max : float, optional
        The amplitude whose calibrated state is heated.
    temperature_factor : float
        T after the jump over T before, > 1.
    taps_after : int
        Taps after the jump.
    scene : montecarlo.Scene, optional
        The calibration's scene (:data:`DEFAULT_SCENE` if left out).

    Returns
    -------
    xarray.Dataset
        ``dem_phi_J`` over ``eps_d`` (phi_J against deviatoric strain), ``model_phi_J`` over
        ``taps_since_jump``, ``dem_drop_sign`` and ``model_drop_sign`` (-1: phi_J falls),
        ``dem_half_strain`` [1] and ``model_half_taps`` [taps].
    """
    from montecarlo import Jump

    if "shear_eps_sj_mean" not in history:
        raise ValueError("history must hold the shear series shear_eps_sj_mean over shear_phi")
    if not temperature_factor > 1:
        raise ValueError(f"temperature_factor must be > 1 (a jump up), got {temperature_factor}")
    scene = DEFAULT_SCENE if scene is None else scene
    eps = history["shear_eps_sj_mean"].values
    phi = history["shear_phi"].values
    jammed = np.isfinite(eps)
    at_once = jammed & (eps <= _JAMMED_AT_ONCE)  # already jammed: only the loosest one is phi_J(0)
    keep = (jammed & (eps > _JAMMED_AT_ONCE)) | (at_once & (phi == (phi[at_once].min() if at_once.any() else -1)))
    if keep.sum() < 2:
        raise ValueError("the shear series must have at least 2 volume fractions that jammed under shear")
    order = np.argsort(eps[keep])
    dem_eps, dem_phi = eps[keep][order], phi[keep][order]
    dem_sign = int(np.sign(np.polyfit(dem_eps, dem_phi, 1)[0]))
    dem_drop = dem_phi - dem_phi[0]
    dem_half = float(np.interp(0.5 * dem_drop[-1], dem_drop[::-1], dem_eps[::-1])) if dem_drop[-1] < 0 else np.nan

    amplitudes = calibration.phi_max.values
    phi_max = float(amplitudes[np.argmin(np.abs(amplitudes - 0.73))]) if phi_max is None else phi_max
    if phi_max not in amplitudes:
        raise ValueError(f"phi_max must be one of the calibrated amplitudes {amplitudes.tolist()}, got {phi_max}")
    temperature = float(calibration.model_temperature.sel(phi_max=phi_max))
    best = calibration.best_fit
    before = int(calibration.cycle.max())
    jump = Jump(temperature_before=temperature, temperature_after=temperature * temperature_factor,
                taps_before=before, taps_after=taps_after, steps_per_tap=_steps_per_tap(best, scene),
                quench=scene.protocol.quench)
    since = np.arange(0, taps_after + 1)
    model_phi = _mapped_density(best, scene, jump, before + since, calibration.attrs["engine"])
    model_drop = model_phi - model_phi[0]
    deepest = int(np.argmin(model_drop))
    model_sign = int(np.sign(model_drop[deepest])) if deepest > 0 else 0
    model_half = float(since[np.argmax(model_drop <= 0.5 * model_drop[deepest])]) if model_sign < 0 else np.nan
    return xr.Dataset(
        {"dem_phi_J": ("eps_d", dem_phi, {"units": "1", "long_name": "DEM jamming point under shear"}),
         "model_phi_J": ("taps_since_jump", model_phi, {"units": "1", "long_name": "model phi_J after the jump"}),
         "dem_drop_sign": ((), dem_sign, {"units": "1", "long_name": "sign of d phi_J / d eps_d"}),
         "model_drop_sign": ((), model_sign, {"units": "1", "long_name": "sign of the model's largest change"}),
         "dem_half_strain": ((), dem_half, {"units": "1", "long_name": "shear strain to half the drop seen"}),
         "model_half_taps": ((), model_half, {"units": "tap", "long_name": "taps to half the model's drop"})},
        coords={"eps_d": ("eps_d", dem_eps, {"units": "1", "long_name": "deviatoric shear-jamming strain"}),
                "taps_since_jump": ("taps_since_jump", since, {"units": "tap", "long_name": "taps since the jump"})},
        attrs=provenance("shear against a jump up in temperature", "dem_link.shear_comparison",
                         phi_max=phi_max, temperature_before=temperature,
                         temperature_after=temperature * temperature_factor))
