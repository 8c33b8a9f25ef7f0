"""Peak memory of one solver pass against the budget's estimate (issue 17: one solve's memory).

    .venv/bin/python benchmarks/bench_pass_memory.py [--against REV]

Each case is one pass (``trackdeg.core.passes.solve_pass``, the unit the budget of
``trackdeg.core.budget`` bounds) in a fresh process of its own; printed: N, nh, M = 2 Nt + 1,
the final rule's frequency nodes K, the budget's memory estimate (``pass_cost``), the growth of
the process's peak RSS (VmHWM) during the pass, and its wall time. The cases are the kinds of
pass that dominate a network run's solver processes: a stiff, lightly damped group's harmonic
calibration at high nh (low-rank Woodbury, 6 differing supports), 14 differing supports
(class-pair integral) and a mostly degraded period (class-space core). ``--against REV`` runs
the same cases on the ``src/`` of git revision REV (extracted with ``git archive`` into a
temporary folder) in the same invocation and prints its peaks and wall times, the ratio of the
peaks and the largest relative difference of the E_i.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

STIFF = {
    "speed_kmh": 60, "rail": "54E1", "wheel": {"unsprung_mass_kg": 900, "static_load_kN": 100},
    "track": {"sleeper_spacing_m": 0.6, "sleeper_mass_kg": 142.5, "pad_stiffness_MN_per_m": 1000,
              "pad_damping_kNs_per_m": 10, "ballast_stiffness_MN_per_m": 200, "ballast_damping_kNs_per_m": 20},
}
#: (label, section, nh, speed [km/h])
CASES = [
    ("calibration, 6 differing, nh = 11", {"n1": 20, "n3": 30, "degraded": [0.25, 0.4, 0.3, 0.5, 0.6, 0.7]}, 11, 60.0),
    ("14 differing (class pairs), nh = 6",
     {"n1": 20, "n3": 30, "degraded": [0.3 + 0.02 * i for i in range(14)]}, 6, 60.0),
    ("40 of 46 differing (class space), nh = 6",
     {"n1": 3, "n3": 3, "degraded": [0.3 + 0.02 * i for i in range(40)]}, 6, 60.0),
]

PROBE = r"""
import json, sys, time, warnings
from pathlib import Path
warnings.simplefilter("ignore")
from trackdeg.io.case import load_case
from trackdeg.core import budget
from trackdeg.core.passes import solve_pass
from trackdeg.core.solution import SolverSettings

def hwm():
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1])
    return 0

c = load_case(sys.argv[1]); nh = int(sys.argv[2]); v = float(sys.argv[3]) / 3.6
tr = c.track
cost = budget.pass_cost(tr, nh, v)
Path("/proc/self/clear_refs").write_text("5")  # reset VmHWM to the current RSS
base = hwm()
t = time.perf_counter()
p = solve_pass(tr, c.wheel, v, nh, SolverSettings(harmonics=nh), with_uniform=True,
               max_panels=budget.node_budget(tr, nh))
dt = time.perf_counter() - t
print(json.dumps({"N": tr.n_supports, "M": 2 * p.nt + 1, "K": int(p.quad_theta.omega.size),
                  "estimate_mib": cost.memory / 2**20, "growth_mib": (hwm() - base) / 1024, "seconds": dt,
                  "energy_max": float(p.energy.max())}))
"""


def measure(src: Path, folder: Path) -> list[dict[str, float]]:
    """Every case on the package under ``src``, each in a fresh process."""
    env = {**os.environ, "PYTHONPATH": str(src), "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    out = []
    for i, (_, section, nh, kmh) in enumerate(CASES):
        case = folder / f"case-{i}.json"
        case.write_text(json.dumps({**STIFF, "section": section, "harmonics": nh}))
        done = subprocess.run([sys.executable, "-c", PROBE, str(case), str(nh), str(kmh)], env=env,
                              capture_output=True, text=True, check=True)
        out.append(json.loads(done.stdout.strip().splitlines()[-1]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--against", help="a git revision whose src/ to measure beside this checkout's")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        now = measure(REPO / "src", folder)
        old = None
        if args.against:
            tree = folder / "against"
            tree.mkdir()
            archive = subprocess.run(["git", "-C", str(REPO), "archive", args.against, "src"], capture_output=True,
                                     check=True).stdout
            subprocess.run(["tar", "-x", "-C", str(tree)], input=archive, check=True)
            old = measure(tree / "src", folder)
    print(f"{'case':44s} {'N':>4s} {'M':>5s} {'K':>5s} {'estimate':>9s} {'peak growth':>12s} {'wall':>7s}"
          + (f" {'peak at ' + args.against:>16s} {'wall':>7s} {'ratio':>6s} {'same E':>7s}" if old else ""))
    for i, (label, *_rest) in enumerate(CASES):
        r = now[i]
        line = (f"{label:44s} {r['N']:4d} {r['M']:5d} {r['K']:5d} {r['estimate_mib']:6.0f} MiB "
                f"{r['growth_mib']:8.0f} MiB {r['seconds']:6.2f}s")
        if old:
            o = old[i]
            same = abs(o["energy_max"] / r["energy_max"] - 1.0)
            line += (f" {o['growth_mib']:12.0f} MiB {o['seconds']:6.2f}s {r['growth_mib'] / o['growth_mib']:6.2f}"
                     f" {same:7.1e}")
        print(line)


if __name__ == "__main__":
    main()
