"""Write the users' journeys in notebooks/ as .ipynb files (source of truth: this script).

Run:  python scripts/make_notebooks.py
Each notebook reads the environment variable MESOCOMPACTION_QUICK: when set (as
in CI) the runs are small, so the notebooks execute in seconds.
"""

from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

HERE = Path(__file__).resolve().parents[1] / "notebooks"

COMPACTION = [
    new_markdown_cell(
        "# Slow compaction, memory effects and fits\n\n"
        "A user's journey through the model: a Sinai landscape, walkers tapped at several "
        "amplitudes, the density against taps, a sudden change of amplitude, an annealing "
        "ramp, and fits of the compaction laws to the curves and to experiment-like data."
    ),
    new_code_cell(
        "import os\n"
        "import matplotlib.pyplot as plt\n"
        "import landscape, montecarlo\n"
        "from montecarlo import datasets, fit\n\n"
        "QUICK = bool(os.environ.get('MESOCOMPACTION_QUICK'))\n"
        "WALKERS = 2_000 if QUICK else 20_000\n"
        "TAPS = 10_000 if QUICK else 1_000_000"
    ),
    new_markdown_cell("## A landscape and a scene\nThe walkers start uniformly (the loosest packing, ν ≈ 0)."),
    new_code_cell(
        "ls = landscape.sinai(20_000, step=1.0, seed=1)\n"
        "scene = montecarlo.Scene(landscape=ls, walkers=WALKERS, seed=7, samples=40,\n"
        "                         protocol=montecarlo.Tapping(temperature=1.0, taps=TAPS))\n"
        "ls"
    ),
    new_markdown_cell("## Compaction at three tap amplitudes\nA scan returns one Dataset over (temperature, tap)."),
    new_code_cell(
        "curves = montecarlo.scan(scene, temperature=[0.5, 1.0, 2.0], workers=1)\n"
        "montecarlo.plotting.plot_compaction(curves);\n"
        "curves.density.isel(tap=-1).to_series()"
    ),
    new_markdown_cell(
        "## No sampling noise: the exact engine\n"
        "Engine `'exact'` propagates the walkers' site distribution (the master equation): the "
        "ensemble curve itself, at a cost that does not grow with the taps, so 10^9 taps cost what "
        "10^3 do. `engine='auto'` runs it whenever only energy, density or occupation are asked."
    ),
    new_code_cell(
        "long = scene.replace(protocol=montecarlo.Tapping(temperature=1.0, taps=10**9), samples=60)\n"
        "exact = montecarlo.run(long, engine='exact')\n"
        "mc1 = curves.sel(temperature=1.0)\n"
        "fig, ax = plt.subplots()\n"
        "ax.plot(exact.tap[1:], exact.density[1:], label='exact (master equation)')\n"
        "ax.plot(mc1.tap[1:], mc1.density[1:], '.', label=f'metropolis, {WALKERS} walkers')\n"
        "ax.set(xscale='log', xlabel='taps', ylabel='density ν [1]', title='T = 1'); ax.legend()\n"
        "montecarlo.run(scene, engine='auto').attrs['engine_reason']"
    ),
    new_markdown_cell("## The log-linear law\nAt late times ν grows like (4/3) T ln t / (V_mean − V_min)."),
    new_code_cell(
        "late = curves.density.sel(tap=slice(100, None))\n"
        "slopes = fit.loglinear(late).value.sel(parameter='b')\n"
        "(slopes * (ls.v_mean - ls.v_min) / curves.temperature).to_series()  # -> 4/3 at long times"
    ),
    new_markdown_cell("## Memory: a sudden increase of amplitude\nThe density first falls, then compaction resumes faster."),
    new_code_cell(
        "jump = scene.replace(protocol=montecarlo.Jump(temperature_before=0.5, temperature_after=1.0,\n"
        "                                              taps_before=TAPS // 2, taps_after=TAPS // 2), samples=None)\n"
        "ds = montecarlo.run(jump)\n"
        "fig, ax = plt.subplots()\n"
        "ax.plot(ds.tap, ds.density, '.-')\n"
        "ax.axvline(TAPS // 2, color='k', lw=0.5)\n"
        "ax.set(xlabel='taps', ylabel='density ν [1]', title='jump from T = 0.5 to T = 1');"
    ),
    new_markdown_cell("## Annealing: an irreversible then a reversible branch"),
    new_code_cell(
        "small = landscape.sinai(16, seed=2)\n"
        "ramp = montecarlo.Annealing(temperatures=[1.0, 2.0, 4.0], taps_per_temperature=3000, cycles=2)\n"
        "ann = montecarlo.run(montecarlo.Scene(landscape=small, walkers=WALKERS, protocol=ramp, seed=3))\n"
        "ann[['density', 'temperature', 'cycle', 'branch']].to_dataframe()"
    ),
    new_markdown_cell("## Experiment-like data and Knight's law\nThe shipped series are synthetic (see their attrs)."),
    new_code_cell(
        "knight = datasets.load_knight()\n"
        "result = fit.knight(knight.density, sigma=knight.noise_sd)\n"
        "result.value.to_pandas()"
    ),
]

RG = [
    new_markdown_cell(
        "# Astronomically long compaction with the RG engine\n\n"
        "The real-space renormalisation puts every walker at the bottom of its valley at "
        "Γ = T ln(t/t0); its cost does not depend on t, so curves reach 10^18 taps. "
        "Here it is held against Metropolis where both can run."
    ),
    new_code_cell(
        "import os\n"
        "import numpy as np, matplotlib.pyplot as plt\n"
        "import landscape, montecarlo\n"
        "QUICK = bool(os.environ.get('MESOCOMPACTION_QUICK'))\n"
        "ls = landscape.sinai(10**5 if QUICK else 10**7, seed=4)\n"
        "scene = montecarlo.Scene(landscape=ls, walkers=2000, seed=1, samples=60,\n"
        "                         protocol=montecarlo.Tapping(temperature=1.0, taps=10**18))\n"
        "rg_curve = montecarlo.run(scene, engine='rg')\n"
        "mc = montecarlo.run(scene.replace(protocol=montecarlo.Tapping(temperature=1.0, taps=10**5), samples=30))\n"
        "fig, ax = plt.subplots()\n"
        "ax.plot(rg_curve.tap[1:], rg_curve.density[1:], label='rg')\n"
        "ax.plot(mc.tap[1:], mc.density[1:], '.', label='metropolis')\n"
        "ax.set(xscale='log', xlabel='taps', ylabel='density ν [1]'); ax.legend();"
    ),
]


def main():
    HERE.mkdir(exist_ok=True)
    for name, cells in (("compaction_journey", COMPACTION), ("rg_long_times", RG)):
        nb = new_notebook(cells=cells, metadata={"kernelspec": {"name": "python3", "display_name": "Python 3",
                                                                 "language": "python"}})
        nbformat.write(nb, HERE / f"{name}.ipynb")


if __name__ == "__main__":
    main()
