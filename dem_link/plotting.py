"""Figures of DEM histories and of their calibration (matplotlib, imported inside the functions,
Agg-safe).

- :func:`plot_history`: pressure and coordination of every cycle, and phi_J per cycle;
- :func:`plot_calibration`: a :func:`dem_link.calibrate` result, data against the calibrated
  model and KWW.
"""

from __future__ import annotations

import numpy as np

__all__ = ["plot_history", "plot_calibration"]


def plot_history(traces: dict, history, path=None):
    """Pressure p* and C* against phi for every cycle, and phi_J against the cycle.

    Parameters
    ----------
    traces : dict
        Mapping phi_max [1] -> trace Dataset (from :func:`dem_link.cyclic_history`).
    history : xarray.Dataset
        ``phi_J`` [1] over (``phi_max``,) ``cycle``.
    path : path or None
        Where to save the figure (PNG), or None.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib
    if path is not None:
        matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2), constrained_layout=True)
    cmap = plt.get_cmap("viridis")
    for a, tr in traces.items():
        cyc = tr["cycle"].values
        mmax = max(int(cyc.max()), 1)
        for m in np.unique(cyc[cyc > 0]):
            sel = cyc == m
            col = cmap((m - 1) / max(mmax - 1, 1))
            kw = dict(color=col, lw=0.8, label=f"M={m}" if a == list(traces)[0] else None)
            axes[0].plot(tr["phi"].values[sel], tr["p_star"].values[sel], **kw)
            axes[1].plot(tr["phi"].values[sel], tr["coordination"].values[sel], **kw)
    axes[0].set_yscale("log")
    axes[0].set_ylim(1e-6, None)
    axes[0].set_xlabel("volume fraction φ")
    axes[0].set_ylabel("p* = 2⟨r⟩p/k_n")
    axes[1].set_xlabel("volume fraction φ")
    axes[1].set_ylabel("C* (non-rattlers)")
    axes[1].axhline(6, color="k", ls=":", lw=0.8)
    axes[0].legend(fontsize=7, ncol=2)
    phij = history["phi_J"]
    if "phi_max" in phij.dims:
        for a in phij["phi_max"].values:
            axes[2].plot(phij["cycle"], phij.sel(phi_max=a), "o-", label=f"φ_max={a:g}")
    else:
        axes[2].plot(phij["cycle"], phij, "o-")
    axes[2].set_xlabel("cycle M")
    axes[2].set_ylabel("jamming point φ_J")
    axes[2].legend(fontsize=8)
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig


_CALIBRATION_NEEDS = ("phi_J", "model_fitted", "kww_fitted")


def plot_calibration(cal, ax=None, *, predictions=True, path=None):
    """phi_J against the cycle for every phi_max, with the calibrated model and KWW.

    Each amplitude has one colour: the data with error bars of ``phi_J_stderr`` (when the
    calibration had them), the model calibrated on all amplitudes at once (solid), KWW
    fitted to each (dashed) and, with ``predictions`` and a calibration that made them,
    the curves predicted for the amplitude from the others (model dotted, KWW
    dash-dotted). The title gives the AIC margin (KWW's minus the model's: positive when
    the model wins). Cycles are on a log axis, as compaction laws are.

    Parameters
    ----------
    cal : xarray.Dataset
        A result of :func:`dem_link.calibrate`.
    ax : matplotlib.axes.Axes, optional
        Where to draw; a new figure if left out.
    predictions : bool
        Draw the held-out predictions (``predicted``) when ``cal`` has them.
    path : path or None
        Where to save the figure (PNG), or None.

    Returns
    -------
    matplotlib.axes.Axes

    Raises
    ------
    ValueError
        If ``cal`` lacks the variables of a calibration.

    Examples
    --------
    >>> import dem_link
    >>> cal = dem_link.calibrate(dem_link.load_reference(), predict=False)  # doctest: +SKIP
    >>> ax = dem_link.plotting.plot_calibration(cal, path="calibration.png")  # doctest: +SKIP
    """
    import matplotlib
    if path is not None:
        matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    missing = [name for name in _CALIBRATION_NEEDS if name not in getattr(cal, "data_vars", ())]
    if missing:
        raise ValueError(f"plot_calibration needs a dem_link.calibrate result; missing {missing}")
    if ax is None:
        _, ax = plt.subplots(figsize=(6.8, 4.6), constrained_layout=True)
    cycles = cal["cycle"].values
    show_predicted = predictions and "predicted" in cal
    for i, amplitude in enumerate(cal["phi_max"].values):
        one = cal.sel(phi_max=amplitude)
        color = f"C{i % 10}"
        first = i == 0
        err = one["phi_J_stderr"].values if "phi_J_stderr" in cal else None
        ax.errorbar(cycles, one["phi_J"].values, yerr=err, fmt="o", ms=3, capsize=1.5, elinewidth=0.8,
                    color=color, label=f"φ_max = {amplitude:g}")
        ax.plot(cycles, one["model_fitted"].values, "-", color=color, lw=1.4, gid="model",
                label="model, calibrated on all" if first else None)
        ax.plot(cycles, one["kww_fitted"].values, "--", color=color, lw=1.0, gid="kww",
                label="KWW, fitted to each" if first else None)
        if show_predicted:
            ax.plot(cycles, one["predicted"].sel(fit="model").values, ":", color=color, lw=1.4,
                    gid="model_predicted", label="model, predicted from the others" if first else None)
            ax.plot(cycles, one["predicted"].sel(fit="kww").values, "-.", color=color, lw=1.0,
                    gid="kww_predicted", label="KWW, predicted from the others" if first else None)
    ax.set_xscale("log")
    ax.set_xlabel(f"cycle M [{cal['cycle'].attrs.get('units', '1')}]")
    ax.set_ylabel("jamming point φ_J [1]")
    if "aic_margin" in cal:
        ax.set_title(f"AIC margin (KWW − model) = {float(cal['aic_margin']):.1f}", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    if path is not None:
        ax.figure.savefig(path, dpi=120)
    return ax
