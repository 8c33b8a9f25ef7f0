"""`trackdeg solve` and `trackdeg receptance` through the real CLI."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from trackdeg.cli.app import app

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
    """§3.2: N3 = 6 at 300 km/h leaves the wake at the period's end; the result says so."""
    case = {"speed_kmh": 300, "harmonics": 1, "section": {"n1": 3, "n3": 6, "degraded": [0.25]}}
    res = runner.invoke(app, ["solve", str(write(tmp_path, case)), "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["converged"] is False
    assert out["settings"]["end_deviation"] > 0.005
    assert "too short" in res.stderr


def test_measured_period(tmp_path: Path) -> None:
    case = {"speed_kmh": 160, "harmonics": 1, "section": {"support_stiffness_MN_per_m": [50, 45, 20, 55, 60, 50, 48]}}
    res = runner.invoke(app, ["solve", str(write(tmp_path, case)), "--json"])
    assert res.exit_code == 0, res.output
    assert len(json.loads(res.stdout)["energy_J"]) == 7


@pytest.mark.parametrize(
    ("case", "needle"),
    [
        ({"speed_kmh": 100, "track": {"pad_stiffness_MN_per_m": -3}}, "track/pad_stiffness_MN_per_m"),
        ({"speed_kmh": 100, "trakc": {}}, "'trakc' was unexpected"),
        ({"speed_kmh": 0}, "speed_kmh"),
        ({"speed_kmh": 2000}, "critical speed"),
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
    ],
)
def test_bad_case_exits_2_with_one_line_naming_the_key(tmp_path: Path, case: dict | str, needle: str) -> None:
    res = runner.invoke(app, ["solve", str(write(tmp_path, case))])
    assert res.exit_code == 2
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1
    assert needle in lines[0]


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
    case = {"speed_kmh": 100, "harmonics": 1, "section": {"n1": 5, "n3": 25, "degraded": [0.25]}}
    path = write(tmp_path, case)
    res = runner.invoke(app, ["sweep", str(path), "--speeds", "60,200", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert set(out) >= {"speed_kmh", "rms_J", "mdd_J", "mdd_index"}
    assert out["speed_kmh"] == [60.0, 200.0]
    for i, v in enumerate(out["speed_kmh"]):
        single = write(tmp_path, {**case, "speed_kmh": v})
        one = json.loads(runner.invoke(app, ["solve", str(single), "--json"]).stdout)
        assert out["mdd_J"][i] == pytest.approx(one["mdd_J"], rel=1e-12)
        assert out["rms_J"][i] == pytest.approx(one["rms_J"], rel=1e-12)
        assert out["mdd_index"][i] == one["mdd_index"]


def test_sweep_rechooses_open_lengths_per_speed(tmp_path: Path) -> None:
    """A case without n1/n3 at 10 km/h: at 300 km/h the sweep must lengthen the wake, so the
    result is converged and equals a case whose lengths were chosen at 300 km/h."""
    low = write(tmp_path, {"speed_kmh": 10, "harmonics": 1, "section": {"degraded": [0.25]}})
    res = runner.invoke(app, ["sweep", str(low), "--speeds", "300", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["converged"] == [True]
    high = tmp_path / "high.json"
    high.write_text(json.dumps({"speed_kmh": 300, "harmonics": 1, "section": {"degraded": [0.25]}}))
    one = json.loads(runner.invoke(app, ["solve", str(high), "--json"]).stdout)
    assert out["rms_J"][0] == pytest.approx(one["rms_J"], rel=1e-12)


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
    serial = sweep(track, Wheel(), speeds, SolverSettings(harmonics=1, histories=False))
    parallel = sweep(track, Wheel(), speeds, SolverSettings(harmonics=1, histories=False), jobs=2)
    for a, b in zip(serial, parallel, strict=True):
        assert a.speed == b.speed
        assert list(a.energy) == list(b.energy)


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
