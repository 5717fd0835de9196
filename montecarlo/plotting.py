"""Figures of results (matplotlib, created on demand)."""

from __future__ import annotations

__all__ = ["plot_compaction"]


def plot_compaction(ds, ax=None):
    """Density against taps on a log axis, one labelled curve per temperature.

    Tap 0 (the initial state) cannot sit on a log axis and is left out.
    Returns the matplotlib Axes.
    """
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 4.2), constrained_layout=True)
    density = ds["density"].where(ds.tap > 0, drop=True)
    temperatures = density["temperature"].values.reshape(-1)
    curves = [density] if density["temperature"].ndim == 0 else [density.sel(temperature=t) for t in temperatures]
    for curve in curves:
        t = float(curve["temperature"])
        ax.plot(curve.tap, curve, marker=".", label=f"T = {t:g} {ds.temperature.attrs['units']}")
    ax.set_xscale("log")
    ax.set_xlabel(f"taps t [{ds.tap.attrs['units']}]")
    ax.set_ylabel(f"density ν [{ds.density.attrs['units']}]")
    ax.set_title("Slow compaction from a loose start")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(title="tap amplitude")
    return ax
