"""Figures of results (matplotlib, imported on demand).

- :func:`plot_compaction`: the density of a run or a scan, against taps (Tapping) or against
  the temperature of each stage (Annealing, Schedule), with realizations as a band and a
  second scan dimension as panels;
- :func:`plot_fit`: data with error bars, the fitted curves of a law, model or comparison
  fit, and their residuals.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

__all__ = ["plot_compaction", "plot_fit", "NU_MEANING", "LOG_LAW"]

#: What the density's two ends mean (for captions and text boxes).
NU_MEANING = "ν = 0: loosest (walkers uniform)\nν = 1: densest (all walkers at the landscape's minimum)"

#: The reference line of ``plot_compaction(..., log_law=True)``.
LOG_LAW = "ν = (4/3) T/(v_mean − v_min) ln(t/t0)"

_SAMPLE_LABELS = ("cycle", "branch", "stage")


def plot_compaction(ds, ax=None, *, x=None, log_law=False, realizations=False):
    """The density of a result: against taps, or against temperature for a temperature ramp.

    What is drawn follows the result's layout:

    - **Tapping** (one temperature per run; ``temperature`` scalar or a scan dimension):
      density against taps t on a log axis (tap 0, the initial state, is left out), one
      curve per value of the first scan dimension (``temperature`` if scanned).
    - **Annealing** (``temperature``, ``cycle`` and ``branch`` coordinates on ``tap``): by
      default density against temperature, as Nowak et al. (PRE 57, 1971 (1998)) plot it
      against the tap amplitude: each point is the last sample of a temperature stage (so give the
      scene samples at the stage ends), joined stage by stage within each ``cycle`` and
      ``branch`` (each ramp starting from the last point of the one before). Colours tell
      the cycles, solid lines the ramps up, dashed the ramps down; the first ramp up (the
      irreversible branch) is drawn thick, the others are labelled reversible. With
      ``x="tap"`` every sample is drawn against taps (linear axis: the stages are equal).
    - **Schedule, Jump** (``temperature`` and ``stage`` on ``tap``): by default density
      against taps on a log axis, as memory experiments show it (tap 0 left out), one
      line through the stages; ``x="temperature"`` draws the end of each stage against its
      temperature.
    - **Realizations** (a ``realization`` dimension): the quenched mean
      ``density_quenched`` with a band (against taps) or error bars (against temperature)
      of +- ``density_quenched_sem``, and with ``realizations=True`` one thin line per
      realization.
    - **A second scan dimension**: one panel per value, sharing both axes.

    Parameters
    ----------
    ds : xarray.Dataset
        A result of :func:`montecarlo.run` or :func:`montecarlo.scan` with ``density``.
    ax : matplotlib.axes.Axes or sequence of Axes, optional
        Where to draw: one Axes per panel. New axes if left out.
    x : {"tap", "temperature"}, optional
        The abscissa; ``"temperature"`` for an Annealing result, else ``"tap"``, if left out.
    log_law : bool
        Draw beside each Tapping curve the log law ``nu = (4/3) (T / (v_mean - v_min))
        ln(t / t0)`` (dashed, same colour; docs/model.md): its slope is the prediction,
        ``t0`` is fitted (least squares, the slope held) to the curve's last decade of
        taps, so the line meets the curve there and shows how far earlier taps are from
        the asymptote. ``v_min`` and ``v_mean`` come from the attrs ``landscape_v_min``
        and ``landscape_v_mean`` or, with realizations, from the variables ``v_min`` and
        ``v_mean`` (slope averaged over realizations). Drawn where it is above the
        curve's lowest density.
    realizations : bool
        Also draw every realization (thin lines) beside the quenched mean.

    Returns
    -------
    matplotlib.axes.Axes or numpy.ndarray of Axes
        The Axes, or one per panel when a second scan dimension makes panels.

    Raises
    ------
    ValueError
        Naming what is not supported: no ``density``, more than two scan dimensions, a
        log law for a temperature ramp or without the landscape's statistics, ``ax`` of
        the wrong length.

    Examples
    --------
    >>> import landscape, montecarlo
    >>> scene = montecarlo.Scene(landscape=landscape.sinai(500, seed=1), walkers=100, samples=20,
    ...                          protocol=montecarlo.Tapping(temperature=1.0, taps=1000), seed=1)
    >>> scan = montecarlo.scan(scene, temperature=[0.5, 1.0], engine="exact", workers=1, progress=False)
    >>> ax = plot_compaction(scan, log_law=True)
    >>> len(ax.get_lines())   # two curves, two log-law lines
    4
    """
    import matplotlib.pyplot as plt

    if not isinstance(ds, xr.Dataset) or "density" not in ds or "tap" not in ds["density"].dims:
        raise ValueError("plot_compaction needs a result Dataset with a 'density' variable over 'tap' "
                         "(a scene whose observables include 'density')")
    ramp = "temperature" in ds.coords and "tap" in ds["temperature"].dims
    annealing = ramp and "cycle" in ds.coords and "tap" in ds["cycle"].dims
    x = ("temperature" if annealing else "tap") if x is None else x
    if x not in ("tap", "temperature"):
        raise ValueError(f"x must be 'tap' or 'temperature', got {x!r}")
    if x == "temperature" and not ramp:
        raise ValueError("x='temperature' needs a temperature that changes along 'tap' "
                         "(an Annealing, Schedule or Jump result); this one has one temperature per run")
    if log_law and ramp:
        raise ValueError("log_law is a line against taps at one temperature (a Tapping result); "
                         "this result's temperature changes along 'tap'")
    grid = [d for d in ds["density"].dims if d not in ("tap", "realization")]
    if ramp:
        curve_dim, facets = None, grid
    else:
        curve_dim = "temperature" if "temperature" in grid else (grid[0] if grid else None)
        facets = [d for d in grid if d != curve_dim]
    if len(facets) > 1:
        raise ValueError(f"plot_compaction draws at most {1 if ramp else 2} scan dimension(s) (curves, then "
                         f"panels); density has {grid}: select the others first, e.g. ds.sel({facets[-1]}=...)")
    facet_dim = facets[0] if facets else None
    values = list(ds[facet_dim].values) if facet_dim else [None]
    if ax is None:
        width = 6.4 if len(values) == 1 else 4.0 * len(values)
        _, axes = plt.subplots(1, len(values), figsize=(width, 4.2), sharex=True, sharey=True,
                               constrained_layout=True, squeeze=False)
        axes = axes[0]
    else:
        axes = np.atleast_1d(np.asarray(ax, dtype=object)).ravel()
        if axes.size != len(values):
            raise ValueError(f"ax must hold one Axes per panel ({len(values)}), got {axes.size}")
    for i, (a, value) in enumerate(zip(axes, values)):
        sub = ds if facet_dim is None else ds.sel({facet_dim: value})
        if x == "temperature":
            _draw_ramp_against_temperature(sub, a, realizations)
        elif ramp:
            _draw_ramp_against_taps(sub, a, realizations, log=not annealing)
        else:
            _draw_tapping(sub, a, curve_dim, log_law, realizations)
        if facet_dim is not None:
            a.set_title(_value_label(ds, facet_dim, value), fontsize=10)
        if i > 0:
            a.set_ylabel("")
            legend = a.get_legend()
            if legend is not None:
                legend.remove()
    return axes[0] if len(values) == 1 else axes


def _value_label(ds, dim, value) -> str:
    """``T = 1 epsilon`` for the temperature, ``walkers = 100`` for another dimension."""
    name = "T" if dim == "temperature" else dim
    units = ds[dim].attrs.get("units", "")
    units = "" if units in ("", "1") else f" {units}"
    shown = f"{value:g}" if isinstance(value, (int, float, np.number)) else str(value)
    return f"{name} = {shown}{units}"


def _density(ds):
    """(mean, its standard error or None, per-realization density or None)."""
    if "realization" not in ds["density"].dims:
        return ds["density"], None, None
    if "density_quenched" not in ds:
        raise ValueError("a result with a 'realization' dimension needs 'density_quenched' "
                         "(montecarlo.results.combine_realizations adds it)")
    return ds["density_quenched"], ds.get("density_quenched_sem"), ds["density"]


def _density_label(ds) -> str:
    units = ds["density"].attrs.get("units", "1")
    if "realization" in ds["density"].dims:
        return f"density ν, mean of {ds.sizes['realization']} realizations [{units}]"
    return f"density ν [{units}]"


def _inverse_depth(ds, pick) -> float:
    """1 / (v_mean - v_min) of the curve, averaged over realizations."""
    if "v_min" in ds and "v_mean" in ds:
        return float((1.0 / pick(ds["v_mean"] - ds["v_min"])).mean())
    if "landscape_v_min" in ds.attrs and "landscape_v_mean" in ds.attrs:
        return 1.0 / (ds.attrs["landscape_v_mean"] - ds.attrs["landscape_v_min"])
    raise ValueError("log_law needs the landscape's statistics: attrs landscape_v_min and landscape_v_mean, "
                     "or variables v_min and v_mean (per realization); this result has neither")


def _draw_tapping(ds, ax, curve_dim, log_law, realizations):
    mean, sem, each = _density(ds)
    taps = ds["tap"].values[ds["tap"].values > 0]
    curves = [None] if curve_dim is None else list(ds[curve_dim].values)
    for i, value in enumerate(curves):
        def pick(da, value=value):
            return da.sel({curve_dim: value}) if value is not None and curve_dim in da.dims else da

        y = pick(mean).sel(tap=taps).values
        if value is not None:
            label = _value_label(ds, curve_dim, value)
        else:
            label = _value_label(ds, "temperature", float(ds["temperature"]))
        (line,) = ax.plot(taps, y, marker=".", label=label)
        color = line.get_color()
        if sem is not None:
            s = pick(sem).sel(tap=taps).values
            ax.fill_between(taps, y - s, y + s, color=color, alpha=0.25, lw=0,
                            label="± standard error" if i == len(curves) - 1 else None)
        if realizations and each is not None:
            for r in each["realization"].values:
                ax.plot(taps, pick(each).sel(realization=r, tap=taps).values, color=color, lw=0.5, alpha=0.5,
                        gid="realization")
        if log_law:
            temperature = float(pick(ds["temperature"]))
            slope = 4.0 / 3.0 * temperature * _inverse_depth(ds, pick)
            last = taps >= taps[-1] / 10.0
            offset = np.mean(y[last] - slope * np.log(taps[last]))  # = -slope ln t0
            line_y = slope * np.log(taps) + offset
            ax.plot(taps, np.where(line_y >= np.nanmin(y), line_y, np.nan), ls="--", lw=1.0, color=color,
                    gid="log_law", label=f"{LOG_LAW}, t0 fitted to the last decade" if i == len(curves) - 1 else None)
    ax.set_xscale("log")
    ax.set_xlabel(f"taps t [{ds['tap'].attrs.get('units', '1')}]")
    ax.set_ylabel(_density_label(ds))
    ax.grid(True, which="both", alpha=0.3)
    title = "tap amplitude" if curve_dim in (None, "temperature") else curve_dim
    ax.legend(title=title, fontsize=8)


def _groups(ds):
    """Sample indices of each ramp, keyed by its (cycle, branch) labels, in order of appearance."""
    names = [n for n in ("cycle", "branch") if n in ds.coords and "tap" in ds[n].dims]
    keys = list(zip(*(ds[n].values.tolist() for n in names))) if names else [()] * ds.sizes["tap"]
    groups = {}
    for i, key in enumerate(keys):
        groups.setdefault(key, []).append(i)
    return names, groups


def _ramp_style(ds, names, key, first):
    labels = dict(zip(names, key))
    cycle = int(labels.get("cycle", 1))
    style = {"color": f"C{(cycle - 1) % 10}", "ls": "--" if labels.get("branch") == "down" else "-",
             "marker": "o", "ms": 4, "lw": 2.2 if first else 1.2}
    if not names:  # one line through the stages
        along = ds["temperature"].values
        temperatures = [t for i, t in enumerate(along) if i == 0 or t != along[i - 1]]
        units = ds["temperature"].attrs.get("units", "")
        return {**style, "label": f"T = {' → '.join(f'{t:g}' for t in temperatures)} {units}"}
    words = ", ".join(f"{n} {v}" for n, v in labels.items())
    return {**style, "label": f"{words} ({'irreversible' if first else 'reversible'})"}


def _draw_ramp_against_temperature(ds, ax, realizations):
    mean, sem, each = _density(ds)
    temperature = ds["temperature"].values
    stage_keys = list(zip(*(ds[n].values.tolist() for n in _SAMPLE_LABELS
                            if n in ds.coords and "tap" in ds[n].dims), temperature.tolist()))
    ends = [i for i in range(len(stage_keys)) if i == len(stage_keys) - 1 or stage_keys[i] != stage_keys[i + 1]]
    names, groups = _groups(ds)
    previous = []
    for g, (key, members) in enumerate(groups.items()):
        idx = previous[-1:] + [i for i in members if i in ends]  # each ramp starts where the last ended
        previous = idx
        style = _ramp_style(ds, names, key, g == 0)
        y = mean.isel(tap=idx).values
        if sem is None:
            ax.plot(temperature[idx], y, **style)
        else:
            ax.errorbar(temperature[idx], y, yerr=sem.isel(tap=idx).values, capsize=2, **style)
        if realizations and each is not None:
            for r in each["realization"].values:
                ax.plot(temperature[idx], each.sel(realization=r).isel(tap=idx).values, color=style["color"],
                        ls=style["ls"], lw=0.5, alpha=0.5, gid="realization")
    ax.set_xlabel(f"temperature T (tap amplitude) [{ds['temperature'].attrs.get('units', '')}]")
    ax.set_ylabel(_density_label(ds))
    ax.grid(True, alpha=0.3)
    ax.legend(title="end of each temperature stage", fontsize=8)


def _draw_ramp_against_taps(ds, ax, realizations, log):
    mean, sem, each = _density(ds)
    taps = ds["tap"].values
    names, groups = _groups(ds)
    previous = []
    for g, (key, members) in enumerate(groups.items()):
        idx = previous[-1:] + [i for i in members if taps[i] > 0 or not log]  # from where the last ramp ended
        previous = idx
        style = _ramp_style(ds, names, key, g == 0)
        y = mean.isel(tap=idx).values
        ax.plot(taps[idx], y, **{**style, "marker": "."})
        if sem is not None:
            s = sem.isel(tap=idx).values
            ax.fill_between(taps[idx], y - s, y + s, color=style["color"], alpha=0.25, lw=0)
        if realizations and each is not None:
            for r in each["realization"].values:
                ax.plot(taps[idx], each.sel(realization=r).isel(tap=idx).values, color=style["color"],
                        lw=0.5, alpha=0.5, gid="realization")
    if log:
        ax.set_xscale("log")
    ax.set_xlabel(f"taps t [{ds['tap'].attrs.get('units', '1')}]")
    ax.set_ylabel(_density_label(ds))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)


_FIT_STYLES = ("-", "--", "-.", ":")


def plot_fit(data, result, ax=None, sigma=None):
    """The data with error bars and the fitted curves, with their residuals below.

    Works for the results of :func:`montecarlo.fit.knight`, :func:`~montecarlo.fit.kww`,
    :func:`~montecarlo.fit.loglinear`, :func:`~montecarlo.fit.fit_law` and
    :func:`~montecarlo.fit.model` (one ``fitted`` curve over the data's dims) and for a
    :func:`~montecarlo.fit.compare` table (one ``fitted`` curve per ``fit`` entry, told by
    the line style; a fit that did not converge says so in the legend). Curves of the
    data's other dimension (at most one, e.g. the tap amplitude) are told by colour. The
    fitted dimension (the result's attr ``dim``, else ``tap``) is on a log axis, so its
    points at 0 or below are left out.

    Parameters
    ----------
    data : xarray.DataArray
        The fitted data, over the fit's dimension and at most one other.
    result : xarray.Dataset
        The fit's result, with ``fitted``.
    ax : matplotlib.axes.Axes or pair of Axes, optional
        One Axes: the fit only; two: the fit and the residuals (data minus fitted). Left
        out, a new figure with both.
    sigma : float or xarray.DataArray, optional
        Standard errors of the data, drawn as error bars.

    Returns
    -------
    matplotlib.axes.Axes or numpy.ndarray of two Axes
        The fit's Axes, or the fit's and the residuals' Axes.

    Raises
    ------
    ValueError
        When ``data`` or ``result`` are not a fit's data and result, or the data have more
        than one dimension besides the fitted one.

    Examples
    --------
    >>> from montecarlo import datasets, fit
    >>> ds = datasets.load_knight()
    >>> table = fit.compare(ds.density, sigma=float(ds.noise_sd))
    >>> top, bottom = plot_fit(ds.density, table, sigma=float(ds.noise_sd))
    >>> top.get_legend() is not None
    True
    """
    import matplotlib.pyplot as plt

    if not isinstance(result, xr.Dataset) or "fitted" not in result:
        raise ValueError("result must be a fit's Dataset with 'fitted' (montecarlo.fit.knight, kww, loglinear, "
                         "fit_law, model or compare)")
    dim = result.attrs.get("dim", "tap")
    if not isinstance(data, xr.DataArray) or dim not in data.dims:
        raise ValueError(f"data must be an xarray.DataArray over the fitted dimension {dim!r}")
    fitted = result["fitted"]
    others = [d for d in data.dims if d != dim]
    if len(others) > 1:
        raise ValueError(f"plot_fit draws one curve dimension besides {dim!r}; data has {others}: select one first")
    extra = [d for d in fitted.dims if d not in data.dims and d != "fit"]
    if extra:
        raise ValueError(f"result's fitted curve has dimensions {extra} that data lacks")
    if ax is None:
        _, axes = plt.subplots(2, 1, figsize=(6.4, 5.6), sharex=True, height_ratios=(3, 1),
                               constrained_layout=True)
    else:
        axes = np.atleast_1d(np.asarray(ax, dtype=object)).ravel()
        if axes.size not in (1, 2):
            raise ValueError(f"ax must be one Axes or a pair (fit, residuals), got {axes.size}")
    top = axes[0]
    fits = list(result["fit"].values) if "fit" in fitted.dims else [None]
    name = result.attrs.get("law", "model" if result.attrs.get("function", "").endswith("model") else "fit")
    error = None if sigma is None else xr.zeros_like(data) + sigma
    curves = list(data[others[0]].values) if others else [None]
    for c, curve in enumerate(curves):
        def pick(da, curve=curve):
            return da.sel({others[0]: curve}) if curve is not None and others[0] in da.dims else da

        color = f"C{c % 10}"
        d = pick(data)
        keep = d[dim].values > 0
        top.errorbar(d[dim].values[keep], d.values[keep],
                     yerr=None if error is None else pick(error).values[keep], fmt="o", ms=3, color=color,
                     capsize=1.5, elinewidth=0.8, label=_value_label(data, others[0], curve) if others else "data")
        for j, entry in enumerate(fits):
            f = pick(fitted if entry is None else fitted.sel(fit=entry))
            positive = f[dim].values > 0
            t = f[dim].values[positive]
            label = None
            if c == 0:
                label = name if entry is None else str(entry)
                if entry is not None and "converged" in result and not bool(result["converged"].sel(fit=entry)):
                    label += " (not converged)"
            style = _FIT_STYLES[j % len(_FIT_STYLES)]
            top.plot(t, f.values[positive], ls=style, color=color, lw=1.2, label=label, gid="fitted")
            if axes.size == 2:
                axes[1].plot(t, d.sel({dim: t}).values - f.values[positive], ls=style, marker=".", ms=3,
                             color=color, lw=0.8)
    top.set_xscale("log")
    top.set_ylabel(f"{data.attrs.get('long_name', data.name or 'data')} [{data.attrs.get('units', '1')}]")
    top.grid(True, which="both", alpha=0.3)
    top.legend(fontsize=8, ncol=2)
    bottom = axes[-1]
    bottom.set_xlabel(f"{dim} [{data[dim].attrs.get('units', '1')}]" if dim in data.coords else dim)
    if axes.size == 2:
        axes[1].axhline(0.0, color="k", lw=0.8)
        axes[1].set_ylabel("data − fitted")
        axes[1].grid(True, which="both", alpha=0.3)
    return top if axes.size == 1 else axes
