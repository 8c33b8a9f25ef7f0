"""``make demo``: the nominal Table 1 track with one hanging sleeper (r = 0.25) at 100 and
300 km/h. (The pipeline issue makes this the full ranking run on data/sample/.)"""

from __future__ import annotations

import time

from trackdeg.model import SolverSettings, solve_hotspot
from trackdeg.params import NOMINAL_SLEEPER_SPACING, NOMINAL_SUPPORT, RAIL_PROFILES, Wheel


def main() -> None:
    print("trackdeg demo: nominal track (Table 1), one degraded support r = 0.25, constant damping ratio")
    print(f"{'speed':>8} {'N1':>4} {'N3':>4} {'E_uniform':>10} {'RMS':>8} {'MDD':>8} {'at':>4} {'DD_deg':>8} {'time':>7}")
    for kmh in (100.0, 300.0):
        t0 = time.perf_counter()
        r = solve_hotspot(
            RAIL_PROFILES["54E1"], NOMINAL_SUPPORT, [0.25], Wheel(), kmh / 3.6,
            sleeper_spacing=NOMINAL_SLEEPER_SPACING, settings=SolverSettings(),
        )
        dt = time.perf_counter() - t0
        s = r.settings
        print(f"{kmh:6.0f}km/h {s['n1']:4d} {s['n3']:4d} {r.uniform_energy:9.3f}J {r.rms:7.3f}J {r.mdd:7.3f}J "
              f"{r.mdd_index:4d} {r.dd_degraded:7.3f}J {dt:6.2f}s  {'converged' if r.converged else 'NOT converged'}")


if __name__ == "__main__":
    main()
