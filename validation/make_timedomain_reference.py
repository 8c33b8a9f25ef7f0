"""Regenerate ``validation/data/timedomain_reference.json`` with the time-domain FE model.

The reference case of the validation: the nominal track of Table 1 in [1] (54E1 rail) with one
support at r = 0.25 (constant damping ratio; N1 = 7, N3 = 25, N = 33), the nominal wheel, at
100 and 300 km/h. Each speed is run with a coarse (4 elements per bay) and a fine (8 elements
per bay) mesh and, as a time-step check, with the coarse mesh at half the default time step.
The uniform nominal track is run too, for the disturbance ratio E_i / E_uniform.

Written per speed: the energies per support [J] of both meshes, the relative mesh difference
per support (coarse / fine - 1), the time-step difference, the settings used and the wall time.
The fine-mesh energies are the reference values for the frequency-domain solver.

Usage::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python validation/make_timedomain_reference.py

References
----------
.. [1] M. Sadri, T. Lu, M. Steenbergen (2019). J. Sound Vib. 455, 203-220.
   https://doi.org/10.1016/j.jsv.2019.05.006
"""

from __future__ import annotations

import json
import platform
import time
from dataclasses import asdict
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import scipy
from threadpoolctl import threadpool_limits

import trackdeg
from trackdeg import NOMINAL_SUPPORT, RAIL_PROFILES, Track, Wheel, hotspot_track
from trackdeg.core.indicators import indicators
from trackdeg.core.timedomain import TimeDomainResult, simulate_passage
from trackdeg.units import kmh_to_m_per_s

OUT = Path(__file__).resolve().parent / "data" / "timedomain_reference.json"
SPEEDS_KMH = (100.0, 300.0)
COARSE, FINE = 4, 8  # elements per bay
RATIO = 0.25
N1, N3 = 7, 25


def _run(track: Track, wheel: Wheel, speed: float, **kwargs: Any) -> tuple[TimeDomainResult, float]:
    t0 = time.perf_counter()
    result = simulate_passage(track, wheel, speed, **kwargs)
    return result, time.perf_counter() - t0


def _settings(result: TimeDomainResult, wall: float) -> dict[str, Any]:
    return {
        "elements_per_bay": result.elements_per_bay,
        "dt_s": result.dt,
        "periods": result.periods,
        "evaluated_period": result.evaluated_period,
        "n_time_steps": len(result.time) - 1,
        "wall_time_s": round(wall, 3),
    }


def main() -> None:
    rail = RAIL_PROFILES["54E1"]
    wheel = Wheel()
    track = hotspot_track(rail, NOMINAL_SUPPORT, [RATIO], n1=N1, n3=N3)
    uniform = track.uniform(5)
    cases = []
    for v_kmh in SPEEDS_KMH:
        speed = kmh_to_m_per_s(v_kmh)
        fine, t_fine = _run(track, wheel, speed, elements_per_bay=FINE)
        coarse, t_coarse = _run(track, wheel, speed, elements_per_bay=COARSE)
        half_dt, t_half = _run(track, wheel, speed, elements_per_bay=COARSE, dt=coarse.dt / 2)
        uni, t_uni = _run(uniform, wheel, speed, elements_per_bay=FINE)
        mesh_diff = coarse.energy / fine.energy - 1.0
        dt_diff = coarse.energy / half_dt.energy - 1.0
        e_uniform = float(np.mean(uni.energy))
        _, mdd_fine, mdd_index_fine, rms_fine, _ = indicators(fine.energy)  # Eqs. 43-45 in [1]
        cases.append(
            {
                "speed_kmh": v_kmh,
                "speed_m_s": speed,
                "energy_fine_J": fine.energy.tolist(),
                "energy_coarse_J": coarse.energy.tolist(),
                "mesh_difference_rel": mesh_diff.tolist(),
                "max_abs_mesh_difference_rel": float(np.max(np.abs(mesh_diff))),
                "time_step_difference_rel": dt_diff.tolist(),
                "max_abs_time_step_difference_rel": float(np.max(np.abs(dt_diff))),
                "uniform_energy_J": e_uniform,
                "uniform_energy_spread_rel": float(np.ptp(uni.energy) / e_uniform),
                "energy_ratio_to_uniform_fine": (fine.energy / e_uniform).tolist(),
                "rms_fine_J": rms_fine,
                "max_abs_dd_fine_J": mdd_fine,
                "argmax_abs_dd_fine": mdd_index_fine,
                "contact_force_mean_N": float(np.mean(fine.contact_force)),
                "fine": _settings(fine, t_fine),
                "coarse": _settings(coarse, t_coarse),
                "coarse_half_dt": _settings(half_dt, t_half),
                "uniform_fine": _settings(uni, t_uni),
            }
        )
    payload = {
        "description": (
            "Time-domain FE reference (trackdeg.core.timedomain): energy dissipated in each ballast "
            "damper during one wheel passage, per support of one period, nominal Table-1 "
            "track with one support at r = 0.25 (constant damping ratio)"
        ),
        "generated_by": "validation/make_timedomain_reference.py",
        "generated_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "versions": {
            "trackdeg": trackdeg.__version__,
            "numpy": np.__version__,
            "scipy": scipy.__version__,
            "python": platform.python_version(),
        },
        "machine": platform.machine(),
        "track": {
            "rail": asdict(rail),
            "sleeper_spacing_m": track.sleeper_spacing,
            "nominal_support": asdict(NOMINAL_SUPPORT),
            "ratio_r": RATIO,
            "damping_model": "constant_ratio",
            "n1": N1,
            "n3": N3,
            "n_supports": track.n_supports,
            "degraded": list(track.degraded),
        },
        "wheel": {
            "unsprung_mass_kg": wheel.unsprung_mass,
            "static_load_N": wheel.static_load,
            "contact_stiffness_N_m": wheel.contact_stiffness,
        },
        "cases": cases,
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(payload, indent=2) + "\n")
    for case in cases:
        print(
            f"{case['speed_kmh']:5.0f} km/h: E_uniform = {case['uniform_energy_J']:.4f} J, "
            f"max E = {max(case['energy_fine_J']):.4f} J, "
            f"max |mesh diff| = {case['max_abs_mesh_difference_rel']:.2e}, "
            f"max |dt diff| = {case['max_abs_time_step_difference_rel']:.2e}, "
            f"wall fine/coarse = {case['fine']['wall_time_s']:.1f}/"
            f"{case['coarse']['wall_time_s']:.1f} s"
        )
    print(f"wrote {OUT}")


if __name__ == "__main__":
    with threadpool_limits(limits=1):
        main()
