"""Print a SHA-256 digest of every variable of a fixed set of runs (every engine, protocol,
boundary, quench, realizations, a scan and a DEM cycle), one line each.

Refactors that must keep results bit-identical are checked by running this before and
after and comparing the outputs (``diff``)::

    python scripts/result_digests.py > before.txt   # on the old commit
    python scripts/result_digests.py > after.txt
    diff before.txt after.txt
"""

import hashlib
import sys

import numpy as np

import landscape
import montecarlo


def digest(values) -> str:
    return hashlib.sha256(np.ascontiguousarray(values).tobytes()).hexdigest()[:16]


def show(label, ds):
    for name in sorted(ds.data_vars):
        print(f"{label:48s} {name:22s} {digest(ds[name].values)}")
    sys.stdout.flush()


def main():
    all_obs = ("density", "energy", "positions", "msd", "mad", "two_time", "occupation")
    for boundary in ("reflecting", "periodic"):
        ls = landscape.sinai(300, step=1.0, boundary=boundary, seed=5)
        for quench in (False, True):
            proto = montecarlo.Tapping(temperature=0.7, taps=300, steps_per_tap=3, quench=quench)
            for engine in ("metropolis", "rejection_free"):
                scene = montecarlo.Scene(landscape=ls, walkers=1000, protocol=proto, observables=all_obs,
                                         samples=12, seed=11)
                show(f"{engine} {boundary} quench={quench}", montecarlo.run(scene, engine=engine))
            scene = montecarlo.Scene(landscape=ls, walkers=1000, protocol=proto,
                                     observables=("density", "energy", "occupation"), samples=12, seed=11)
            show(f"exact {boundary} quench={quench}", montecarlo.run(scene, engine="exact"))
        scene = montecarlo.Scene(landscape=ls, walkers=1000,
                                 protocol=montecarlo.Tapping(temperature=0.7, taps=10**6),
                                 observables=("density", "energy", "msd"), samples=12, seed=11)
        show(f"rg {boundary}", montecarlo.run(scene, engine="rg"))
    ls = landscape.sinai(200, seed=2)
    for proto in (montecarlo.Annealing(temperatures=[0.3, 0.6, 1.2], taps_per_temperature=50, cycles=2),
                  montecarlo.Jump(temperature_before=0.4, temperature_after=1.0, taps_before=100, taps_after=100),
                  montecarlo.Schedule(stages=[(1.0, 40), (0.5, 60)], steps_per_tap=2)):
        for engine in ("metropolis", "rejection_free", "exact"):
            scene = montecarlo.Scene(landscape=ls, walkers=500, protocol=proto, seed=3)
            show(f"{engine} {type(proto).__name__}", montecarlo.run(scene, engine=engine))
    recipe = landscape.Recipe(generator="sinai", params={"n_sites": 200})
    scene = montecarlo.Scene(landscape=recipe, walkers=300, protocol=montecarlo.Tapping(temperature=1.0, taps=100),
                             realizations=3, samples=8, seed=4)
    show("metropolis realizations", montecarlo.run(scene))
    base = montecarlo.Scene(landscape=ls, walkers=300, protocol=montecarlo.Tapping(temperature=1.0, taps=100),
                            samples=8, seed=4)
    show("scan temperature", montecarlo.scan(base, temperature=[0.5, 1.0], workers=1, progress=False))

    import dem_link

    packing = dem_link.random_packing(n_spheres=64, phi=0.45, seed=1)
    result = dem_link.run(packing, dem_link.CyclicCompression(phi_min=0.55, phi_max=0.68, cycles=1,
                                                              strain_rate=2e3), progress=False)
    show("dem cyclic compression", result.trace)


if __name__ == "__main__":
    main()
