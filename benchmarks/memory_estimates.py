"""Each engine's memory estimate against the peak that ``tracemalloc`` traces (numpy's
arrays and numba's, whose runtime allocates through Python's raw allocator).

    python benchmarks/memory_estimates.py

Prints one markdown row per engine, boundary and scene: three scenes where, in turn, the
landscape, the recorded positions and the two-time and occupation tables dominate.
"""

import tracemalloc

import landscape
import montecarlo
from montecarlo.engines import ENGINES

SCENES = [  # (n_sites, walkers, observables)
    (4 * 10**6, 10**4, ("density",)),
    (10**5, 10**6, ("density", "positions", "msd")),
    (10**4, 2 * 10**5, ("density", "two_time", "occupation")),
]


def traced_peak(scene, engine) -> int:
    tracemalloc.start()
    try:
        montecarlo.run(scene, engine=engine, progress=False)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def main():
    print("| engine | boundary | sites | walkers | observables | estimate | traced peak | estimate / peak |")
    print("|---|---|---:|---:|---|---:|---:|---:|")
    for boundary in ("reflecting", "periodic"):
        for n_sites, walkers, observables in SCENES:
            ls = landscape.sinai(n_sites, seed=2, boundary=boundary)
            for name, engine in ENGINES.items():
                obs = tuple(o for o in observables if o in engine.observables)
                taps = 10**6 if name == "rg" else 50
                scene = montecarlo.Scene(landscape=ls, walkers=walkers, observables=obs, samples=20, seed=1,
                                         protocol=montecarlo.Tapping(temperature=1.0, taps=taps))
                # compile first: numba's own allocations are not the run's
                montecarlo.run(scene.replace(landscape=landscape.sinai(100, seed=2, boundary=boundary), walkers=10),
                               engine=name)
                peak, estimate = traced_peak(scene, name), engine.memory(scene)
                print(f"| {name} | {boundary} | {n_sites:.0e} | {walkers:.0e} | {', '.join(obs)} | "
                      f"{estimate / 1e6:.1f} MB | {peak / 1e6:.1f} MB | {estimate / peak:.2f} |", flush=True)


if __name__ == "__main__":
    main()
