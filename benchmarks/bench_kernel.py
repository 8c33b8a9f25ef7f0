"""Crossover of the two forms of the Woodbury part of the theta(0) integral (issue 6).

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_kernel.py [--nodes 330] [--repeat 15]

For periods of N = 33 and 60 supports with r of them differing from the reference, times
``StructuredKernel.integral`` on one batch of frequency nodes (best of --repeat, wall) in its
low-rank form (one (M x K r)(K r x M) product) and its class-pair form (K N^2 b^2 operations,
any r), and checks that they agree. ``StructuredKernel.LOW_RANK_MAX`` is chosen from this.
Prints the figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import functools
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from trackdeg.core.kernels import harmonic_count  # noqa: E402
from trackdeg.core.params import NOMINAL_SUPPORT, RAIL_PROFILES, Track  # noqa: E402
from trackdeg.core.structured_kernel import StructuredKernel  # noqa: E402
from trackdeg.pipeline.executors import tune_allocator  # noqa: E402


def best_ms(fn, repeat: int) -> float:  # noqa: ANN001
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nodes", type=int, default=330, help="frequency nodes K (a nominal solve has 330-400)")
    ap.add_argument("--repeat", type=int, default=15)
    args = ap.parse_args()
    tune_allocator()
    speed = 300 / 3.6
    print(f"K = {args.nodes} nodes, nh = 1; integral [ms]: low-rank | class-pair | max rel difference")
    for n in (33, 60):
        for r in (1, 2, 4, 6, 8, 10, 12, 16, 24, n):
            if r > n:
                continue
            rng = np.random.default_rng(r)
            supports = [NOMINAL_SUPPORT] * n
            for i in rng.choice(n, r, replace=False):
                supports[i] = NOMINAL_SUPPORT.with_ballast_ratio(float(rng.uniform(0.2, 0.9)))
            track = Track(RAIL_PROFILES["54E1"], 0.6, tuple(supports), NOMINAL_SUPPORT,
                          tuple(i for i in range(n) if supports[i] != NOMINAL_SUPPORT))
            kern = StructuredKernel(track, harmonic_count(n, 1), speed)
            if kern.class_space:  # the class-space core has no low-rank form
                continue
            omega = np.linspace(1.0, 3000.0, args.nodes)
            prep = kern.prepare(omega, omega / speed)
            weight = np.ones(args.nodes)
            out = {}
            for form, limit in (("low-rank", 10**6), ("class-pair", 0)):
                kern.LOW_RANK_MAX = limit
                run = functools.partial(kern.integral, prep, weight)
                out[form] = (best_ms(run, args.repeat), run())
            diff = np.max(np.abs(out["low-rank"][1] - out["class-pair"][1])) / np.max(np.abs(out["low-rank"][1]))
            print(f"N = {n:2d} r = {r:2d}: {out['low-rank'][0]:7.2f} | {out['class-pair'][0]:7.2f} | {diff:.1e}")
    print(f"LOW_RANK_MAX = {StructuredKernel.LOW_RANK_MAX}")


if __name__ == "__main__":
    main()
