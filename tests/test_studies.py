"""The studies of §3 in [1] at coarse resolution: each trend the paper states, checked as a
real assertion (and, where trackdeg disagrees with the paper, the disagreement asserted and
explained in docs/REPRODUCTION.md).

[1] Sadri, Lu & Steenbergen (2019), J. Sound Vib. 455, 203-220.
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from trackdeg import studies
from trackdeg.cli.app import app
from trackdeg.core.params import NOMINAL_SUPPORT
from trackdeg.core.solution import SolverSettings
from trackdeg.core.solver import solve
from trackdeg.errors import ConvergenceWarning
from trackdeg.studies.cases import solve_chain, support_with_ballast
from trackdeg.units import N_PER_M_PER_MN_PER_M, kmh_to_m_per_s

JOBS = 2
#: The module fixtures' coarse studies from 30 km/h, with automatic harmonics up to nh = 3
#: (results at nh <= 2): the trends they check are those of the nominal-like tracks above the
#: lowest speeds, which converge there; the stiff, lightly damped rows and the speeds below
#: 30 km/h (nh = 6-10 for 0.5 %) cost most and add nothing the tests check; the uniform tracks
#: of Fig. 4(a) up to nh = 16 (nh = 9 at the stiff subgrade's resonance; 12 leaves 14 % of its speeds flagged).
COARSE = replace(studies.RESOLUTIONS["coarse"], max_harmonics=3, uniform_max_harmonics=16,
                 speeds_kmh=tuple(v for v in studies.RESOLUTIONS["coarse"].speeds_kmh if v >= 30.0))


def _tables(name: str) -> studies.Tables:
    return studies.STUDIES[name].compute(COARSE, jobs=JOBS, show_progress=False)


@pytest.fixture(scope="module")
def ratio() -> tuple[studies.Tables, dict]:
    t = _tables("stiffness-ratio")
    return t, studies.key_numbers("stiffness-ratio", t)


@pytest.fixture(scope="module")
def damping() -> tuple[studies.Tables, dict]:
    t = _tables("damping-benchmark")
    return t, studies.key_numbers("damping-benchmark", t)


@pytest.fixture(scope="module")
def count() -> tuple[studies.Tables, dict]:
    t = _tables("degraded-count")
    return t, studies.key_numbers("degraded-count", t)


@pytest.fixture(scope="module")
def subgrade() -> tuple[studies.Tables, dict]:
    t = _tables("subgrade")
    return t, studies.key_numbers("subgrade", t)


@pytest.fixture(scope="module")
def parameters() -> tuple[studies.Tables, dict]:
    t = _tables("parameters")
    return t, studies.key_numbers("parameters", t)


# ---------------------------------------------------------------- Fig. 3: convergence


@pytest.fixture(scope="module")
def convergence() -> studies.Tables:
    return _tables("convergence")


def test_convergence_settings_of_the_studies_are_converged(convergence: studies.Tables) -> None:
    t = convergence
    k = studies.key_numbers("convergence", t)
    # §3.2 end criterion: E at both ends of the N1 = 7 / N3 = 35 period within 0.5 % of uniform.
    assert k["study_end_deviation"] < studies.END_TOLERANCE
    # The calibrated lengths fit inside the fixed ones the studies use.
    assert k["calibrated_n1"] <= studies.N1
    assert k["calibrated_n3"] <= studies.N3
    # nh = 1 vs the largest nh: every E_i within 0.5 % of the uniform value here (300 km/h,
    # nominal track), but its own error estimate is above the tolerance: the pinned variant is
    # flagged, as every pinned row would be (this study pins nh on purpose).
    assert k["nh1_max_change_vs_max_nh"] < 0.005
    assert not k["nh1_converged"]
    # The studies' setting, the automatic nh, is converged and agrees with the largest nh.
    auto = t["variants"][t["variants"]["family"] == "automatic"].iloc[0]
    assert auto["converged"]
    assert auto["error_estimate"] <= 0.005
    assert k["auto_max_change_vs_max_nh"] < 0.005
    assert k["solves"]["variants"]["not_converged"] >= 1
    # Too short a period fails the end criterion (the reason for N1/N3 calibration at all).
    shortest = t["variants"].sort_values("n3").iloc[0]
    assert shortest["end_deviation"] > 0.05
    # The uniform track is the reference: far from the defect E_i equals it.
    e = t["energy"]
    far = e[(e["variant"] == f"N1={studies.N1}, N3={studies.N3}, nh=1") & (e["offset"] > 25)]
    np.testing.assert_allclose(far["energy_J"], far["uniform_energy_J"], rtol=0.005)


# ---------------------------------------------------------------- Fig. 5: stiffness ratio


@pytest.mark.slow  # the module fixture: a coarse study, 20-60 s with automatic harmonics
@pytest.mark.parametrize("speed", [140.0, 300.0])
def test_mdd_grows_as_the_support_weakens(ratio: tuple[studies.Tables, dict], speed: float) -> None:
    m = ratio[0]["measures"]
    mdd = [studies.value_at(m, speed, "mdd_J", r=r) for r in (0.25, 0.5, 0.75)]
    assert mdd[0] > mdd[1] > mdd[2]
    rms = [studies.value_at(m, speed, "rms_J", r=r) for r in (0.25, 0.5, 0.75)]
    assert rms[0] > rms[1] > rms[2]


@pytest.mark.slow  # the module fixture: a coarse study, 20-60 s with automatic harmonics
def test_stiffness_ratio_effect_is_progressive_at_every_speed(ratio: tuple[studies.Tables, dict]) -> None:
    k = ratio[1]
    # Conclusion ii: ordered at every speed of the sweep, and progressive (the step from
    # r = 0.5 to 0.25 exceeds the step from 0.75 to 0.5).
    assert k["share_of_speeds_mdd_ordered"] == 1.0
    assert k["share_of_speeds_progressive"] == 1.0
    # "very significant": MDD(0.25) is several times MDD(0.75) everywhere quoted.
    for v in ("80", "140", "300"):
        assert k["at_speed"][v]["mdd_0.25_over_0.75"] > 4.0


@pytest.mark.slow  # the module fixture: a coarse study, 20-60 s with automatic harmonics
def test_degradation_grows_with_speed(ratio: tuple[studies.Tables, dict]) -> None:
    m = ratio[0]["measures"]
    # Conclusion i: apart from the resonance, roughly linear growth with speed.
    for r in (0.25, 0.5, 0.75):
        s = m[m["r"] == r].sort_values("speed_kmh")
        assert s["mdd_J"].iloc[-1] > 5 * s["mdd_J"].iloc[len(s) // 4]
    assert ratio[1]["linearity"]["uniform"]["r2"] > 0.97


@pytest.mark.slow  # the module fixture: a coarse study, 20-60 s with automatic harmonics
def test_dissipation_peak_is_the_wheel_track_resonance(ratio: tuple[studies.Tables, dict]) -> None:
    res = ratio[1]["resonance"]
    # The first peak of uniform E vs speed sits at v = l_s f1 with f1 the first resonance of
    # the wheel/track system (~45 Hz, 97 km/h), within the 10 km/h step of the coarse grid...
    assert res["uniform_energy_J_peak_kmh"] == pytest.approx(res["system_v1_kmh"], abs=10.0)
    # ...and not at the track-only receptance peak (75 Hz, 162 km/h; docs/REPRODUCTION.md,
    # conclusion v: 75.5 Hz with nh = 2, and docs/MODEL.md, validation: 76 Hz).
    assert res["track_f1_Hz"] == pytest.approx(75.0, abs=2.0)
    assert abs(res["uniform_energy_J_peak_kmh"] - res["track_v1_kmh"]) > 40.0


# ---------------------------------------------------------------- Fig. 4: damping benchmark


@pytest.mark.slow
def test_more_damping_lowers_and_shifts_the_mdd_peak(damping: tuple[studies.Tables, dict]) -> None:
    p = damping[1]["mdd_peak_by_damping"]
    # Conclusion vi (Fig. 4f, k_b = 100 MN/m, constant c_b): the nominal damping shows a
    # clear resonance peak; doubling c_b moves it up in speed and flattens it; x4 leaves no
    # local maximum at all.
    assert p["x1"]["relative_prominence"] > 0.2
    assert p["x2"]["peak_kmh"] > p["x1"]["peak_kmh"]
    assert p["x2"]["relative_prominence"] < 0.25 * p["x1"]["relative_prominence"]
    assert p["x4"]["peak_kmh"] is None
    # ...while the overall MDD level grows with damping.
    assert p["x1"]["mean_mdd_J"] < p["x2"]["mean_mdd_J"] < p["x4"]["mean_mdd_J"]


@pytest.mark.slow
def test_damping_benchmark_peak_at_sleeper_passing_resonance(damping: tuple[studies.Tables, dict]) -> None:
    rows = {r["kb_MN"]: r for r in damping[1]["resonance"]}
    stiff = rows[200.0]
    # Fig. 4(a) with converged harmonics (the uniform track's own solves): the largest peak of
    # the stiff track's uniform E is at v = l_s f1(wheel/track) ...
    u = damping[0]["uniform"]
    u = u[u["kb_MN"] == 200.0]
    assert u["converged"].mean() > 0.9
    assert float(u.loc[u["uniform_energy_J"].idxmax(), "speed_kmh"]) == pytest.approx(stiff["system_v1_kmh"], abs=10.0)
    # ... and the first peak is its second sleeper-passing harmonic, v = l_s f1 / 2 (which the
    # pinned nh = 1 of the studies before issue 14 could not see: docs/REPRODUCTION.md, v).
    assert stiff["uniform_energy_J_peak_kmh"] == pytest.approx(stiff["system_v1_kmh"] / 2, abs=10.0)
    m = damping[0]["measures"]
    # Away from the resonance the uniform track (r = 1) dissipates less than the track with
    # the degraded support (at the stiff track's resonance the defect detunes it slightly).
    top = m[np.isclose(m["speed_kmh"], 300.0)]
    assert (top["rms_J"] > top["uniform_energy_J"]).all()
    # MDD and DD differ: the largest difference is not always next to the degraded support.
    assert 0.0 < damping[1]["share_of_rows_mdd_at_degraded"] < 1.0


# ---------------------------------------------------------------- Fig. 6: degraded count


@pytest.mark.slow  # the module fixture: a coarse study, 20-60 s with automatic harmonics
def test_more_degraded_supports_do_not_saturate_at_three_at_high_speed(count: tuple[studies.Tables, dict]) -> None:
    k = count[1]
    # The paper (conclusion iv): beyond 3 adjacent degraded supports MDD no longer changes,
    # for any speed. trackdeg: at 300 km/h MDD with 4-6 supports differs from MDD(3) by far
    # more than 10 % (see docs/REPRODUCTION.md).
    s = count[0]["saturation"]
    at300 = s[np.isclose(s["speed_kmh"], 300.0)].iloc[0]
    assert at300["mdd_dev_beyond_3"] > 0.3
    assert k["share_of_speeds_claim_holds"] < 1.0
    # Two degraded supports at high speed double the largest differential dissipation.
    assert k["mdd_n_over_1_at_300"]["2"] > 1.5


# ---------------------------------------------------------------- Fig. 7: subgrade


@pytest.mark.slow
def test_soft_subgrade_degrades_more(subgrade: tuple[studies.Tables, dict]) -> None:
    m = subgrade[0]["measures"]
    for r in (0.25, 0.75):
        for v in (80.0, 300.0):
            rms = [studies.value_at(m, v, "rms_J", kb_MN=kb, r=r) for kb in (30.0, 50.0, 200.0)]
            assert rms[0] > rms[1] > rms[2]
            assert studies.value_at(m, v, "mdd_J", kb_MN=30.0, r=r) > studies.value_at(m, v, "mdd_J", kb_MN=200.0, r=r)
    # Not everywhere: near its own wheel/track resonance (v = l_s f1 = 139 km/h) the stiff
    # track's MDD exceeds the soft track's for the mild defect (r = 0.75).
    stiff, soft = (studies.value_at(m, 140.0, "mdd_J", kb_MN=kb, r=0.75) for kb in (200.0, 30.0))
    assert stiff > soft


@pytest.mark.slow
def test_higher_damping_ratio_flattens_peaks_and_raises_level(subgrade: tuple[studies.Tables, dict]) -> None:
    p = subgrade[1]["damping_ratio_peaks"]
    assert p["x1"]["uniform_peak"][0] == pytest.approx(100.0, abs=5.0)
    assert p["x4"]["uniform_peak"][0] is None
    assert p["x1"]["mean_rms_J"] < p["x2"]["mean_rms_J"] < p["x4"]["mean_rms_J"]


# ---------------------------------------------------------------- Fig. 8: parameters


@pytest.mark.slow
def test_parameter_effects(parameters: tuple[studies.Tables, dict]) -> None:
    m, k = parameters
    m = m["measures"]
    # Conclusion viii: 60E1 lowers MDD at 300 km/h by roughly a third (paper: ~30 %).
    assert -0.45 < k["rail_60E1_mdd_change_at_300"] < -0.25
    assert k["rail_60E1_rms_change_at_300"] < -0.15
    # Conclusion vii: at 300 km/h the 1000 MN/m pad gives multiples of the 30 MN/m pad's MDD.
    assert k["pad_1000_over_30_mdd"]["300"] > 3.0
    assert k["pad_1000_over_30_rms"]["300"] > 1.5
    # Conclusion ix: higher unsprung mass, higher MDD at high speed.
    mdd = [studies.value_at(m, 300.0, "mdd_J", parameter="unsprung_mass", level=lv)
           for lv in ("lower", "nominal", "upper")]
    assert mdd[0] < mdd[1] < mdd[2]
    # Pad damping is irrelevant (< 1 %); sleeper mass matters little at low speed.
    assert k["pad_damping"]["lower"]["max_abs_mdd_change"] < 0.01
    assert abs(k["sleeper_mass"]["lower"]["mdd_over_nominal"]["80"] - 1) < 0.05
    # Shorter sleeper spacing helps at 300 km/h.
    assert k["sleeper_spacing"]["lower"]["mdd_over_nominal"]["300"] < 0.9
    assert k["sleeper_spacing"]["upper"]["mdd_over_nominal"]["300"] > 1.1


# ---------------------------------------------------------------- Figs. 9-10: design chart


@pytest.mark.slow
def test_design_chart_optimum(tmp_path: Path) -> None:
    folder, t = studies.run_study("design-chart", tmp_path, res=COARSE, jobs=JOBS, show_progress=False)
    opt = t["optimum"]
    softest = min(studies.RESOLUTIONS["coarse"].design_pad_MN)
    # §3.6 (docs/REPRODUCTION.md, "Design charts"): at 300 km/h the softest pad minimises MDD
    # and RMS on every subgrade and for every r; RMS is minimised by the softest pad everywhere.
    at300 = opt[np.isclose(opt["speed_kmh"], 300.0)]
    assert (at300["kp_opt_mdd_MN"] == softest).all()
    assert (opt["kp_opt_rms_MN"] == softest).all()
    # At 80 and 140 km/h there is no unique value: for r = 0.75 the MDD optimum is the softest
    # pad on the softest subgrade, a stiff pad at k_b = 100 MN/m and the softest again on the
    # stiffest subgrade (two valleys) ...
    for v in (80.0, 140.0):
        o = opt[np.isclose(opt["speed_kmh"], v) & np.isclose(opt["r"], 0.75)].set_index("kb_MN")["kp_opt_mdd_MN"]
        assert o[30.0] == softest
        assert o[100.0] > 3 * softest
        assert o[200.0] == softest
    k = json.loads((folder / "key_numbers.json").read_text())
    # ... and it depends on r (the paper's independence of r holds at 300 km/h only).
    assert k["max_log10_spread_of_kp_opt_over_r"] > 0.5
    # At 300 km/h a soft pad on a stiff subgrade gives the least MDD, for every r (§3.6).
    for r in (0.25, 0.75):
        best = k["grid_minimum_mdd"][f"300 km/h, r={r:g}"]
        assert (best["kb_MN"], best["kp_MN"]) == (200.0, 30.0)
    for name in ("grid.csv", "optimum.csv", "summary.md", "design_contours.png", "design_surfaces.png"):
        assert (folder / name).stat().st_size > 0


def test_log_parabola_minimum_finds_the_vertex_in_log_space() -> None:
    # y = 2 (ln x - ln 150)^2 + 0.7 is a parabola in ln x: the three-point fit is exact, so the
    # vertex x = 150, y = 0.7 must come back although no grid point lies there.
    x = np.geomspace(30.0, 1000.0, 7)
    y = 2.0 * (np.log(x) - np.log(150.0)) ** 2 + 0.7
    assert not np.isclose(x, 150.0).any()
    x_opt, y_opt = studies.log_parabola_minimum(x, y)
    assert x_opt == pytest.approx(150.0, rel=1e-9)
    assert y_opt == pytest.approx(0.7, rel=1e-9)
    # The same values read as a parabola in x itself would put the vertex elsewhere: the
    # refinement is in log x.
    i = int(np.argmin(y))
    a, b, _ = np.polyfit(x[i - 1:i + 2], y[i - 1:i + 2], 2)
    assert abs(-b / (2 * a) - 150.0) > 5.0
    # A minimum at the end of the grid is that end (no extrapolation beyond the range).
    assert studies.log_parabola_minimum(x, x) == (30.0, 30.0)
    assert studies.log_parabola_minimum(x, -x) == (1000.0, -1000.0)


def test_design_agrees_with_independent_solves() -> None:
    # At 300 km/h on the nominal subgrade the softest pad is best (Fig. 8a, Fig. 10), and the
    # stiffest gives multiples of its MDD (conclusion vii).
    d = studies.design(300.0, 50.0, points=5, jobs=JOBS, show_progress=False)
    assert d.kp_opt_mdd_MN == pytest.approx(30.0)
    assert d.curve["mdd_J"].iloc[-1] > 3 * d.mdd_min_J
    # design() solves the track it says: k_b = 50 MN/m is Table 1's nominal support, so the
    # softest point of its curve equals a solve of the nominal support with a 30 MN/m pad.
    # (The softest point starts its chain cold: the very same solve.)
    soft = studies.solve_case(studies.Case(300.0, nominal=replace(NOMINAL_SUPPORT, pad_stiffness=30e6)))
    assert d.mdd_min_J == pytest.approx(soft["mdd_J"], rel=1e-9)
    # With a mild defect at 140 km/h an intermediate pad is best (docs/REPRODUCTION.md, design
    # charts: 115 MN/m on the full grid); the parabola's predicted minimum matches an
    # independent solve at the refined pad stiffness.
    d = studies.design(140.0, 50.0, ratio=0.75, points=5, jobs=JOBS, show_progress=False)
    assert 60.0 < d.kp_opt_mdd_MN < 500.0
    at_opt = studies.solve_case(studies.Case(140.0, ratios=(0.75,), nominal=support_with_ballast(
        50.0, "constant_ratio", pad_stiffness=d.kp_opt_mdd_MN * N_PER_M_PER_MN_PER_M)))
    assert at_opt["mdd_J"] == pytest.approx(d.mdd_min_J, rel=0.02)


# ---------------------------------------------------------------- writer and CLI


@pytest.mark.slow
def test_study_cli_writes_png_csv_and_summary(tmp_path: Path) -> None:
    res = CliRunner().invoke(app, ["study", "stiffness-ratio", "--out", str(tmp_path), "--jobs", str(JOBS),
                                   "--resolution", "coarse", "--max-harmonics", "3"])
    assert res.exit_code == 0, res.output
    folder = tmp_path / "stiffness-ratio"
    for name in ("measures.csv", "resonance.csv", "stiffness_ratio.png", "summary.md", "key_numbers.json"):
        assert (folder / name).stat().st_size > 0
    assert (folder / "stiffness_ratio.png").stat().st_size < 200_000
    summary = (folder / "summary.md").read_text()
    assert "mdd_0.25_over_0.75" in summary
    assert "![stiffness_ratio.png](stiffness_ratio.png)" in summary


def test_cli_rejects_bad_input(tmp_path: Path) -> None:
    runner = CliRunner()
    res = runner.invoke(app, ["study", "fig99", "--out", str(tmp_path)])
    assert res.exit_code == 2
    assert "valid: convergence" in res.output
    res = runner.invoke(app, ["study", "subgrade", "--resolution", "medium", "--out", str(tmp_path)])
    assert res.exit_code == 2
    res = runner.invoke(app, ["design", "--speed", "140", "--ballast-stiffness", "-5"])
    assert res.exit_code == 2
    assert "--ballast-stiffness" in res.output
    res = runner.invoke(app, ["design", "--speed", "140", "--ballast-stiffness", "50", "--r", "1.5"])
    assert res.exit_code == 2
    assert "--r" in res.output


def test_design_cli_json(tmp_path: Path) -> None:
    res = CliRunner().invoke(app, ["design", "--speed", "140", "--ballast-stiffness", "100", "--r", "0.5",
                                   "--points", "4", "--jobs", str(JOBS), "--json", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output.splitlines()[0])  # stdout's JSON line (a note may follow on stderr)
    assert (out["speed_kmh"], out["ballast_stiffness_MN_per_m"], out["r"]) == (140.0, 100.0, 0.5)
    curve = out["curve"]
    assert len(curve["kp_MN"]) == 4
    # The curve is the track asked for: its ends equal independent solves (k_b = 100 MN/m,
    # r = 0.5, the pad range of Table 1): the first point exactly (its chain starts cold), the
    # last within the two error estimates (its search started from the previous point's nh).
    for i, kp in ((0, 30.0), (-1, 1000.0)):
        assert curve["kp_MN"][i] == pytest.approx(kp)
        row = studies.solve_case(studies.Case(140.0, ratios=(0.5,), nominal=support_with_ballast(
            100.0, "constant_ratio", pad_stiffness=kp * N_PER_M_PER_MN_PER_M)))
        rel = 1e-9 if i == 0 else 2 * (row["error_estimate"] + curve["error_estimate"][i])
        assert curve["mdd_J"][i] == pytest.approx(row["mdd_J"], rel=rel)
        assert curve["rms_J"][i] == pytest.approx(row["rms_J"], rel=rel)
    assert len(curve["converged"]) == len(curve["error_estimate"]) == len(curve["sleeper_harmonics"]) == 4
    # The reported optima are those of the printed curve, each for its own measure.
    kp = np.array(curve["kp_MN"])
    assert (out["pad_stiffness_opt_mdd_MN_per_m"], out["mdd_min_J"]) == pytest.approx(
        studies.log_parabola_minimum(kp, np.array(curve["mdd_J"])))
    assert (out["pad_stiffness_opt_rms_MN_per_m"], out["rms_min_J"]) == pytest.approx(
        studies.log_parabola_minimum(kp, np.array(curve["rms_J"])))
    from trackdeg.studies.chart import minimum_converged

    for col in ("mdd", "rms"):  # the optimum's verdict: the solves its parabola goes through
        assert out[f"{col}_opt_converged"] is minimum_converged(kp, np.array(curve[f"{col}_J"]), curve["converged"])
    assert (tmp_path / "design.png").stat().st_size > 0


def test_solve_case_lengthens_the_wake_side_only_where_the_end_criterion_fails() -> None:
    # Constant ballast damping on a stiff subgrade at 290 km/h: the wake behind the defect is
    # too long for N3 = 35 (docs/REPRODUCTION.md, end criterion), so the period is lengthened
    # behind the defect (N3 x 1.5, rounded up) and the indicators stay over the same window.
    case = studies.Case(290.0, ratios=(0.75,), nominal=support_with_ballast(200.0, "constant"),
                        damping_model="constant")
    fixed = studies.solve_case(replace(case, extend=False))
    assert fixed["end_deviation"] > studies.END_TOLERANCE
    assert fixed["n3_period"] == studies.N3
    row = studies.solve_case(case)
    assert row["end_deviation"] <= studies.END_TOLERANCE
    assert row["n3_period"] == math.ceil(1.5 * studies.N3)
    assert row["n_supports"] == fixed["n_supports"] == studies.N1 + 1 + studies.N3
    # The window is unchanged in front of the defect (N1 is not lengthened): MDD moves little.
    assert row["mdd_J"] == pytest.approx(fixed["mdd_J"], rel=0.05)
    # The nominal track at 300 km/h needs no lengthening.
    assert studies.solve_case(studies.Case(300.0))["n3_period"] == studies.N3


# ---------------------------------------------------------------- checked harmonics (issue 14)

#: Off the nominal track: k_b = 100 MN/m with constant ballast damping, r = 0.75, 110 km/h; the
#: old pinned nh = 1 is 3.5 % off there (docs/REPRODUCTION.md, "What changed with checked
#: harmonics").
OFF_NOMINAL = studies.Case(110.0, ratios=(0.75,), nominal=support_with_ballast(100.0, "constant"),
                           damping_model="constant", keep_energy=True)


def _fine(case: studies.Case, nh: int = 8) -> np.ndarray:
    """E_i over the row's window at nh pinned (one pass: the estimate of its own truncation is
    not needed here) [J]."""
    track = case.track()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)  # nh = 8's own estimate is pessimistic here
        res = solve(track, case.wheel, kmh_to_m_per_s(case.speed_kmh), SolverSettings(harmonics=nh, histories=False),
                    truncation_estimate=0.0)
    return res.energy[: case.n1 + len(case.ratios) + case.n3]


def _within(row: dict, fine: np.ndarray, slack: float) -> bool:
    """Every E_i of ``row`` within its own 0.5 % tolerance plus ``slack`` of ``fine`` [-]."""
    return bool(np.max(np.abs(np.array(row["energy_J"]) / fine - 1.0)) <= studies.END_TOLERANCE + slack)


def test_a_study_row_off_the_nominal_track_is_within_tolerance_or_flagged() -> None:
    # The reference is nh = 8: its own truncation error here is ~0.1 % against nh = 12 (the
    # estimate says <= 0.7 %, pessimistic by design), so a converged row must lie within its
    # 0.5 % tolerance + 0.2 % of it. A row outside that must be flagged converged = False.
    fine = _fine(OFF_NOMINAL)
    row = studies.solve_case(OFF_NOMINAL)
    assert row["converged"] == (row["error_estimate"] <= studies.END_TOLERANCE)
    if row["converged"]:
        assert _within(row, fine, 0.002)
    assert row["sleeper_harmonics"] > 1
    # The pinned nh = 1 of the studies before issue 14: 3.5 % off, and flagged.
    old = studies.solve_case(replace(OFF_NOMINAL, harmonics=1))
    assert np.max(np.abs(np.array(old["energy_J"]) / fine - 1.0)) > 0.03
    assert not old["converged"]
    assert old["error_estimate"] > 0.03
    # The automatic row is nearer the fine solve than the old one, and its estimate covers its
    # true error (the estimate is an upper estimate, docs/MODEL.md).
    err = float(np.max(np.abs(np.array(row["energy_J"]) / fine - 1.0)))
    assert err < 0.01
    assert err <= row["error_estimate"] + 0.002


def test_a_converged_study_row_agrees_with_a_fine_solve() -> None:
    # The nominal track at 140 km/h, r = 0.25 (Fig. 5): the automatic choice converges (nh = 3)
    # and every E_i is within 0.5 % (+ nh = 8's own ~0.1 %) of nh = 8.
    case = studies.Case(140.0, keep_energy=True)
    row = studies.solve_case(case)
    assert row["converged"]
    assert row["sleeper_harmonics"] >= 2
    assert _within(row, _fine(case), 0.002)


def test_carried_harmonics_give_the_energies_of_independent_solves() -> None:
    # Along a family (one curve over speed) each search starts one below the previous nh:
    # every row is checked as a single solve, so it agrees with an independent automatic solve
    # within the two error estimates (each within the 0.5 % tolerance of the truth).
    family = studies.speed_cases((130.0, 140.0), keep_energy=True)
    carried = solve_chain(family)
    for case, row in zip(family, carried, strict=True):
        alone = studies.solve_case(case)
        assert row["converged"]
        assert alone["converged"]
        assert row["sleeper_harmonics"] >= alone["sleeper_harmonics"] - 1
        e, e0 = np.array(row["energy_J"]), np.array(alone["energy_J"])
        np.testing.assert_allclose(e, e0, rtol=row["error_estimate"] + alone["error_estimate"])
        assert row["mdd_J"] == pytest.approx(alone["mdd_J"], abs=2 * (row["error_estimate"] + alone["error_estimate"])
                                             * e.max())
    # The first case of a chain starts cold: exactly the independent solve.
    assert carried[0]["energy_J"] == studies.solve_case(family[0])["energy_J"]


def test_design_off_nominal_is_within_tolerance_or_flagged() -> None:
    # trackdeg design on a stiff subgrade (k_b = 100 MN/m), mild defect, 110 km/h: every point
    # of the curve is converged and within 0.5 % (+ 0.2 %, nh = 8's own error) of nh = 8, or
    # flagged; the flags reach the JSON.
    d = studies.design(110.0, 100.0, ratio=0.75, points=3, jobs=JOBS, show_progress=False)
    c = d.curve
    assert {"converged", "error_estimate", "sleeper_harmonics"} <= set(c.columns)
    assert d.converged == bool(c["converged"].all())
    out = d.to_dict()
    assert out["not_converged_points"] == int((~c["converged"]).sum())
    assert out["curve"]["converged"] == c["converged"].tolist()
    kp = float(c["kp_MN"].iloc[0])
    case = studies.Case(110.0, ratios=(0.75,), keep_energy=True, nominal=support_with_ballast(
        100.0, "constant_ratio", pad_stiffness=kp * N_PER_M_PER_MN_PER_M))
    fine = _fine(case)
    row = studies.solve_case(case)
    assert c["mdd_J"].iloc[0] == pytest.approx(row["mdd_J"], rel=1e-9)  # the first point starts cold
    if bool(c["converged"].iloc[0]):
        assert _within(row, fine, 0.002)
    else:
        assert c["error_estimate"].iloc[0] > studies.END_TOLERANCE


def test_study_summary_flags_rows_that_are_not_converged(tmp_path: Path) -> None:
    # A flagged row is visible: the column, the key numbers and a note in summary.md.
    row = studies.solve_case(replace(OFF_NOMINAL, harmonics=1, keep_energy=False, labels=(("kb_MN", 100.0),)))
    import pandas as pd

    tables = {"measures": pd.DataFrame([row])}
    from trackdeg.studies.files import _convergence_note, convergence_summary

    assert convergence_summary(tables)["measures"]["not_converged"] == 1
    note = "".join(_convergence_note("stiffness-ratio", tables))
    assert "Not converged: 1 row" in note
    assert "--max-harmonics" in note


def test_every_study_is_registered_under_its_cli_name() -> None:
    assert tuple(studies.STUDIES) == studies.STUDY_NAMES


def test_saturation_count() -> None:
    assert studies.saturation_count([1, 2, 3, 4, 5], [1.0, 2.0, 2.5, 2.55, 2.56]) == 3
    assert studies.saturation_count([1, 2, 3], [1.0, 1.0, 1.0]) == 1
    assert studies.saturation_count([1, 2, 3], [1.0, 2.0, 3.0]) == 3


def test_first_peak() -> None:
    v = np.arange(10.0, 200.0, 5.0)
    y = v + 30 * np.exp(-(((v - 120) / 10) ** 2))
    s, val, prom = studies.first_peak(v, y)
    assert s == 120.0
    assert prom > 0
    assert np.isnan(studies.first_peak(v, v)[0])


# ---------------------------------------------------------------- flagged points in the figures

def _shown_speeds(df: pd.DataFrame) -> pd.Series:
    """Fig. 6(a)/(b)'s rows: the speeds nearest 40, 80, 140, 200, 250 and 300 km/h."""
    speeds = sorted(df["speed_kmh"].unique())
    return df["speed_kmh"].isin({studies.nearest(speeds, v) for v in (40, 80, 140, 200, 250, 300)})


#: Per study: (table, x column, y columns, which rows) of the panels that draw one point per
#: row of the table (those rows, all rows if None).
PLOTTED_ROWS = {
    "convergence": [("energy", "offset", ("energy_J",), None)],
    "stiffness-ratio": [("measures", "speed_kmh", ("rms_J", "rms_dd_J", "mdd_J", "dd_degraded_J"), None),
                        ("measures", "speed_kmh", ("uniform_energy_J",), lambda df: df["r"] == 0.25)],
    "damping-benchmark": [("measures", "speed_kmh", ("rms_J", "rms_dd_J", "mdd_J", "dd_degraded_J"), None),
                          ("uniform", "speed_kmh", ("uniform_energy_J",), None),
                          ("damping", "speed_kmh", ("mdd_J",), None)],
    "subgrade": [("measures", "speed_kmh", ("rms_J", "mdd_J"), None),
                 ("damping_ratio", "speed_kmh", ("rms_J", "mdd_J"), None)],
    "parameters": [("measures", "speed_kmh", ("rms_J", "mdd_J"), None)],
    "degraded-count": [("measures", "n_degraded", ("rms_J", "mdd_J"), _shown_speeds)],
}
#: Panels of derived points (ratios of two solves; tested on their own below).
DERIVED_PANELS = {"degraded-count": {2, 3}}


def _drawn(monkeypatch: pytest.MonkeyPatch, name: str, tables: studies.Tables) -> list:
    """The figures a study's plot function draws (not saved)."""
    from trackdeg.studies import plots

    figs: list = []
    monkeypatch.setattr(plots, "save_figure", lambda fig, folder, fname, dpi=72: figs.append(fig) or folder / fname)
    studies.STUDIES[name].plot(tables, Path())
    return figs


def _crosses(figs: list) -> list[tuple[int, float, float]]:
    from trackdeg.studies.plots import NOT_CONVERGED_GID

    out = []
    for fig in figs:
        for i, ax in enumerate(fig.axes):
            for line in ax.get_lines():
                if line.get_gid() == NOT_CONVERGED_GID:
                    out += [(i, float(x), float(y)) for x, y in zip(line.get_xdata(), line.get_ydata(), strict=True)]
    return out


def _flag_every_third(tables: studies.Tables) -> studies.Tables:
    out = {k: v.copy() for k, v in tables.items()}
    for name, df in out.items():
        if "converged" in df and name not in ("energy", "variants"):
            df["converged"] = np.arange(len(df)) % 3 != 1
    if "variants" in out:  # Fig. 3: a variant is one solve
        out["variants"]["converged"] = np.arange(len(out["variants"])) % 2 == 0
    return out


def _with_verdicts(tables: studies.Tables, table: str) -> pd.DataFrame:
    """``tables[table]``; Fig. 3's E_i rows with their variant's ``converged``."""
    df = tables[table]
    if table == "energy":
        v = tables["variants"]
        df = df.assign(converged=df["variant"].map(dict(zip(v["variant"], v["converged"], strict=True))))
    return df


@pytest.mark.parametrize("name", list(PLOTTED_ROWS))
def test_every_study_figure_marks_the_points_that_are_not_converged(
        name: str, request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> None:
    import matplotlib.pyplot as plt

    fixture = {"stiffness-ratio": "ratio", "damping-benchmark": "damping", "degraded-count": "count"}.get(name, name)
    value = request.getfixturevalue(fixture)
    tables = value[0] if isinstance(value, tuple) else value
    assert "energy" not in tables or "converged" not in tables["energy"]  # E_i rows are not solves (summary.md)
    everything = {k: v.assign(converged=True) if "converged" in v else v for k, v in tables.items()}
    figs = _drawn(monkeypatch, name, everything)
    assert not _crosses(figs)  # every solve converged: no cross, no count in the title
    assert all("not converged" not in (f._suptitle.get_text() if f._suptitle else "") for f in figs)
    plt.close("all")

    flagged = _flag_every_third(tables)
    figs = _drawn(monkeypatch, name, flagged)
    crosses = _crosses(figs)
    crossed = {(round(x, 9), round(y, 12)) for i, x, y in crosses if i not in DERIVED_PANELS.get(name, ())}
    expected = set()
    for table, xcol, ycols, rows in PLOTTED_ROWS[name]:
        df = _with_verdicts(flagged, table)
        df = df[rows(df)] if rows is not None else df
        bad = df[~df["converged"]]
        for y in ycols:
            expected |= {(round(float(a), 9), round(float(b), 12)) for a, b in zip(bad[xcol], bad[y], strict=True)}
    assert expected  # the test flags some of every figure's points
    assert crossed == expected  # every flagged point drawn is crossed out, and nothing else
    for fig in figs:  # every panel with crosses says so in its key
        for ax in fig.axes:
            if any(line.get_gid() == "not-converged" for line in ax.get_lines()):
                assert ax.get_legend() is not None
                assert any(t.get_text().startswith("not converged (") for t in ax.get_legend().get_texts())
    tables_drawn = {p[0] for p in PLOTTED_ROWS[name]} - {"energy"}
    solves = sum(len(flagged[t]) for t in tables_drawn)
    solves += len(flagged["variants"]) if name == "convergence" else 0
    n_bad = sum(int((~flagged[t]["converged"]).sum()) for t in tables_drawn)
    n_bad += int((~flagged["variants"]["converged"]).sum()) if name == "convergence" else 0
    assert f"x: {n_bad} of {solves} solves not converged" in figs[0]._suptitle.get_text()
    plt.close("all")


def test_a_saturation_ratio_is_crossed_out_when_either_of_its_solves_is_not_converged(
        count: tuple[studies.Tables, dict], monkeypatch: pytest.MonkeyPatch) -> None:
    import matplotlib.pyplot as plt

    t = {k: v.copy() for k, v in count[0].items()}
    m, s = t["measures"], t["saturation"]
    m["converged"] = True
    v_bad = sorted(m["speed_kmh"].unique())[2]
    m.loc[(m["n_degraded"] == 1) & np.isclose(m["speed_kmh"], v_bad), "converged"] = False  # MDD(1) at one speed
    figs = _drawn(monkeypatch, "degraded-count", t)
    panel_c = [(x, y) for i, x, y in _crosses(figs) if i == 2]
    counts = sorted(m["n_degraded"].unique())
    row = s[np.isclose(s["speed_kmh"], v_bad)].iloc[0]
    # every MDD(n)/MDD(1) at that speed is crossed out, and nothing else
    np.testing.assert_allclose(sorted(panel_c), sorted((v_bad, row[f"mdd_{n}_over_1"]) for n in counts), rtol=1e-12)
    plt.close("all")
    # MDD(3) flagged at another speed: every MDD(n)/MDD(3) of panel (d) there, and MDD(3)/MDD(1) in (c)
    m["converged"] = True
    v3 = sorted(m["speed_kmh"].unique())[5]
    m.loc[(m["n_degraded"] == 3) & np.isclose(m["speed_kmh"], v3), "converged"] = False
    figs = _drawn(monkeypatch, "degraded-count", t)
    row = s[np.isclose(s["speed_kmh"], v3)].iloc[0]
    panel_d = [(x, y) for i, x, y in _crosses(figs) if i == 3]
    want = [(v3, row[f"mdd_{n}_over_1"] / row["mdd_3_over_1"]) for n in counts if n > 3]
    np.testing.assert_allclose(sorted(panel_d), sorted(want), rtol=1e-12)
    assert [(x, y) for i, x, y in _crosses(figs) if i == 2] == [(v3, pytest.approx(row["mdd_3_over_1"]))]
    plt.close("all")


def test_an_optimum_is_converged_when_the_solves_it_is_taken_from_are() -> None:
    from trackdeg.studies.chart import minimum_converged, minimum_points

    x = np.array([30.0, 60.0, 120.0, 240.0, 480.0])
    y = np.array([3.0, 2.0, 1.0, 2.0, 3.0])
    assert minimum_points(x, y) == (1, 2, 3)  # the parabola's three points
    assert minimum_converged(x, y, [False, True, True, True, False])
    assert not minimum_converged(x, y, [True, False, True, True, True])
    assert not minimum_converged(x, y, [True, True, True, False, True])
    # at an end of the grid the minimum is that point alone, whatever its neighbour
    assert minimum_points(x[:3], np.array([1.0, 2.0, 3.0])) == (0,)
    assert minimum_converged(x[:3], np.array([1.0, 2.0, 3.0]), [True, False, False])
    assert not minimum_converged(x[:3], np.array([1.0, 2.0, 3.0]), [False, True, True])
    assert studies.log_parabola_minimum(x, y)[0] == pytest.approx(120.0)


def test_design_chart_figures_mark_the_points_that_are_not_converged(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import matplotlib.pyplot as plt
    import pandas as pd

    rows = [{"speed_kmh": v, "r": r, "kb_MN": kb, "kp_MN": kp,
             "mdd_J": kb * 1e-3 + (math.log10(kp) - math.log10(300.0)) ** 2 + r,  # least at k_p = 300
             "rms_J": 1.0 + kp * 1e-4, "converged": not (kb == 100.0 and kp >= 300.0), "mdd_offset": 0,
             "error_estimate": 0.01 if kb == 100.0 and kp >= 300.0 else 0.001, "sleeper_harmonics": 3}
            for v in (80.0, 300.0) for r in (0.25, 0.75) for kb in (30.0, 100.0, 200.0) for kp in (30.0, 300.0, 1000.0)]
    grid = pd.DataFrame(rows)
    from trackdeg.studies.chart import minimum_converged

    opt = grid.groupby(["speed_kmh", "r", "kb_MN"], as_index=False).first()
    opt = opt.assign(kp_opt_mdd_MN=300.0, kp_opt_rms_MN=30.0)
    for col in ("mdd", "rms"):  # as design_chart: the points each minimum is taken from
        opt[f"{col}_opt_converged"] = [
            minimum_converged(g.sort_values("kp_MN")["kp_MN"].to_numpy(), g.sort_values("kp_MN")[f"{col}_J"].to_numpy(),
                              g.sort_values("kp_MN")["converged"].to_numpy())
            for _, g in grid.groupby(["speed_kmh", "r", "kb_MN"])]
    # MDD: a parabola through k_p = 30, 300, 1000, flagged at k_b = 100; RMS: k_p = 30 alone, converged
    assert opt["mdd_opt_converged"].tolist() == [kb != 100.0 for kb in opt["kb_MN"]]
    assert opt["rms_opt_converged"].all()
    figs = _drawn(monkeypatch, "design-chart", {"grid": grid, "optimum": opt})
    contours = figs[1]
    crossed = sorted((x, y) for _, x, y in _crosses([contours]))
    # Fig. 10 shows r = 0.75: (k_b 100, k_p 300 and 1000) crossed on each of its 4 panels, and the
    # MDD optimum at k_b = 100 (k_p = 300) on its 2 MDD panels
    assert crossed == sorted([(100.0, 300.0), (100.0, 1000.0)] * 4 + [(100.0, 300.0)] * 2)
    assert "x: 4 of 18 solves not converged" in contours._suptitle.get_text()  # the r = 0.75 solves it draws
    surfaces = [line for ax in figs[0].axes for line in ax.get_lines() if line.get_gid() == "not-converged"]
    assert sum(len(line.get_xdata()) for line in surfaces) == 8  # 2 speeds x 2 r x 2 points, in 3-D
    plt.close("all")
    curve = grid[(grid["speed_kmh"] == 80.0) & (grid["r"] == 0.25) & (grid["kb_MN"] == 100.0)]
    kmdd, mdd = studies.log_parabola_minimum(curve["kp_MN"].to_numpy(), curve["mdd_J"].to_numpy())
    result = studies.DesignResult(140.0, 100.0, 0.5, kmdd, mdd, 30.0, 1.0,
                                  curve)
    from trackdeg.studies.chart import plot_design

    created = []
    monkeypatch.setattr(plt.Figure, "savefig", lambda fig, path, **kw: created.append(fig))
    plot_design(result, tmp_path / "design.png")
    # the two flagged points per panel, and the MDD optimum (its parabola goes through the flagged
    # k_p = 300 and 1000); the RMS optimum is k_p = 30 alone, converged
    xs = sorted(x for _, x, _ in _crosses(created))
    assert xs == pytest.approx([300.0, 300.0, 300.0, 1000.0, 1000.0], rel=1e-6)
    assert not result.mdd_opt_converged
    assert result.rms_opt_converged
    assert result.to_dict()["mdd_opt_converged"] is False
    assert "x: 2 of 3 solves not converged" in created[0]._suptitle.get_text()
    plt.close("all")
