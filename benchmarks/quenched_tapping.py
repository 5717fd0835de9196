"""Quenched tapping at experimental tap counts: engine "exact" by the rest chain against
tap by tap, and the squaring options that chose the method.

Scene: a Sinai landscape (reflecting, step 1, seed 1), T = 1, ``Tapping(quench=True)``
to 1e9 taps, 50 log-spaced samples, uniform start. For each case it times, after a
warm-up that compiles every kernel:

- "rest chain": ``montecarlo.run(scene, engine="exact")`` (the rest chain is what the
  engine picks; its estimate and error bound are printed too);
- "tap by tap": 200 taps of ``Propagator.quenched_taps`` timed, scaled to 1e9 taps;
- "dense BLAS": one dense squaring of the rest chain (n_rest x n_rest, numpy matmul;
  above 3000 rest sites one of 3000 scaled as n_rest^3), times the squarings 1e9 taps
  need;
- "sparse, no drop": the squarings with ``REST_CHAIN_DROP = 0`` (sparse until
  ``DENSE_FILL``), to show what the drop buys (left out above 1e4 sites or 4 steps
  per tap, where it runs for minutes).

The 1-min load average is read before and after each case (the machine is shared: a
load above the core count slows every figure).

Run:  python benchmarks/quenched_tapping.py [--cases 10000:1,100000:1,10000:4,10000:32]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numba
import numpy as np

import landscape
import montecarlo
from montecarlo import Scene, Tapping, exact
from montecarlo.engines import estimate_seconds
from montecarlo.exact import Propagator, RestChain

TAPS, TEMPERATURE = 10**9, 1.0


def _scene(n_sites, spt, taps=TAPS):
    return Scene(landscape=landscape.sinai(n_sites, seed=1), walkers=10_000, seed=1, observables=("density",),
                 protocol=Tapping(temperature=TEMPERATURE, taps=taps, steps_per_tap=spt, quench=True))


def _squarings(chain, spt):
    """Seconds of the rest chain's squarings (and one product) for 1e9 taps."""
    rest = RestChain(chain, spt)
    start = time.perf_counter()
    rest.advance(np.full(rest.rest.size, 1.0 / rest.rest.size), [TAPS - 1])
    return time.perf_counter() - start


def case(n_sites, spt):
    load = os.getloadavg()[0]
    scene = _scene(n_sites, spt)
    montecarlo.run(_scene(200, spt, taps=10**4), engine="exact")  # compile
    estimate = estimate_seconds(scene, "exact")
    start = time.perf_counter()
    ds = montecarlo.run(scene, engine="exact", progress=False)
    wall = time.perf_counter() - start
    chain = Propagator(scene.landscape, TEMPERATURE)
    n_rest = RestChain(chain, spt).rest.size
    p = np.full(n_sites, 1.0 / n_sites)
    chain.quenched_taps(p, 2, spt)
    start = time.perf_counter()
    chain.quenched_taps(p, 200, spt)
    tap_by_tap = (time.perf_counter() - start) / 200 * TAPS
    size = min(n_rest, 3000)  # beyond, scaled as size^3 (25000^2 floats are 5 GB)
    a = np.random.default_rng(0).random((size, size))
    start = time.perf_counter()
    a @ a
    dense = (time.perf_counter() - start) * (n_rest / size)**3 * ((TAPS - 1).bit_length() - 1)
    no_drop = None
    if n_sites <= 10_000 and spt <= 4:
        drop, exact.REST_CHAIN_DROP = exact.REST_CHAIN_DROP, 0.0
        try:
            no_drop = _squarings(chain, spt)
        finally:
            exact.REST_CHAIN_DROP = drop
    return dict(n_sites=n_sites, spt=spt, n_rest=n_rest, wall=wall, estimate=estimate, tap_by_tap=tap_by_tap,
                dense=dense, no_drop=no_drop, bound=ds.attrs["exact_rest_chain_bound"],
                load=max(load, os.getloadavg()[0]))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--cases", default="10000:1,100000:1,10000:4,10000:32",
                        help="comma-separated n_sites:steps_per_tap")
    args = parser.parse_args(argv)
    rows = [case(*map(int, c.split(":"))) for c in args.cases.split(",")]
    print(f"command: {' '.join([os.path.basename(sys.executable)] + sys.argv)}; numba threads: "
          f"{numba.get_num_threads()}; {TAPS:.0e} quenched taps at T = {TEMPERATURE:g}, 50 samples\n")
    print("| sites | steps/tap | rest sites | rest chain [s] | its estimate [s] | l1 bound | tap by tap [s] "
          "| dense BLAS squarings [s] | sparse, no drop [s] | 1-min load |")
    print("| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for r in rows:
        no_drop = "-" if r["no_drop"] is None else f"{r['no_drop']:.3g}"
        print(f"| {r['n_sites']} | {r['spt']} | {r['n_rest']} | {r['wall']:.3g} | {r['estimate']:.3g} "
              f"| {r['bound']:.1e} | {r['tap_by_tap']:.3g} | {r['dense']:.3g} | {no_drop} | {r['load']:.2f} |")


if __name__ == "__main__":
    main()
