"""Rank the model and the laws on the same data by chi-square, AIC and BIC."""

from __future__ import annotations

import numpy as np
import xarray as xr

from _mesocompaction.provenance import provenance

from ._laws import AIC_FORMULA, BIC_FORMULA, LAWS, fit_law, information_criteria
from ._model import model

__all__ = ["compare"]


def compare(data: xr.DataArray, scene=None, *, free: dict | None = None, sigma=None, dim: str = "tap",
            laws=("knight", "kww", "loglinear"), **model_options) -> xr.Dataset:
    """Fit the laws (each curve on its own) and, given a ``scene``, the model (all curves at
    once, :func:`model`) to the same data, and rank them.

    Every fit sees the same points: where a law needs ``t > 0`` (log-linear) the points at
    tap 0 are left out of all of them (``attrs["points"]`` says so). Totals are over all
    curves: ``chi_square``, ``n_parameters`` (a law's free parameters times the number of
    curves), ``aic`` and ``bic`` (:func:`information_criteria` on the totals), their
    differences from the best (``delta_aic``, ``delta_bic``) and ``aic_rank`` (1 = best).
    A fit that failed has ``converged = False``, a ``reason``, and an infinite chi-square,
    AIC and BIC (ranked last), never NaN.

    Parameters
    ----------
    data : xarray.DataArray
        Measured values along ``dim`` and at most one other dimension (the curves).
    scene : Scene, optional
        The model's scene; left out, only the laws are compared.
    free : dict, optional
        The model's free parameters (see :func:`model`); needed with ``scene``.
    sigma : float, xarray.DataArray or None
        Standard errors of the data (see :func:`fit_law`).
    dim : str
        The taps (or cycles) dimension.
    laws : sequence of str
        Names in :data:`LAWS`.
    **model_options
        Passed to :func:`model` (``temperature_map``, ``fixed``, ``engine``, ...).

    Returns
    -------
    xarray.Dataset
        Over ``fit`` (the model first, then the laws): the totals above, ``converged``,
        ``reason``, and ``fitted`` and ``residual`` (data minus fitted) over ``fit`` and the
        dims of ``data``.

    Examples
    --------
    >>> from montecarlo import datasets, fit
    >>> ds = datasets.load_knight()
    >>> table = fit.compare(ds.density, sigma=float(ds.noise_sd))
    >>> table.fit.sortby(table.aic_rank).values.tolist()   # kww fails on two curves: ranked last
    ['knight', 'loglinear', 'kww']
    """
    unknown = [name for name in laws if name not in LAWS]
    if unknown:
        raise ValueError(f"laws must be among {list(LAWS)}, got {unknown}")
    if (scene is None) != (free is None):
        raise ValueError("scene and free must be given together (the model's fit), or neither")
    if not isinstance(data, xr.DataArray) or dim not in data.dims:
        raise ValueError(f"data must be an xarray.DataArray with dimension {dim!r}")
    points = "all"
    if any(LAWS[name].t_positive for name in laws) and np.any(data[dim].values <= 0):
        data = data.sel({dim: data[dim] > 0})
        if isinstance(sigma, xr.DataArray) and dim in sigma.dims:
            sigma = sigma.sel({dim: sigma[dim] > 0})
        points = f"{dim} > 0 only (the log-linear law needs t > 0)"
    weighted = sigma is not None
    n_points = data.size
    rows = []
    if scene is not None:
        result = model(data, scene, free, sigma=sigma, dim=dim, **model_options)
        k = n_points - int(result.degrees_of_freedom)
        rows.append(("model", float(result.chi_square), k, bool(result.converged), str(result.reason.values),
                     result.fitted.transpose(*data.dims)))
    labels = _curve_labels(data, dim)
    for name in laws:
        result = fit_law(data, LAWS[name], dim=dim, sigma=sigma)
        k = int((~result.parameter_fixed.values).sum()) * (n_points // data.sizes[dim])
        chi = result.chi_square.values
        failed = ~np.isfinite(chi)
        reasons = np.atleast_1d(result.reason.values)
        reason = "; ".join(f"{label}: {r}" for label, r in zip(labels, reasons) if r)
        rows.append((name, float(np.inf if failed.any() else chi.sum()), k,
                     bool(np.all(result.converged.values)), reason, result.fitted.transpose(*data.dims)))
    names = [r[0] for r in rows]
    chi_square = np.array([r[1] for r in rows])
    n_parameters = np.array([r[2] for r in rows])
    aic, bic = information_criteria(chi_square, n_points, n_parameters, weighted)
    aic = np.where(np.isfinite(chi_square), aic, np.inf)
    bic = np.where(np.isfinite(chi_square), bic, np.inf)
    finite = np.isfinite(aic)
    rank = np.empty(len(rows), dtype=int)
    rank[np.argsort(aic, kind="stable")] = np.arange(1, len(rows) + 1)
    fitted = xr.concat([r[5].drop_vars([c for c in r[5].coords if c not in data.dims]) for r in rows],
                       dim="fit").assign_coords(fit=names)
    per = {"units": "1"}
    chi_units = "1" if weighted else f"({data.attrs.get('units', 'unknown')})^2"
    data_units = {"units": data.attrs.get("units", "unknown")}
    best_aic = aic[finite].min() if finite.any() else np.nan
    best_bic = bic[finite].min() if finite.any() else np.nan
    out = xr.Dataset(
        {
            "chi_square": ("fit", chi_square, {"units": chi_units, "long_name": "chi-square over all curves"}),
            "n_parameters": ("fit", n_parameters, {**per, "long_name": "free parameters over all curves"}),
            "aic": ("fit", aic, {**per, "long_name": "Akaike information criterion", "formula": AIC_FORMULA[weighted]}),
            "bic": ("fit", bic, {**per, "long_name": "Bayesian information criterion",
                                 "formula": BIC_FORMULA[weighted]}),
            "delta_aic": ("fit", aic - best_aic, {**per, "long_name": "AIC minus the lowest AIC"}),
            "delta_bic": ("fit", bic - best_bic, {**per, "long_name": "BIC minus the lowest BIC"}),
            "aic_rank": ("fit", rank, {**per, "long_name": "rank by AIC (1 = best)"}),
            "converged": ("fit", np.array([r[3] for r in rows]), {**per, "long_name": "fit converged"}),
            "reason": ("fit", np.array([r[4] for r in rows], dtype=object),
                       {**per, "long_name": "why the fit did not converge (empty if it did)"}),
            "fitted": fitted.assign_attrs({**data_units, "long_name": "fitted curve"}),
            "residual": (data - fitted).assign_attrs({**data_units, "long_name": "data minus fitted"}),
        },
        coords={"fit": ("fit", names, {"units": "1", "long_name": "model or law"})},
        attrs=provenance("comparison of the model and the laws", "montecarlo.fit.compare", points=points,
                         n_points=n_points, absolute_sigma=int(weighted)),
    )
    return out


def _curve_labels(data: xr.DataArray, dim: str) -> list[str]:
    others = [d for d in data.dims if d != dim]
    if not others:
        return [""]
    name = others[0]
    values = data[name].values if name in data.coords else range(data.sizes[name])
    return [f"{name}={v:g}" if isinstance(v, (int, float, np.number)) else f"{name}={v}" for v in values]
