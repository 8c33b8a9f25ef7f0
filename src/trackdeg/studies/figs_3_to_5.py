"""The studies of Figs. 3-5 in [1] and their key numbers: convergence (Fig. 3), the damping
benchmark (Fig. 4) and the stiffness ratio (Fig. 5). Figs. 6-8 are in
:mod:`trackdeg.studies.figs_6_to_8`, Figs. 9-10 in :mod:`trackdeg.studies.chart`.

Each study is a pure function ``<study>(resolution, jobs=..., show_progress=...)`` that returns
a dict of tidy :class:`pandas.DataFrame` (one row per solve, columns with their units in the
name: ``speed_kmh``, ``mdd_J``, ...); ``key_<study>(tables)`` reduces them to the numbers
quoted in docs/REPRODUCTION.md.

References
----------
.. [1] M. Sadri, T. Lu, M. Steenbergen (2019). Railway track degradation: the contribution
   of a spatially variant support stiffness - local variation. J. Sound Vib. 455, 203-220.
   https://doi.org/10.1016/j.jsv.2019.05.006
"""

from __future__ import annotations

import math
import warnings
from dataclasses import replace
from typing import Any

import numpy as np

from trackdeg.core.calibration import calibrate_section_lengths
from trackdeg.core.params import NOMINAL_SLEEPER_SPACING, NOMINAL_SUPPORT, Wheel, hotspot_track
from trackdeg.core.solution import SolverSettings
from trackdeg.core.solver import solve
from trackdeg.errors import ConvergenceWarning
from trackdeg.studies.analysis import first_peak, linearity, nearest, resonance_row, value_at
from trackdeg.studies.cases import (
    N1,
    N3,
    NOMINAL_RAIL,
    Case,
    Resolution,
    Tables,
    count_not_converged,
    resolution,
    run_cases,
    speed_cases,
    support_with_ballast,
)
from trackdeg.units import kmh_to_m_per_s

# --------------------------------------------------------------------------------------
# Fig. 3: convergence
# --------------------------------------------------------------------------------------

#: Speed of the convergence study, Fig. 3 in [1] [km/h].
CONVERGENCE_SPEED_KMH = 300.0


def convergence(res: str | Resolution = "full", *, jobs: int = 1, show_progress: bool = True) -> Tables:
    """Fig. 3 of [1]: E_i along the supports at 300 km/h, r = 0.25, nominal track, for
    increasing N1/N3 (nh = 1) and increasing nh (N1 = 7, N3 = 35), with the uniform track;
    the automatically chosen settings (calibrated N1/N3, the solver's automatic nh) are
    added as variants of their own.

    This study pins nh = 1, 2, 4, 8 on purpose: it studies the harmonic truncation (every
    other study uses the solver's automatic, checked choice, :data:`~trackdeg.studies.cases.
    HARMONICS`). Its pinned rows are checked all the same (``converged``, ``error_estimate``):
    nh = 1 is flagged at 300 km/h (estimate 0.55 % > 0.5 %) although within 0.4 % of nh = 8.

    Returns
    -------
    dict of pandas.DataFrame
        ``energy``: variant, n1, n3, nh, support, offset (support - N1), energy_J,
        uniform_energy_J. ``variants``: one row per variant with its indicators,
        end_deviation and ``max_change`` = max over common offsets of |E - E_ref| / E_uniform
        against the largest N1/N3 (lengths) or the largest nh (harmonics) [-]. ``chosen``:
        N1/N3 from :func:`trackdeg.core.calibration.calibrate_section_lengths` at 300 km/h and the
        nh the solver's automatic choice settles on; the fixed N1/N3 of the studies.
    """
    import pandas as pd

    r = resolution(res)
    speed = CONVERGENCE_SPEED_KMH
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        c1, c3 = calibrate_section_lengths(NOMINAL_RAIL, NOMINAL_SUPPORT, (0.25,), Wheel(), kmh_to_m_per_s(speed),
                                           sleeper_spacing=NOMINAL_SLEEPER_SPACING)
        auto = solve(hotspot_track(NOMINAL_RAIL, NOMINAL_SUPPORT, (0.25,), N1, N3), Wheel(), kmh_to_m_per_s(speed),
                     SolverSettings(histories=False))
    auto_nh = int(auto.settings["sleeper_harmonics"])
    lengths = [(n1, n3, "") for n1, n3 in r.convergence_lengths]
    if (c1, c3) not in r.convergence_lengths:
        lengths.append((c1, c3, " (calibrated)"))
    harmonics = [(nh, "") for nh in r.convergence_harmonics]
    if auto_nh not in r.convergence_harmonics:
        harmonics.append((auto_nh, " (automatic)"))
    auto_case = Case(speed, keep_energy=True, extend=False, max_harmonics=SolverSettings().max_harmonics,
                     labels=(("variant", f"N1={N1}, N3={N3}, automatic nh (the studies' setting)"),
                             ("family", "automatic"), ("n1", N1), ("n3", N3), ("nh", 0)))
    cases = [
        Case(speed, n1=n1, n3=n3, harmonics=1, keep_energy=True, extend=False,
             labels=(("variant", f"N1={n1}, N3={n3}, nh=1{tag}"), ("family", "lengths"), ("n1", n1), ("n3", n3),
                     ("nh", 1)))
        for n1, n3, tag in lengths
    ] + [
        Case(speed, harmonics=nh, keep_energy=True, extend=False,
             labels=(("variant", f"N1={N1}, N3={N3}, nh={nh}{tag}"), ("family", "harmonics"), ("n1", N1),
                     ("n3", N3), ("nh", nh)))
        for nh, tag in harmonics
    ] + [auto_case]
    variants = run_cases(cases, jobs=jobs, description="convergence", show_progress=show_progress, family=None)
    variants["nh"] = variants["sleeper_harmonics"].where(variants["family"] == "automatic", variants["nh"])
    rows = []
    for _, v in variants.iterrows():
        for i, e in enumerate(v["energy_J"]):
            rows.append({"variant": v["variant"], "family": v["family"], "n1": v["n1"], "n3": v["n3"],
                         "nh": v["nh"], "support": i, "offset": i - v["n1"], "energy_J": e,
                         "uniform_energy_J": v["uniform_energy_J"]})
    energy = pd.DataFrame(rows)
    changes = []
    for _, v in variants.iterrows():
        # the automatic variant against the largest pinned nh
        fam = energy[energy["family"] == ("harmonics" if v["family"] == "automatic" else v["family"])]
        if v["family"] == "automatic":
            fam = pd.concat([fam, energy[energy["variant"] == v["variant"]]])
        ref_variant = fam[fam["family"] != "automatic"].sort_values(["n3", "n1", "nh"]).iloc[-1]["variant"]
        ref = fam[fam["variant"] == ref_variant].set_index("offset")["energy_J"]
        mine = fam[fam["variant"] == v["variant"]].set_index("offset")["energy_J"]
        common = mine.index.intersection(ref.index)
        changes.append(float(np.max(np.abs(mine[common] - ref[common])) / v["uniform_energy_J"]))
    variants = variants.drop(columns="energy_J").assign(max_change=changes)
    chosen = pd.DataFrame([
        {"setting": "calibrated_n1", "value": c1}, {"setting": "calibrated_n3", "value": c3},
        {"setting": "auto_nh", "value": auto_nh},
        {"setting": "study_n1", "value": N1}, {"setting": "study_n3", "value": N3},
        {"setting": "study_nh", "value": int(variants.loc[variants["family"] == "automatic", "nh"].iloc[0])},
    ])
    return {"energy": energy, "variants": variants, "chosen": chosen}


def key_convergence(t: Tables) -> dict[str, Any]:
    """The key numbers of :func:`convergence`: the chosen settings, the end criterion of the
    studies' N1/N3 [-], nh = 1 and the automatic nh against the largest nh [-], MDD [J], end
    deviation [-] and error estimate [-] per variant."""
    v, ch = t["variants"], t["chosen"].set_index("setting")["value"]
    study = v[(v["n1"] == N1) & (v["n3"] == N3)]
    harm = v[v["family"] == "harmonics"]
    nh1 = harm[harm["nh"] == 1].iloc[0]
    auto = v[v["family"] == "automatic"].iloc[0]
    return {
        "speed_kmh": CONVERGENCE_SPEED_KMH,
        "calibrated_n1": int(ch["calibrated_n1"]),
        "calibrated_n3": int(ch["calibrated_n3"]),
        "auto_nh": int(ch["auto_nh"]),
        "study_n1": N1,
        "study_n3": N3,
        "study_end_deviation": float(study["end_deviation"].min()),
        "nh1_max_change_vs_max_nh": float(nh1["max_change"]),
        "nh1_error_estimate": float(nh1["error_estimate"]),
        "nh1_converged": bool(nh1["converged"]),
        "auto_max_change_vs_max_nh": float(auto["max_change"]),
        "auto_error_estimate": float(auto["error_estimate"]),
        "auto_mdd_J": float(auto["mdd_J"]),
        "max_nh": int(harm["nh"].max()),
        "mdd_J_by_variant": dict(zip(v["variant"], v["mdd_J"].round(4), strict=True)),
        "end_deviation_by_variant": dict(zip(v["variant"], v["end_deviation"].round(5), strict=True)),
        "error_estimate_by_variant": dict(zip(v["variant"], v["error_estimate"].round(5), strict=True)),
    }


# --------------------------------------------------------------------------------------
# Fig. 4: damping benchmark (constant ballast damping)
# --------------------------------------------------------------------------------------

#: Ballast damping factors of Fig. 4(f) [-] and their k_b [MN/m].
DAMPING_FACTORS = (1.0, 2.0, 4.0)
DAMPING_FACTOR_KB_MN = 100.0


def damping_benchmark(res: str | Resolution = "full", *, jobs: int = 1, show_progress: bool = True) -> Tables:
    """Fig. 4 of [1], constant ballast damping c_b = 55 kN s/m: uniform track and one
    degraded support (r = 0.75) over k_b and speed, all four measures; MDD at
    k_b = 100 MN/m with c_b x1, x2, x4 (nominal and degraded supports alike).

    Fig. 4(a), the uniform track, is solved on the uniform track itself (``uniform``: a
    one-support period, cheap at any nh) with the solver's full automatic range
    (``Resolution.uniform_max_harmonics``, default 24): a stiff subgrade with constant damping needs nh = 9 at its
    resonance (k_b = 200 MN/m, 135 km/h) for 0.5 %; the hotspot rows stop at the studies' cap.

    Returns
    -------
    dict of pandas.DataFrame
        ``measures`` (kb_MN, speed_kmh, ...), ``damping`` (factor, speed_kmh, ...),
        ``uniform`` (kb_MN, speed_kmh, uniform_energy_J, converged, ...) and ``resonance``
        (kb_MN, resonances and the first peak of each curve; the uniform-E peak from
        ``uniform``).
    """
    import pandas as pd

    r = resolution(res)
    cases = [
        c for kb in r.ballast_stiffness_MN
        for c in speed_cases(r.speeds_kmh, ratios=(0.75,), nominal=support_with_ballast(kb, "constant"),
                             damping_model="constant", labels=(("kb_MN", kb),))
    ]
    measures = run_cases(cases, jobs=jobs, description="damping-benchmark k_b", show_progress=show_progress,
                         max_harmonics=r.max_harmonics)
    cases = [
        c for kb in r.ballast_stiffness_MN
        for c in speed_cases(r.speeds_kmh, ratios=(), nominal=support_with_ballast(kb, "constant"),
                             damping_model="constant", labels=(("kb_MN", kb),))
    ]
    uniform = run_cases(cases, jobs=jobs, description="damping-benchmark uniform", show_progress=show_progress,
                        max_harmonics=max(r.max_harmonics, r.uniform_max_harmonics))
    base = support_with_ballast(DAMPING_FACTOR_KB_MN, "constant")
    cases = [
        c for f in DAMPING_FACTORS
        for c in speed_cases(r.peak_speeds_kmh, ratios=(0.75,),
                             nominal=replace(base, ballast_damping=base.ballast_damping * f),
                             damping_model="constant", labels=(("factor", f),))
    ]
    damping = run_cases(cases, jobs=jobs, description="damping-benchmark c_b", show_progress=show_progress,
                        max_harmonics=r.max_harmonics)
    rows = []
    for kb in r.ballast_stiffness_MN:
        curves = measures[measures["kb_MN"] == kb].drop(columns="uniform_energy_J").merge(
            uniform.loc[uniform["kb_MN"] == kb, ["speed_kmh", "uniform_energy_J"]], on="speed_kmh")
        rows.append(resonance_row(support_with_ballast(kb, "constant"), curves, kb_MN=kb))
    return {"measures": measures, "damping": damping, "uniform": uniform, "resonance": pd.DataFrame(rows)}


def key_damping(t: Tables) -> dict[str, Any]:
    """The key numbers of :func:`damping_benchmark`: the MDD peak per damping factor (the first
    and the highest local maximum: speed [km/h], MDD [J]; relative prominence [-], mean MDD [J]),
    the resonances, the share of rows
    with MDD next to the degraded support [-], the uniform-track E of Fig. 4(a) at the stiffest
    k_b around its resonance [J] and the largest end deviation [-]."""
    d = t["damping"]
    peaks = {}
    for f in DAMPING_FACTORS:
        s = d[d["factor"] == f]
        v, val, prom = first_peak(s["speed_kmh"], s["mdd_J"], min_prominence=0.0)
        main_v, main_val = highest_peak(s["speed_kmh"], s["mdd_J"])
        peaks[f"x{f:g}"] = {"peak_kmh": v, "peak_mdd_J": val, "relative_prominence": prom,
                            "highest_peak_kmh": main_v, "highest_peak_mdd_J": main_val,
                            "mean_mdd_J": float(s["mdd_J"].mean()),
                            "not_converged_rows": count_not_converged(s)}
    m = t["measures"]
    u = t["uniform"]
    kb_top = float(u["kb_MN"].max())
    top = u[u["kb_MN"] == kb_top]
    speeds = sorted(top["speed_kmh"].unique())
    fig4a = {f"{v:g}": {"uniform_energy_J": value_at(top, v, "uniform_energy_J"),
                        "converged": bool(top.loc[np.isclose(top["speed_kmh"], v), "converged"].iloc[0]),
                        "sleeper_harmonics": int(value_at(top, v, "sleeper_harmonics"))}
             for v in sorted({nearest(speeds, x) for x in (120.0, 135.0, 160.0)})}
    return {
        "damping_kb_MN": DAMPING_FACTOR_KB_MN,
        f"fig4a_uniform_at_kb={kb_top:g}": fig4a,
        "uniform_all_converged": bool(u["converged"].all()),
        "mdd_peak_by_damping": peaks,
        "resonance": t["resonance"].round(1).to_dict(orient="records"),
        "share_of_rows_mdd_at_degraded": float((m["mdd_offset"] == 0).mean()),
        "max_end_deviation": float(max(m["end_deviation"].max(), d["end_deviation"].max())),
    }


def highest_peak(speeds: Any, values: Any) -> tuple[float | None, float | None]:
    """The highest interior local maximum of ``values`` over ``speeds`` (speed [km/h], value);
    (None, None) where there is none. With converged harmonics a resonance also shows at
    v = l_s f1 / n (the n-th sleeper-passing harmonic meets it), so the first peak need not be
    the main one."""
    order = np.argsort(np.asarray(speeds, dtype=float))
    v, y = np.asarray(speeds, dtype=float)[order], np.asarray(values, dtype=float)[order]
    interior = [i for i in range(1, len(y) - 1) if y[i] > y[i - 1] and y[i] >= y[i + 1]]
    if not interior:
        return None, None
    i = max(interior, key=lambda j: y[j])
    return float(v[i]), float(y[i])


# --------------------------------------------------------------------------------------
# Fig. 5: stiffness ratio
# --------------------------------------------------------------------------------------

#: The stiffness ratios r of Fig. 5 in [1] [-].
FIG5_RATIOS = (0.25, 0.5, 0.75)


def stiffness_ratio(res: str | Resolution = "full", *, jobs: int = 1, show_progress: bool = True) -> Tables:
    """Fig. 5 of [1]: one degraded support with r = 0.25, 0.5, 0.75 (constant damping
    ratio), nominal track, all four measures vs speed; and the nominal track's resonances.

    Returns
    -------
    dict of pandas.DataFrame
        ``measures`` (r, speed_kmh, ...) and ``resonance`` (one row).
    """
    import pandas as pd

    r = resolution(res)
    cases = [c for ratio in FIG5_RATIOS
             for c in speed_cases(r.speeds_kmh, ratios=(ratio,), labels=(("r", ratio),))]
    measures = run_cases(cases, jobs=jobs, description="stiffness-ratio", show_progress=show_progress,
                         max_harmonics=r.max_harmonics)
    row = resonance_row(NOMINAL_SUPPORT, measures[measures["r"] == 0.25])
    return {"measures": measures, "resonance": pd.DataFrame([row])}


def _exponent(m: Any, column: str, lo: float, hi: float, r: float) -> float:
    """Power-law exponent p of X ~ v^p between the speeds ``lo`` and ``hi`` [-] (p = 1: linear)."""
    return math.log(value_at(m, hi, column, r=r) / value_at(m, lo, column, r=r)) / math.log(hi / lo)


def key_ratio(t: Tables) -> dict[str, Any]:
    """The key numbers of :func:`stiffness_ratio`: MDD per r and their ratios at 80, 140, 200,
    300 km/h, the share of speeds where MDD is ordered and progressive in r [-], straight-line
    fits and growth exponents over speed, where MDD sits, the resonances and the largest end
    deviation [-]."""
    m = t["measures"]
    speeds = np.array(sorted(m["speed_kmh"].unique()))
    ratios: dict[str, Any] = {}
    for v in (80.0, 140.0, 200.0, 300.0):
        vv = nearest(speeds, v)
        mdd = {r: value_at(m, vv, "mdd_J", r=r) for r in FIG5_RATIOS}
        rms = {r: value_at(m, vv, "rms_J", r=r) for r in FIG5_RATIOS}
        ratios[f"{vv:g}"] = {
            "mdd_J": {f"r={r:g}": round(x, 4) for r, x in mdd.items()},
            "mdd_0.25_over_0.75": mdd[0.25] / mdd[0.75],
            "mdd_0.5_over_0.75": mdd[0.5] / mdd[0.75],
            "mdd_step_0.75_to_0.5_J": mdd[0.5] - mdd[0.75],
            "mdd_step_0.5_to_0.25_J": mdd[0.25] - mdd[0.5],
            "rms_0.25_over_0.75": rms[0.25] / rms[0.75],
        }
    order = []
    progressive = []
    for v in speeds:
        mdd_v = [value_at(m, v, "mdd_J", r=r) for r in FIG5_RATIOS]
        order.append(mdd_v[0] > mdd_v[1] > mdd_v[2])
        progressive.append((mdd_v[0] - mdd_v[1]) > (mdd_v[1] - mdd_v[2]))
    lin: dict[str, Any] = {}
    for r in FIG5_RATIOS:
        s = m[m["r"] == r]
        lin[f"r={r:g}"] = {"mdd": linearity(s["speed_kmh"].to_numpy(), s["mdd_J"].to_numpy()),
                           "rms": linearity(s["speed_kmh"].to_numpy(), s["rms_J"].to_numpy())}
    u = m[m["r"] == 0.25]
    lin["uniform"] = linearity(u["speed_kmh"].to_numpy(), u["uniform_energy_J"].to_numpy())
    growth: dict[str, Any] = {}
    lo, hi = nearest(speeds, 150.0), nearest(speeds, 300.0)
    for r in FIG5_RATIOS:
        s = m[m["r"] == r].sort_values("speed_kmh")
        growth[f"r={r:g}"] = {
            "mdd_exponent_150_300": _exponent(m, "mdd_J", lo, hi, r),
            "rms_exponent_150_300": _exponent(m, "rms_J", lo, hi, r),
            "share_of_speed_steps_mdd_increasing": float((np.diff(s["mdd_J"].to_numpy()) > 0).mean()),
            "share_of_speed_steps_rms_increasing": float((np.diff(s["rms_J"].to_numpy()) > 0).mean()),
        }
    growth["uniform"] = {"exponent_150_300": _exponent(m, "uniform_energy_J", lo, hi, 0.25)}
    return {
        "at_speed": ratios,
        "share_of_speeds_mdd_ordered": float(np.mean(order)),
        "speeds_not_ordered_kmh": [float(v) for v, ok in zip(speeds, order, strict=True) if not ok],
        "share_of_speeds_progressive": float(np.mean(progressive)),
        "linearity": lin,
        "growth": growth,
        "share_of_rows_mdd_at_degraded": float((m["mdd_offset"] == 0).mean()),
        "mdd_offsets_seen": sorted(int(x) for x in m["mdd_offset"].unique()),
        "resonance": t["resonance"].round(2).to_dict(orient="records")[0],
        "max_end_deviation": float(m["end_deviation"].max()),
    }
