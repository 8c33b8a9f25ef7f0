"""`trackdeg solve` and `trackdeg receptance` through the real CLI."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import pytest
from typer.testing import CliRunner

from trackdeg.cli.app import app
from trackdeg.cli.solver import EXIT_NOT_CONVERGED
from trackdeg.errors import ConvergenceWarning

runner = CliRunner()
CASES = Path(__file__).resolve().parents[1] / "data" / "cases"


def write(tmp_path: Path, data: dict | str) -> Path:
    p = tmp_path / "case.json"
    p.write_text(data if isinstance(data, str) else json.dumps(data))
    return p


def test_solve_json_has_exactly_the_contract_keys() -> None:
    res = runner.invoke(app, ["solve", str(CASES / "nominal_r025_300.json"), "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert set(out) == {"energy_J", "dd_J", "rms_J", "rms_dd_J", "mdd_J", "mdd_index", "uniform_energy_J",
                        "converged", "settings"}
    assert len(out["energy_J"]) == 43
    assert len(out["dd_J"]) == 42
    assert out["mdd_index"] == max(range(42), key=lambda i: abs(out["dd_J"][i]))
    assert out["settings"]["error_estimate"] <= 0.005
    assert out["settings"]["end_deviation"] <= 0.005
    assert out["converged"] is True
    assert out["energy_J"][8] / out["uniform_energy_J"] == pytest.approx(2.9, abs=0.3)


def test_solve_table(tmp_path: Path) -> None:
    res = runner.invoke(app, ["solve", str(write(tmp_path, {"speed_kmh": 100, "section": {"n1": 5, "n3": 15,
                                                                                       "degraded": [0.5]}}))])
    assert res.exit_code == 0, res.output
    assert "MDD" in res.stdout
    assert "converged" in res.stdout
    assert "NOT CONVERGED" not in res.stdout


def test_too_short_period_is_flagged(tmp_path: Path) -> None:
    """§3.2: N3 = 6 at 300 km/h leaves the wake at the period's end; the result says so, names
    the period as the failing part with its size, and exits 3 (printed, not converged)."""
    case = {"speed_kmh": 300, "harmonics": 1, "section": {"n1": 3, "n3": 6, "degraded": [0.25]}}
    res = runner.invoke(app, ["solve", str(write(tmp_path, case)), "--json"])
    assert res.exit_code == EXIT_NOT_CONVERGED, res.output
    out = json.loads(res.stdout)
    assert out["converged"] is False
    s = out["settings"]
    assert s["end_deviation"] > 0.005
    assert s["period_error"] == s["end_deviation"]
    assert out["settings"]["error_estimate"] == pytest.approx(
        s["quadrature_error"] + s["truncation_error"] + s["period_error"])
    assert "NOT CONVERGED" in res.stderr
    assert f"period {100 * s['period_error']:.3g} %" in res.stderr
    assert "lengthen N1/N3" in res.stderr


def test_table_message_never_contradicts_its_numbers(tmp_path: Path) -> None:
    """The README's case (N1 = 7, N3 = 25 at 300 km/h: the ends 0.5 % off) and a converged one:
    'converged' exactly when the printed estimate is within the printed tolerance, and the
    exit code says the same."""
    short = {"speed_kmh": 300, "section": {"n1": 7, "n3": 25, "degraded": [0.25]}}
    for case, code in ((short, EXIT_NOT_CONVERGED), ({"speed_kmh": 100, "section": {"n1": 5, "n3": 15,
                                                                                     "degraded": [0.5]}}, 0)):
        res = runner.invoke(app, ["solve", str(write(tmp_path, case))])
        assert res.exit_code == code, res.output
        line = next(ln for ln in res.stdout.replace("\n", " ").split("error estimate ")[1:])
        est, tol = float(line.split(" %")[0]), float(line.split("(tolerance ")[1].split(" %")[0])
        assert ("NOT CONVERGED" in res.stdout) == (est > tol) == (code == EXIT_NOT_CONVERGED)


def test_measured_period(tmp_path: Path) -> None:
    """A measured period gets the seam check: its end supports against their own uniform
    tracks (here 50 and 48 MN/m at the two ends, a step across the seam)."""
    case = {"speed_kmh": 160, "harmonics": 1, "section": {"support_stiffness_MN_per_m": [50, 45, 20, 55, 60, 50, 48]}}
    res = runner.invoke(app, ["solve", str(write(tmp_path, case)), "--json"])
    assert res.exit_code in (0, EXIT_NOT_CONVERGED), res.output
    out = json.loads(res.stdout)
    assert len(out["energy_J"]) == 7
    assert out["settings"]["period_check"] == "seam"
    assert out["settings"]["period_error"] > 0
    assert (res.exit_code == 0) == out["converged"]


@pytest.mark.parametrize(
    ("case", "needle"),
    [
        ({"speed_kmh": 100, "track": {"pad_stiffness_MN_per_m": -3}}, "track/pad_stiffness_MN_per_m"),
        ({"speed_kmh": 100, "trakc": {}}, "'trakc' was unexpected"),
        ({"speed_kmh": 0}, "speed_kmh"),
        ({"speed_kmh": 2000}, "greater than the maximum of 1000"),  # the schema's plausible range
        # soft supports: critical speed ~727 km/h, below the schema's 1,000 km/h
        ({"speed_kmh": 900, "track": {"ballast_stiffness_MN_per_m": 10, "pad_stiffness_MN_per_m": 10}},
         "critical speed"),
        ({"speed_kmh": 100, "rail": "49E1"}, "rail"),
        ({"speed_kmh": 100, "section": {"degraded": [-0.2]}}, "section/degraded/0"),
        ({"speed_kmh": 100, "section": {"n1": -1, "degraded": [0.5]}}, "section/n1"),
        ({"speed_kmh": 100, "section": {"n1": 2.5, "degraded": [0.5]}}, "section/n1"),
        ({"speed_kmh": 100, "section": {"support_stiffness_MN_per_m": []}}, "section/support_stiffness_MN_per_m"),
        ({"speed_kmh": 100, "rail": {"EI_MNm2": -4.25, "mass_kg_per_m": 54}}, "rail/EI_MNm2"),
        ('{"speed_kmh": 100, "track": {"pad_stiffness_MN_per_m": NaN}}', "track/pad_stiffness_MN_per_m"),
        ('{"speed_kmh": 1e400}', "speed_kmh: must be a finite number"),
        ({"speed_kmh": 2000, "section": {"degraded": [0.5]}}, "speed_kmh"),
        ({"speed_kmh": 100, "harmonics": 0}, "harmonics"),
        ({"speed_kmh": 100, "damping_model": "viscous"}, "damping_model"),
        ("{not json", "not valid JSON"),
        # issue 14 item 5: valid but pathological cases are refused before they solve
        ({"speed_kmh": 100, "tolerance": 1e-12}, "tolerance"),
        ({"speed_kmh": 100, "harmonics": 10000, "section": {"n1": 5, "n3": 10, "degraded": [0.5]}}, "harmonics"),
        ({"speed_kmh": 100, "harmonics": 10000}, "harmonics"),
        ({"speed_kmh": 100, "section": {"n1": 20000, "n3": 20000, "degraded": [0.5]}}, "section"),
        ({"speed_kmh": 100, "section": {"degraded": [11]}}, "section/degraded/0"),
        ("[" * 100000 + "]" * 100000, "nested"),
        ('{"section": ' * 5000 + "1" + "}" * 5000, "nested"),
    ],
)
def test_bad_case_exits_2_with_one_line_naming_the_key(tmp_path: Path, case: dict | str, needle: str) -> None:
    res = runner.invoke(app, ["solve", str(write(tmp_path, case))])
    assert res.exit_code == 2
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1
    assert needle in lines[0]
    assert res.stdout == ""


def test_missing_case_file(tmp_path: Path) -> None:
    res = runner.invoke(app, ["solve", str(tmp_path / "nope.json")])
    assert res.exit_code == 2
    assert "nope.json" in res.stderr


def test_receptance_json(tmp_path: Path) -> None:
    case = write(tmp_path, {"speed_kmh": 100})
    res = runner.invoke(app, ["receptance", str(case), "--json", "--points", "120", "--fmin", "20", "--fmax", "1500"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert len(out["frequency_Hz"]) == len(out["receptance_re_m_per_N"]) == len(out["receptance_im_m_per_N"]) == 120
    assert 70 < out["peaks_Hz"][0] < 80
    mid = json.loads(runner.invoke(app, ["receptance", str(case), "--json", "--midspan", "--points", "150"]).stdout)
    assert any(abs(f - 945) < 50 for f in mid["peaks_Hz"])


def test_receptance_bad_support(tmp_path: Path) -> None:
    res = runner.invoke(app, ["receptance", str(write(tmp_path, {"speed_kmh": 100})), "--support", "5"])
    assert res.exit_code == 2
    assert "support" in res.stderr


def test_sweep_json_equals_single_solves(tmp_path: Path) -> None:
    """Pinned harmonics: the sweep's numbers are the single solves' to rounding; nh = 1 is
    flagged off the nominal speeds (its truncation check), so the sweep exits 3."""
    case = {"speed_kmh": 100, "harmonics": 1, "section": {"n1": 5, "n3": 25, "degraded": [0.25]}}
    path = write(tmp_path, case)
    res = runner.invoke(app, ["sweep", str(path), "--speeds", "60,200", "--json"])
    out = json.loads(res.stdout)
    assert res.exit_code == (0 if all(out["converged"]) else EXIT_NOT_CONVERGED), res.output
    assert set(out) >= {"speed_kmh", "rms_J", "mdd_J", "mdd_index", "error_estimate", "sleeper_harmonics"}
    assert out["speed_kmh"] == [60.0, 200.0]
    for i, v in enumerate(out["speed_kmh"]):
        single = write(tmp_path, {**case, "speed_kmh": v})
        one = json.loads(runner.invoke(app, ["solve", str(single), "--json"]).stdout)
        assert out["mdd_J"][i] == pytest.approx(one["mdd_J"], rel=1e-12)
        assert out["rms_J"][i] == pytest.approx(one["rms_J"], rel=1e-12)
        assert out["mdd_index"][i] == one["mdd_index"]
        assert out["error_estimate"][i] == pytest.approx(one["settings"]["error_estimate"], rel=1e-9)
        assert out["converged"][i] == one["converged"]


def test_sweep_carried_harmonics_agree_with_independent_solves(tmp_path: Path) -> None:
    """Issue 14: along a sweep the automatic nh is carried from one speed to the next (the search
    starts one below the previous speed's nh). Every result is checked as a single solve is, so
    the sweep's and the independent solves' numbers agree to the sum of their error estimates
    (E_i and RMS relative; MDD absolute, at most 2 x estimate x max E_i)."""
    case = {"speed_kmh": 100, "section": {"n1": 5, "n3": 25, "degraded": [0.25]}}
    path = write(tmp_path, case)
    speeds = [55.0, 60.0, 65.0, 200.0, 205.0]
    res = runner.invoke(app, ["sweep", str(path), "--speeds", ",".join(f"{v:g}" for v in speeds), "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert all(out["converged"])
    for i, v in enumerate(speeds):
        one = json.loads(runner.invoke(app, ["solve", str(write(tmp_path, {**case, "speed_kmh": v})), "--json"]).stdout)
        assert one["converged"]
        bound = out["error_estimate"][i] + one["settings"]["error_estimate"]
        assert abs(out["rms_J"][i] / one["rms_J"] - 1) <= bound
        assert abs(out["uniform_energy_J"][i] / one["uniform_energy_J"] - 1) <= bound
        assert abs(out["mdd_J"][i] - one["mdd_J"]) <= 2 * bound * max(one["energy_J"])


def test_sweep_rechooses_open_lengths_per_speed(tmp_path: Path) -> None:
    """A case without n1/n3 at 10 km/h: at 300 km/h the sweep must lengthen the wake, so the
    period part of the error is within the calibration's share and the result equals a case
    whose lengths were chosen at 300 km/h."""
    low = write(tmp_path, {"speed_kmh": 10, "harmonics": 1, "section": {"degraded": [0.25]}})
    res = runner.invoke(app, ["sweep", str(low), "--speeds", "300", "--json"])
    out = json.loads(res.stdout)
    assert res.exit_code in (0, EXIT_NOT_CONVERGED), res.output
    assert out["period_error"][0] <= 0.25 * 0.005 * 1.1
    high = tmp_path / "high.json"
    high.write_text(json.dumps({"speed_kmh": 300, "harmonics": 1, "section": {"degraded": [0.25]}}))
    one = json.loads(runner.invoke(app, ["solve", str(high), "--json"]).stdout)
    assert out["rms_J"][0] == pytest.approx(one["rms_J"], rel=1e-12)
    assert len(one["energy_J"]) > 20  # the wake at 300 km/h


@pytest.mark.parametrize(("args", "needle"), [(["--jobs", "0"], "--jobs"), (["--speeds", "300:10:5"], "--speeds"),
                                               (["--speeds", "100,5000"], "--speeds")])
def test_sweep_bad_options(tmp_path: Path, args: list[str], needle: str) -> None:
    res = runner.invoke(app, ["sweep", str(write(tmp_path, {"speed_kmh": 100})), *args])
    assert res.exit_code == 2
    assert needle in res.stderr


def test_sweep_parallel_equals_serial() -> None:
    from trackdeg.core import SolverSettings
    from trackdeg.core.params import NOMINAL_SUPPORT, RAIL_PROFILES, Wheel, hotspot_track
    from trackdeg.pipeline.sweep import sweep

    track = hotspot_track(RAIL_PROFILES["54E1"], NOMINAL_SUPPORT, [0.5], 5, 20)
    speeds = [50 / 3.6, 150 / 3.6, 250 / 3.6]
    with pytest.warns(ConvergenceWarning):  # nh = 1 is flagged at 50 km/h (its truncation check)
        serial = sweep(track, Wheel(), speeds, SolverSettings(harmonics=1, histories=False))
    with warnings.catch_warnings():  # the forked workers inherit the filter (pytest's is "error")
        warnings.simplefilter("ignore", ConvergenceWarning)
        parallel = sweep(track, Wheel(), speeds, SolverSettings(harmonics=1, histories=False), jobs=2)
    for a, b in zip(serial, parallel, strict=True):
        assert a.speed == b.speed
        assert list(a.energy) == list(b.energy)
        assert a.error_estimate == b.error_estimate


def test_tune_allocator_sets_glibc_thresholds() -> None:
    """The CLI and the worker processes keep numpy temporaries on the heap (trackdeg.pipeline.executors);
    run in a fresh interpreter, so this test process keeps its allocator, and the library's own
    import must not change it."""
    import subprocess
    import sys

    code = (
        "import json, trackdeg.core, trackdeg.pipeline.steps\n"
        "from trackdeg.pipeline.executors import allocator_settings, tune_allocator\n"
        "assert allocator_settings() == {}, 'importing the library tuned the allocator'\n"
        "print(json.dumps([tune_allocator(), allocator_settings(), tune_allocator()]))\n"
    )
    first, settings, again = json.loads(
        subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout)
    if not sys.platform.startswith("linux"):
        assert first is False
        return
    from trackdeg.pipeline.executors import MMAP_THRESHOLD, TOP_PAD, TRIM_THRESHOLD

    assert first is True
    assert settings == {"mmap_threshold": MMAP_THRESHOLD, "top_pad": TOP_PAD, "trim_threshold": TRIM_THRESHOLD}
    assert again is True  # idempotent
