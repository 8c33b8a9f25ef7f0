"""`trackdeg solve` and `trackdeg receptance` through the real CLI."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from trackdeg.cli import app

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
    for key in ("energy_J", "dd_J", "rms_J", "rms_dd_J", "mdd_J", "mdd_index", "uniform_energy_J", "converged",
                "settings"):
        assert key in out
    assert len(out["energy_J"]) == 33
    assert len(out["dd_J"]) == 32
    assert out["mdd_index"] == max(range(32), key=lambda i: abs(out["dd_J"][i]))
    assert out["converged"] is True
    assert out["energy_J"][8] / out["uniform_energy_J"] == pytest.approx(2.9, abs=0.3)


def test_solve_table(tmp_path: Path) -> None:
    res = runner.invoke(app, ["solve", str(write(tmp_path, {"speed_kmh": 100, "section": {"n1": 3, "n3": 6,
                                                                                       "degraded": [0.5]}}))])
    assert res.exit_code == 0, res.output
    assert "MDD" in res.stdout
    assert "converged" in res.stdout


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
        ({"speed_kmh": 100, "section": {"degraded": [-0.2]}}, "section"),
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
