"""Figures of DEM histories (matplotlib, Agg-safe)."""

from __future__ import annotations

import numpy as np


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
