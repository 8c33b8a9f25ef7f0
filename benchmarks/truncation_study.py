"""The validation of the harmonic truncation estimate (docs/MODEL.md, "Harmonic truncation").

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/truncation_study.py [--cache study.json]

11 tracks x 7 speeds; for each, raw passes at nh = 1..8 and 12 (quadrature tolerance 1e-6) and
the reference extrapolated by 1/Nt from nh = 8 and 12; the uniform tracks of each period's
nominal and stiffest supports at nh = 1..9 and their reference (1/Nt from 48 and 96). Then,
for several estimators (pair only; pair and uniform-track proxy with several safety factors),
how often a result would be called converged while its true error is above the tolerance, at
0.2, 0.35, 0.5 and 1 %, and the ratio estimate / true error. Prints figures; asserts nothing.
About 20 minutes on the development machine; ``--cache`` keeps the solves for a rerun.
"""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

import numpy as np

from trackdeg.core import SolverSettings, solve_pass
from trackdeg.core.harmonics import relative_change
from trackdeg.core.kernels import harmonic_count
from trackdeg.core.params import NOMINAL_SUPPORT, RAIL_PROFILES, Support, Track, Wheel, hotspot_track

R54, R60 = RAIL_PROFILES["54E1"], RAIL_PROFILES["60E1"]
SPEEDS = (30.0, 60.0, 100.0, 140.0, 200.0, 250.0, 300.0)
TOLERANCES = (0.002, 0.0035, 0.005, 0.01)


def sup(kp: float = 200e6, cp: float = 30e3, ms: float = 142.5, kb: float = 50e6, cb: float = 55e3) -> Support:
    return Support(kp, cp, ms, kb, cb)


OFF = sup(kp=120e6, cp=25e3, ms=180.0, kb=70e6, cb=80e3)
OFF_WHEEL = Wheel(unsprung_mass=1100.0, static_load=110e3)


def tracks() -> dict[str, tuple[Track, Wheel]]:
    rng = np.random.default_rng(3)
    measured = tuple(NOMINAL_SUPPORT.with_ballast_ratio(float(r)) for r in rng.lognormal(0, 0.3, 21))
    w = Wheel()
    return {
        "nominal r=0.25": (hotspot_track(R54, NOMINAL_SUPPORT, [0.25], 5, 17), w),
        "nominal 2 x 0.5": (hotspot_track(R54, NOMINAL_SUPPORT, [0.5, 0.5], 5, 17), w),
        "hanging sleeper": (hotspot_track(R54, NOMINAL_SUPPORT, [0.0], 5, 17), w),
        "kb 100, r=0.75, constant damping": (hotspot_track(R54, sup(kb=100e6), [0.75], 5, 17,
                                                           damping_model="constant"), w),
        "pads 1000, r=0.25": (hotspot_track(R54, sup(kp=1000e6), [0.25], 5, 17), w),
        "pads 30, r=0.25": (hotspot_track(R54, sup(kp=30e6), [0.25], 5, 17), w),
        "off-nominal [0.7, 0.3, 0.55]": (hotspot_track(R60, OFF, [0.7, 0.3, 0.55], 5, 17, 0.65), OFF_WHEEL),
        "measured (21)": (Track(R54, 0.6, measured, NOMINAL_SUPPORT, tuple(range(21))), w),
        "sleepers 50 kg, kb 60, r=0.4": (hotspot_track(R54, sup(ms=50.0, kb=60e6), [0.4], 5, 17), w),
        "uniform kb 200, constant damping": (Track(R54, 0.6, (sup(kb=200e6),)), w),
        "uniform nominal": (Track(R54, 0.6, (NOMINAL_SUPPORT,)), w),
    }


def study(cache: Path | None) -> dict:
    data: dict = json.loads(cache.read_text()) if cache and cache.exists() else {}
    fine = SolverSettings(quadrature_tolerance=1e-6)
    proxy = SolverSettings(quadrature_tolerance=1e-7)
    for name, (track, wheel) in tracks().items():
        for kmh in SPEEDS:
            key = f"{name} @ {kmh:g}"
            if key in data:
                continue
            v = kmh / 3.6
            rec: dict = {"N": track.n_supports}
            for nh in (1, 2, 3, 4, 5, 6, 7, 8, 12):
                rec[str(nh)] = solve_pass(track, wheel, v, nh, fine).energy.tolist()
            n8, n12 = harmonic_count(track.n_supports, 8), harmonic_count(track.n_supports, 12)
            e8, e12 = np.array(rec["8"]), np.array(rec["12"])
            rec["ref"] = (e12 + (e12 - e8) * n8 / (n12 - n8)).tolist()
            stiff = max(track.supports, key=lambda s: s.ballast_stiffness)
            stiffer = stiff.ballast_stiffness > track.reference.ballast_stiffness
            proxies = [track.reference] + ([stiff] if stiffer else [])
            rec["uniform"] = []
            for s in proxies:
                one = Track(track.rail, track.sleeper_spacing, (s,), s)
                e = {nh: float(solve_pass(one, wheel, v, nh, proxy).energy[0]) for nh in (*range(1, 10), 48, 96)}
                rec["uniform"].append({"E": {str(k): x for k, x in e.items()}, "ref": 2 * e[96] - e[48]})
            data[key] = rec
            if cache:
                cache.write_text(json.dumps(data))
            print(f"solved {key}", flush=True)
    return data


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cache", type=Path, default=None)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    data = study(args.cache)

    def u_err(rec: dict, nh: int) -> float:
        return max(abs(p["E"][str(nh)] / p["ref"] - 1) for p in rec["uniform"])

    def pair(rec: dict, nh: int, coarse: bool) -> float:
        N = rec["N"]
        nt, nt1 = harmonic_count(N, nh), harmonic_count(N, nh + 1)
        d = relative_change(np.array(rec[str(nh + 1)]), np.array(rec[str(nh)]))
        return d * (nt1 if coarse else nt) / (nt1 - nt)

    estimators = {
        "pair only, error of the finer, safety 2 (before issue 14)": lambda r, k: (2 * pair(r, k, False), k + 1),
        "pair only, error of the coarser, safety 1": lambda r, k: (pair(r, k, True), k),
        "pair + proxy at nh, safeties (1, 3)": lambda r, k: (max(pair(r, k, True), 3 * u_err(r, k)), k),
        "pair + proxy beyond nh + 1, safeties (1, 2)": lambda r, k: (max(pair(r, k, True), 2 * u_err(r, k + 1)), k),
        "pair + proxy beyond nh + 1, safeties (1, 3) [chosen]": lambda r, k: (max(pair(r, k, True),
                                                                                  3 * u_err(r, k + 1)), k),
    }
    hotspots = {k: r for k, r in data.items() if not k.startswith("uniform")}
    print(f"{len(hotspots)} hotspot cases x nh = 1..6 = {6 * len(hotspots)} results (uniform tracks are checked "
          "against their own series, exactly)")
    for label, est in estimators.items():
        wrong = {t: 0 for t in TOLERANCES}
        ratios = []
        for rec in hotspots.values():
            ref = np.array(rec["ref"])
            for k in range(1, 7):
                e, reported = est(rec, k)
                true = relative_change(np.array(rec[str(reported)]), ref)
                for t in TOLERANCES:
                    wrong[t] += int(e <= t < true)
                if true > 1e-3:
                    ratios.append(e / true)
        r = np.array(ratios)
        print(f"{label}: wrongly converged at {' / '.join(f'{100 * t:g} %' for t in TOLERANCES)}: "
              f"{' / '.join(str(wrong[t]) for t in TOLERANCES)}; estimate / true error (true > 0.1 %): median "
              f"{np.median(r):.2f}, min {r.min():.2f}, below the truth {int((r < 1).sum())} of {r.size}")


if __name__ == "__main__":
    main()
