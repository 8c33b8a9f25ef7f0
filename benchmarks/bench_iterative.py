"""The contact force solved iteratively against theta(0) formed (trackdeg.core.passes, issue 14/17).

    .venv/bin/python benchmarks/bench_iterative.py [--repeat N]

One solver pass (``solve_pass``, nominal track, 54E1, hotspots of 1-10 degraded sleepers with
N1 = 7, N3 = 30) at nh = 2-10, each twice in the same process: with theta(0) formed and H
factorised (the path below the thresholds) and with the preconditioned GMRES solve of
``contact_force_iterative``; prints M, M r, both wall times (best of N), their ratio, the GMRES
iterations, the largest relative difference of the E_i and which path the default rule
(``solves_iteratively``) takes. The thresholds ``ITERATIVE_MIN_HARMONICS`` and
``ITERATIVE_MIN_WORK`` were set from this table. Asserts nothing.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

from trackdeg.core import passes
from trackdeg.core.params import NOMINAL_SUPPORT, RAIL_PROFILES, Wheel, hotspot_track
from trackdeg.core.solution import SolverSettings

CASES = [("1 sleeper", [0.25]), ("2 sleepers", [0.5, 0.5]), ("3 sleepers", [0.7, 0.3, 0.55]),
         ("6 sleepers", [0.25, 0.4, 0.3, 0.5, 0.6, 0.7]), ("10 sleepers", [0.3 + 0.04 * i for i in range(10)])]
POINTS = [(100.0, 2), (100.0, 4), (60.0, 6), (30.0, 10)]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    iterations: list[int | None] = []
    original = passes.contact_force_iterative

    def counted(*a, **k):  # type: ignore[no-untyped-def]
        out = original(*a, **k)
        iterations.append(None if out is None else out[2])
        return out

    passes.contact_force_iterative = counted
    defaults = (passes.ITERATIVE_MIN_HARMONICS, passes.ITERATIVE_MIN_WORK)
    print(f"{'case':12s} {'N':>3s} {'nh':>3s} {'M':>5s} {'M r':>6s} {'formed':>8s} {'iterative':>9s} {'ratio':>6s} "
          f"{'iters':>5s} {'max dE/E':>9s}  default")
    for label, ratios in CASES:
        track = hotspot_track(RAIL_PROFILES["54E1"], NOMINAL_SUPPORT, ratios, 7, 30)
        for kmh, nh in POINTS:
            walls, energies = [], []
            for on in (False, True):
                passes.ITERATIVE_MIN_HARMONICS, passes.ITERATIVE_MIN_WORK = (0, 0) if on else (10**9, 10**9)
                best = np.inf
                for _ in range(args.repeat):
                    t = time.perf_counter()
                    p = passes.solve_pass(track, Wheel(), kmh / 3.6, nh, SolverSettings(), with_uniform=True)
                    best = min(best, time.perf_counter() - t)
                walls.append(best)
                energies.append(p.energy)
            passes.ITERATIVE_MIN_HARMONICS, passes.ITERATIVE_MIN_WORK = defaults
            kern = passes.make_kernel(track, p.nt, kmh / 3.6, "structured")
            M, r = kern.M, len(ratios)
            diff = float(np.max(np.abs(energies[1] / energies[0] - 1.0)))
            print(f"{label:12s} {track.n_supports:3d} {nh:3d} {M:5d} {M * r:6d} {walls[0]:7.3f}s {walls[1]:8.3f}s "
                  f"{walls[1] / walls[0]:6.2f} {iterations[-1]!s:>5s} {diff:9.1e}  "
                  f"{'iterative' if passes.solves_iteratively(kern) else 'formed'}", flush=True)


if __name__ == "__main__":
    main()
