"""Settings, URL masking, run keys, input validation and the CLI's error exits (no database
server needed)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from trackdeg.cli.app import app
from trackdeg.io.settings import DEFAULT_DB_URL, get_settings, mask_url, resolve_db_url
from trackdeg.store import HotspotInput, StoreInputError, compute_run_key
from trackdeg.store.write import decimate_profile

runner = CliRunner()
SECRET = "s3cr3t-pa55"


def test_db_url_precedence(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("TRACKDEG_DB_URL", raising=False)
    assert resolve_db_url(None) == DEFAULT_DB_URL == "sqlite:///trackdeg.db"
    monkeypatch.setenv("TRACKDEG_DB_URL", "sqlite:///from-env.db")
    assert resolve_db_url(None) == "sqlite:///from-env.db"
    assert resolve_db_url("sqlite:///from-cli.db") == "sqlite:///from-cli.db"


def test_settings_from_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TRACKDEG_OUT_DIR", "/tmp/elsewhere")
    monkeypatch.setenv("TRACKDEG_DASK_ADDRESS", "tcp://scheduler:8786")
    settings = get_settings()
    assert settings.out_dir == Path("/tmp/elsewhere")
    assert settings.dask_address == "tcp://scheduler:8786"


@pytest.mark.parametrize(
    "url",
    [
        f"postgresql+psycopg://user:{SECRET}@db.example:5432/trackdeg",
        f"not a url://user:{SECRET}@host/x",
        f"mysql://user:{SECRET}@host/x",
    ],
)
def test_mask_url_hides_password(url: str) -> None:
    masked = mask_url(url)
    assert SECRET not in masked
    assert "***" in masked


@pytest.mark.parametrize(
    ("url", "expected"),
    [
        (f"postgresql+psycopg://user:{SECRET}@127.0.0.1:1/trackdeg", "cannot open database"),
        (f"nonsense-{SECRET}", "not a valid URL"),
        (f"mysql://user:{SECRET}@127.0.0.1/x", "unsupported database 'mysql'"),
        (f"oracle+nodriver://user:{SECRET}@127.0.0.1/x", "unsupported database"),
        ("sqlite:////nonexistent-folder/x.db", "no store at"),
    ],
)
@pytest.mark.parametrize("command", [["hotspots"], ["runs"], ["report"], ["db", "upgrade"]])
def test_bad_or_unreachable_db_exits_2_without_password(url: str, expected: str, command: list[str]) -> None:
    if command == ["db", "upgrade"] and expected == "no store at":
        expected = "cannot open database"  # upgrade creates files, but not folders
    result = runner.invoke(app, [*command, "--db", url])
    assert result.exit_code == 2, result.output
    assert expected in result.output
    assert SECRET not in result.output


def test_json_and_csv_exclude_each_other(tmp_path: Path) -> None:
    result = runner.invoke(app, ["hotspots", "--db", f"sqlite:///{tmp_path / 'x.db'}", "--json", "--csv"])
    assert result.exit_code == 2
    assert "exclude each other" in result.output


def test_run_key_is_order_independent_and_versioned() -> None:
    key = compute_run_key({"a": "1", "b": "2"}, {"x": 1, "y": [1, 2]}, "0.1.0")
    assert key == compute_run_key({"b": "2", "a": "1"}, {"y": [1, 2], "x": 1}, "0.1.0")
    assert key != compute_run_key({"a": "1", "b": "2"}, {"x": 1, "y": [1, 2]}, "0.1.1")
    assert key != compute_run_key({"a": "1", "b": "3"}, {"x": 1, "y": [1, 2]}, "0.1.0")
    assert len(key) == 64


def test_hotspot_input_validation() -> None:
    good: dict[str, Any] = {
        "key": "h", "line_id": "L", "track": "1", "first_sleeper": 10, "last_sleeper": 12,
        "chainage_m": 6.0, "n1": 5, "n2": 3, "n3": 5, "r_values": [0.5, 0.4, 0.5],
        "baseline_stiffness_MN_per_m": 40.0,
    }  # fmt: skip
    assert HotspotInput(**good).min_r == 0.4
    with pytest.raises(StoreInputError, match="r_values has 2 values, n2 = 3"):
        HotspotInput(**{**good, "r_values": [0.5, 0.4]})
    with pytest.raises(StoreInputError, match=r"r_values\[1\] must be finite"):
        HotspotInput(**{**good, "r_values": [0.5, float("nan"), 0.5]})
    with pytest.raises(StoreInputError, match="direction"):
        HotspotInput(**{**good, "direction": "sideways"})


def test_decimation_keeps_the_softest_sleeper() -> None:
    chainage = [0.6 * i for i in range(10_001)]
    stiffness = [40.0] * 10_001
    stiffness[7_777] = 12.0
    step, x, k = decimate_profile(chainage, stiffness, max_points=1000)
    assert step == 11
    assert len(k) <= 1000
    assert min(k) == 12.0
    assert x[k.index(12.0)] == chainage[7_777]
    assert decimate_profile(chainage[:50], stiffness[:50], max_points=1000)[0] == 1


def test_store_url_none_means_configured_store(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from trackdeg.store import hotspots, upgrade

    target = tmp_path / "configured.db"
    monkeypatch.setenv("TRACKDEG_DB_URL", f"sqlite:///{target}")
    upgrade(None)
    assert target.exists()
    assert hotspots(None).empty
    result = runner.invoke(app, ["runs"])  # no --db: the environment's store
    assert result.exit_code == 0, result.output
