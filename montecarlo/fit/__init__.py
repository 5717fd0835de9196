"""Fits of compaction curves: the laws of the granular-compaction literature and the model itself
(``docs/model.md``).

- :func:`model` fits the landscape model (a scene run by an engine, through an affine
  density map) to one or several curves at once, reports which parameter combinations
  the data determine, AIC and BIC;
- :func:`compare` ranks the model and the laws on the same data;
- :func:`read_series` brings a measured series from a CSV file.

Three laws share one engine, :func:`fit_law`, built on ``scipy.optimize.curve_fit``:

- :func:`knight`: Knight et al. (1995), ``rho(t) = rho_f - delta_rho_inf / [1 + B ln(1 + t/tau)]``;
- :func:`kww`: the stretched exponential of Philippe & Bideau (2002),
  ``rho(n) = rho_inf - (rho_inf - rho_0) exp[-(n/tau)^beta]``;
- :func:`loglinear`: ``rho(t) = a + b ln(t / t0)`` with ``t0 = 1`` in the units
  of ``t`` (pinned: ``a`` and ``t0`` are not separately identifiable).

Each fits along one dimension (``dim``, the taps by default; any numeric
coordinate will do) and broadcasts over all others, and returns an
``xarray.Dataset`` with a ``parameter`` dimension: ``value``, ``stderr``,
``covariance`` (over ``parameter`` and ``parameter_2``), the ``fitted`` curve
over ``dim``, and ``chi_square``, ``reduced_chi_square``, ``degrees_of_freedom``,
``r_squared``, ``converged`` and ``reason``. Parameters can be held ``fixed``.

``converged`` is True only for a trustworthy fit; otherwise ``reason`` says why
(and a warning is logged):

- the optimiser failed: every number of that point is NaN;
- it left parameters undetermined (a singular covariance: the data fix only
  combinations of them): the best curve, its parameters and chi-square are kept,
  the standard errors and covariance are NaN;
- a free parameter sits at a bound (within :data:`BOUND_RTOL`, see
  :func:`fit_law`), or its standard error exceeds the width of its bounds or :data:`HUGE_RELATIVE_STDERR`
  times its magnitude: the fit is kept (finite values, errors and chi-square:
  the best fit within the bounds) but is not one the data chose.

>>> import numpy as np, xarray as xr
>>> taps = np.array([1, 3, 10, 30, 100, 300, 1000, 3000, 10000])
>>> rho = 0.60 + 0.005 * np.log(taps)
>>> data = xr.DataArray(rho, dims="tap", coords={"tap": taps}, attrs={"units": "1"})
>>> result = loglinear(data)
>>> bool(result.converged), np.round(result.value.values, 4).tolist()
(True, [0.6, 0.005])
"""
from ._laws import (AIC_FORMULA, BIC_FORMULA, BOUND_RTOL, HUGE_RELATIVE_STDERR, LAWS, Law, fit_law,
                    information_criteria, knight, kww, loglinear)
from ._model import MODEL_PARAMETERS, TEMPERATURE_MAPS, UNDETERMINED_STDERR, model
from ._compare import compare
from ._series import read_series

__all__ = ["Law", "LAWS", "BOUND_RTOL", "HUGE_RELATIVE_STDERR", "AIC_FORMULA", "BIC_FORMULA", "fit_law",
           "information_criteria", "knight", "kww", "loglinear", "model", "MODEL_PARAMETERS",
           "TEMPERATURE_MAPS", "UNDETERMINED_STDERR", "compare", "read_series"]
