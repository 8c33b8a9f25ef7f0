"""The studies of Figs. 6-8 in [1] and their key numbers: the number of adjacent degraded
supports (Fig. 6), the subgrade stiffness (Fig. 7) and the parameters of Table 1 (Fig. 8).
Same form as :mod:`trackdeg.studies.figs_3_to_5` (Figs. 3-5).

References
----------
.. [1] M. Sadri, T. Lu, M. Steenbergen (2019). J. Sound Vib. 455, 203-220.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from trackdeg.core.params import NOMINAL_SUPPORT, RAIL_PROFILES, TABLE1, Wheel
from trackdeg.errors import ParameterError
from trackdeg.studies.analysis import first_peak, nearest, resonance_row, value_at
from trackdeg.studies.cases import (
    N3,
    NOMINAL_BALLAST_MN,
    Case,
    Resolution,
    Tables,
    resolution,
    run_cases,
    speed_cases,
    support_with_ballast,
    table1_rail,
)

# --------------------------------------------------------------------------------------
# Fig. 6: number of adjacent degraded supports
# --------------------------------------------------------------------------------------

#: Relative MDD growth below which one more degraded support counts as "no longer
#: significant" [-].
SATURATION_TOLERANCE = 0.05
#: "No longer significant" for the claim of §3.4 / conclusion iv: every MDD(n > 3) within
#: this fraction of MDD(3) [-].
CLAIM_TOLERANCE = 0.10


def degraded_count(res: str | Resolution = "full", *, jobs: int = 1, show_progress: bool = True) -> Tables:
    """Fig. 6 of [1]: 1..6 adjacent degraded supports, r = 0.25, over speed. The period is
    kept at N = N1 + 1 + N3 = 43 supports (N3 = 36 - N2) so that RMS averages the same length.

    Returns
    -------
    dict of pandas.DataFrame
        ``measures`` (n_degraded, speed_kmh, ...) and ``saturation`` (per speed: MDD(n) /
        MDD(1) for each n, and ``saturation_count``, the smallest n beyond which MDD changes
        by less than :data:`SATURATION_TOLERANCE` for every further n).
    """
    import pandas as pd

    r = resolution(res)
    cases = [c for n in r.degraded_counts
             for c in speed_cases(r.few_speeds_kmh, ratios=(0.25,) * n, n3=N3 + 1 - n,
                                  labels=(("n_degraded", n),))]
    measures = run_cases(cases, jobs=jobs, description="degraded-count", show_progress=show_progress,
                         max_harmonics=r.max_harmonics)
    rows = []
    counts = sorted(r.degraded_counts)
    for v in sorted(measures["speed_kmh"].unique()):
        mdd = np.array([value_at(measures, v, "mdd_J", n_degraded=n) for n in counts])
        row: dict[str, Any] = {"speed_kmh": v}
        for n, x in zip(counts, mdd, strict=True):
            row[f"mdd_{n}_over_1"] = x / mdd[0]
        row["saturation_count"] = saturation_count(counts, mdd)
        if 3 in counts and counts[-1] > 3:
            i3 = counts.index(3)
            row["mdd_max_over_3"] = float(mdd.max() / mdd[i3])
            # The paper's claim in one number: how far MDD moves beyond 3 degraded supports.
            row["mdd_dev_beyond_3"] = float(np.max(np.abs(mdd[i3 + 1:] / mdd[i3] - 1.0)))
        rows.append(row)
    return {"measures": measures, "saturation": pd.DataFrame(rows)}


def saturation_count(
    counts: Sequence[int], mdd: Sequence[float] | np.ndarray, tol: float = SATURATION_TOLERANCE
) -> int:
    """The smallest count n such that |MDD(m) / MDD(n) - 1| < ``tol`` for every m > n [-];
    the largest count if there is none."""
    values = np.asarray(mdd, dtype=float)
    for i, n in enumerate(counts):
        if np.all(np.abs(values[i + 1:] / values[i] - 1.0) < tol):
            return int(n)
    return int(counts[-1])


def key_count(t: Tables) -> dict[str, Any]:
    """The key numbers of :func:`degraded_count`: where the paper's saturation claim holds
    (speeds [km/h], share [-]), MDD(n)/MDD(1) at 140 and 300 km/h [-], the saturation count
    per speed and the largest end deviation [-]."""
    s, m = t["saturation"], t["measures"]
    beyond = s[s["saturation_count"] > 3]
    holds = s[s["mdd_dev_beyond_3"] < CLAIM_TOLERANCE]
    counts = sorted(m["n_degraded"].unique())
    at140 = np.isclose(s["speed_kmh"], nearest(s["speed_kmh"], 140))
    return {
        "claim_tolerance": CLAIM_TOLERANCE,
        "speeds_where_mdd_stays_within_tolerance_of_mdd3_kmh": holds["speed_kmh"].astype(float).tolist(),
        "share_of_speeds_claim_holds": float(len(holds) / len(s)),
        "max_mdd_dev_beyond_3": float(s["mdd_dev_beyond_3"].max()),
        "speed_of_max_mdd_dev_beyond_3_kmh": float(s.loc[s["mdd_dev_beyond_3"].idxmax(), "speed_kmh"]),
        "mdd_n_over_1_at_300": {str(n): float(s.iloc[-1][f"mdd_{n}_over_1"]) for n in counts},
        "mdd_n_over_1_at_140": {str(n): float(s.loc[at140, f"mdd_{n}_over_1"].iloc[0]) for n in counts},
        "saturation_tolerance": SATURATION_TOLERANCE,
        "saturation_count_by_speed": dict(zip(s["speed_kmh"].astype(float), s["saturation_count"].astype(int),
                                              strict=True)),
        "speeds_saturating_beyond_3_kmh": beyond["speed_kmh"].astype(float).tolist(),
        "max_mdd_max_over_3": float(s["mdd_max_over_3"].max()),
        "speed_of_max_mdd_max_over_3_kmh": float(s.loc[s["mdd_max_over_3"].idxmax(), "speed_kmh"]),
        "mdd_max_over_3_at_300": float(s.loc[np.isclose(s["speed_kmh"], s["speed_kmh"].max()), "mdd_max_over_3"]
                                       .iloc[0]),
        "max_end_deviation": float(m["end_deviation"].max()),
    }


# --------------------------------------------------------------------------------------
# Fig. 7: subgrade stiffness x stiffness ratio
# --------------------------------------------------------------------------------------

#: Damping-ratio factors of Fig. 7(d) [-] (c_b / k_b x factor, k_b nominal, r = 0.25).
DAMPING_RATIO_FACTORS = (1.0, 2.0, 4.0)


def subgrade(res: str | Resolution = "full", *, jobs: int = 1, show_progress: bool = True) -> Tables:
    """Fig. 7 of [1]: k_b over the resolution's range x r, RMS and MDD vs speed (constant
    damping ratio); (d) the damping ratio x1, x2, x4 at nominal k_b, r = 0.25.

    Returns
    -------
    dict of pandas.DataFrame
        ``measures`` (kb_MN, r, speed_kmh, ...), ``damping_ratio`` (factor, speed_kmh, ...)
        and ``resonance`` (kb_MN, resonances, first RMS and uniform-E peaks at r = 0.25).
    """
    import pandas as pd

    r = resolution(res)
    cases = [c for kb in r.ballast_stiffness_MN for ratio in r.ratios
             for c in speed_cases(r.few_speeds_kmh, ratios=(ratio,), nominal=support_with_ballast(kb, "constant_ratio"),
                                  labels=(("kb_MN", kb), ("r", ratio)))]
    measures = run_cases(cases, jobs=jobs, description="subgrade", show_progress=show_progress,
                         max_harmonics=r.max_harmonics)
    cases = [c for f in DAMPING_RATIO_FACTORS
             for c in speed_cases(r.peak_speeds_kmh, ratios=(0.25,),
                                  nominal=support_with_ballast(NOMINAL_BALLAST_MN, "constant_ratio",
                                                               ballast_damping=NOMINAL_SUPPORT.ballast_damping * f),
                                  labels=(("factor", f),))]
    damping = run_cases(cases, jobs=jobs, description="subgrade damping ratio", show_progress=show_progress,
                         max_harmonics=r.max_harmonics)
    rows = [resonance_row(support_with_ballast(kb, "constant_ratio"),
                          measures[(measures["kb_MN"] == kb) & (measures["r"] == min(r.ratios))], kb_MN=kb)
            for kb in r.ballast_stiffness_MN]
    return {"measures": measures, "damping_ratio": damping, "resonance": pd.DataFrame(rows)}


def key_subgrade(t: Tables) -> dict[str, Any]:
    """The key numbers of :func:`subgrade`: per r, where the softest subgrade degrades most
    (shares of speeds [-]); MDD softest / stiffest at 80, 140, 300 km/h [-]; the peaks per
    damping-ratio factor; the resonances and the largest end deviation [-]."""
    m = t["measures"]
    kbs = sorted(m["kb_MN"].unique())
    out: dict[str, Any] = {}
    per_r: dict[str, Any] = {}
    for ratio, g in m.groupby("r"):
        entry: dict[str, Any] = {}
        for col in ("mdd_J", "rms_J"):
            p = g.pivot_table(index="speed_kmh", columns="kb_MN", values=col)
            soft_gt_stiff = p[kbs[0]] > p[kbs[-1]]
            entry[col[:-2]] = {
                "share_of_speeds_softest_above_stiffest": float(soft_gt_stiff.mean()),
                "share_of_speeds_softest_is_highest": float((p.idxmax(axis=1) == kbs[0]).mean()),
                "share_of_speeds_decreasing_with_kb": float((p.diff(axis=1).iloc[:, 1:] < 0).all(axis=1).mean()),
                "speeds_softest_below_stiffest_kmh": [float(v) for v in p.index[~soft_gt_stiff]],
            }
        per_r[f"r={ratio:g}"] = entry
    out["by_ratio"] = per_r
    speeds = sorted(m["speed_kmh"].unique())
    soft_stiff = {}
    for v in (80.0, 140.0, 300.0):
        vv = nearest(speeds, v)
        soft_stiff[f"{vv:g}"] = {
            f"r={ratio:g}": value_at(m, vv, "mdd_J", kb_MN=kbs[0], r=ratio)
            / value_at(m, vv, "mdd_J", kb_MN=kbs[-1], r=ratio)
            for ratio in sorted(m["r"].unique())
        }
    out["mdd_softest_over_stiffest"] = soft_stiff
    out["kb_range_MN"] = [float(kbs[0]), float(kbs[-1])]
    d = t["damping_ratio"]
    dpk = {}
    for f in DAMPING_RATIO_FACTORS:
        s = d[d["factor"] == f]
        dpk[f"x{f:g}"] = {
            "uniform_peak": first_peak(s["speed_kmh"], s["uniform_energy_J"], min_prominence=0.0),
            "mdd_peak": first_peak(s["speed_kmh"], s["mdd_J"], min_prominence=0.0),
            "mean_mdd_J": float(s["mdd_J"].mean()),
            "mean_rms_J": float(s["rms_J"].mean()),
        }
    out["damping_ratio_peaks"] = dpk
    out["resonance"] = t["resonance"].round(1).to_dict(orient="records")
    out["max_end_deviation"] = float(max(m["end_deviation"].max(), d["end_deviation"].max()))
    return out


# --------------------------------------------------------------------------------------
# Fig. 8: all parameters of Table 1
# --------------------------------------------------------------------------------------

#: The parameters of Fig. 8 in [1] and their Table 1 key.
PARAMETERS: tuple[str, ...] = (
    "pad_stiffness", "unsprung_mass", "sleeper_mass", "pad_damping", "sleeper_spacing", "rail_profile",
)


def _parameter_cases(name: str, level: str, value: float | str, speeds: Iterable[float]) -> list[Case]:
    labels = (("parameter", name), ("level", level), ("value", str(value)))
    if name in ("pad_stiffness", "sleeper_mass", "pad_damping"):
        return speed_cases(speeds, nominal=replace(NOMINAL_SUPPORT, **{name: float(value)}), labels=labels)
    if name == "unsprung_mass":
        return speed_cases(speeds, wheel=Wheel(unsprung_mass=float(value)), labels=labels)
    if name == "sleeper_spacing":
        return speed_cases(speeds, sleeper_spacing=float(value), labels=labels)
    if name == "rail_profile":
        return speed_cases(speeds, rail=RAIL_PROFILES[str(value)], labels=labels)
    raise ParameterError("parameter", f"unknown {name!r}; valid: {', '.join(PARAMETERS)}")


def _levels(name: str) -> list[tuple[str, float | str]]:
    """(level, value) of parameter ``name`` in Table 1 of [1], lower first (SI units; the rail
    by profile name)."""
    if name == "rail_profile":
        return [("nominal", table1_rail("nominal").name), ("upper", table1_rail("upper").name)]
    p = TABLE1[name]
    out: list[tuple[str, float | str]] = [("nominal", p.nominal)]
    if p.lower is not None:
        out.insert(0, ("lower", p.lower))
    if p.upper is not None:
        out.append(("upper", p.upper))
    return out


def parameters(res: str | Resolution = "full", *, jobs: int = 1, show_progress: bool = True) -> Tables:
    """Fig. 8 of [1]: each parameter of Table 1 at its lower / nominal / upper value (the
    others nominal), r = 0.25, RMS and MDD vs speed.

    Returns
    -------
    dict of pandas.DataFrame
        ``measures`` (parameter, level, value [SI, as text], speed_kmh, ...).
    """
    r = resolution(res)
    cases = [c for name in PARAMETERS for level, value in _levels(name)
             for c in _parameter_cases(name, level, value, r.few_speeds_kmh)]
    return {"measures": run_cases(cases, jobs=jobs, description="parameters", show_progress=show_progress,
                         max_harmonics=r.max_harmonics)}


def key_parameters(t: Tables) -> dict[str, Any]:
    """The key numbers of :func:`parameters`: per parameter and level, MDD and RMS over the
    nominal track's at 80, 140, 300 km/h and their range [-]; 60E1 against 54E1 and the
    1000 MN/m pad against the 30 MN/m pad [-]; the largest end deviation [-] and its row."""
    m = t["measures"]
    speeds = sorted(m["speed_kmh"].unique())
    quoted = [nearest(speeds, v) for v in (80.0, 140.0, 300.0)]
    out: dict[str, Any] = {}
    for name in PARAMETERS:
        g = m[m["parameter"] == name]
        levels = [lv for lv in ("lower", "upper") if (g["level"] == lv).any()]
        entry: dict[str, Any] = {}
        for lv in levels:
            ratios_mdd = np.array([value_at(g, v, "mdd_J", level=lv) / value_at(g, v, "mdd_J", level="nominal")
                                   for v in speeds])
            ratios_rms = np.array([value_at(g, v, "rms_J", level=lv) / value_at(g, v, "rms_J", level="nominal")
                                   for v in speeds])
            entry[lv] = {
                "value": g.loc[g["level"] == lv, "value"].iloc[0],
                "mdd_over_nominal": {f"{v:g}": float(ratios_mdd[speeds.index(v)]) for v in quoted},
                "rms_over_nominal": {f"{v:g}": float(ratios_rms[speeds.index(v)]) for v in quoted},
                "mdd_over_nominal_min_max": [float(ratios_mdd.min()), float(ratios_mdd.max())],
                "rms_over_nominal_min_max": [float(ratios_rms.min()), float(ratios_rms.max())],
                "share_of_speeds_mdd_below_nominal": float((ratios_mdd < 1.0).mean()),
                "max_abs_mdd_change": float(np.max(np.abs(ratios_mdd - 1.0))),
                "speed_of_max_mdd_change_kmh": float(speeds[int(np.argmax(np.abs(ratios_mdd - 1.0)))]),
            }
        out[name] = entry
    top = f"{nearest(speeds, 300):g}"
    out["rail_60E1_mdd_change_at_300"] = out["rail_profile"]["upper"]["mdd_over_nominal"][top] - 1
    out["rail_60E1_rms_change_at_300"] = out["rail_profile"]["upper"]["rms_over_nominal"][top] - 1
    out["pad_1000_over_30_mdd"] = {
        f"{v:g}": value_at(m, v, "mdd_J", parameter="pad_stiffness", level="upper")
        / value_at(m, v, "mdd_J", parameter="pad_stiffness", level="lower") for v in speeds
    }
    out["pad_1000_over_30_rms"] = {
        f"{v:g}": value_at(m, v, "rms_J", parameter="pad_stiffness", level="upper")
        / value_at(m, v, "rms_J", parameter="pad_stiffness", level="lower") for v in speeds
    }
    out["max_end_deviation"] = float(m["end_deviation"].max())
    out["worst_end_deviation_row"] = m.loc[m["end_deviation"].idxmax(), ["parameter", "level", "speed_kmh"]].to_dict()
    return out
